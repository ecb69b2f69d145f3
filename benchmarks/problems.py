"""Test problems shared by the benchmarks: meshes and surfaces of a given size (NumPy and jaxstrain)."""

from __future__ import annotations

import numpy as np

RADIAL, AXIAL, TWIST = 1.2, 0.9, 0.5
SKEW_S, SKEW_T = 0.08, 0.05


def tube_mesh(n_faces: int, dtype=np.float64):
    """A periodic cylinder grid mesh with about `n_faces` triangles, and its deformed copy.

    Deformed: stretched `RADIAL` radially and `AXIAL` axially, rings twisted by
    `TWIST * t` radians. **Returns:** `V_ref, V_def` (#V by 3), `F` (#F by 3, int32).
    """
    n = max(int(round(np.sqrt(n_faces / 2.0))), 3)
    ns, nt = n, max(int(round(n_faces / (2.0 * n))) + 1, 2)
    s, t = np.meshgrid(np.arange(ns) / ns, np.linspace(0.0, 1.0, nt), indexing="ij")
    a = 2 * np.pi * s
    V_ref = np.stack([np.cos(a), np.sin(a), 2.0 * t], axis=-1).reshape(-1, 3)
    b = a + TWIST * t
    V_def = np.stack([RADIAL * np.cos(b), RADIAL * np.sin(b), 2.0 * AXIAL * t], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(ns), np.arange(nt - 1), indexing="ij")
    v00 = i * nt + j
    v10 = ((i + 1) % ns) * nt + j
    F = np.concatenate(
        [np.stack([v00, v10, v10 + 1], -1).reshape(-1, 3), np.stack([v00, v10 + 1, v00 + 1], -1).reshape(-1, 3)]
    ).astype(np.int32)
    return V_ref.astype(dtype), V_def.astype(dtype), F


def np_cylinder(radius=1.0, length=2.0):
    """NumPy twin of `jaxstrain.shapes.cylinder`, vectorised over (..., 2)."""

    def f(st):
        a = 2 * np.pi * st[..., 0]
        return np.stack([radius * np.cos(a), radius * np.sin(a), length * st[..., 1]], axis=-1)

    return f


def np_skewed(fn, amount_s=SKEW_S, amount_t=SKEW_T):
    """NumPy twin of `jaxstrain.shapes.skewed` for a periodic surface."""

    def g(st):
        s, t = st[..., 0], st[..., 1]
        bump = np.sin(np.pi * t)
        return fn(np.stack([s + amount_s * bump, t + amount_t * bump * np.sin(2 * np.pi * s)], -1))

    return g


def grid_surfaces():
    """(reference, deformed) as jaxstrain surfaces and as NumPy functions: a stretched, skewed cylinder."""
    from jaxstrain import shapes

    ref = shapes.cylinder(1.0, 2.0)
    dfm = shapes.skewed(shapes.cylinder(RADIAL, 2.0 * AXIAL), SKEW_S, SKEW_T)
    return (ref, dfm), (np_cylinder(1.0, 2.0), np_skewed(np_cylinder(RADIAL, 2.0 * AXIAL)))


def grid_points(n_points: int, dtype=np.float32):
    """About `n_points` parameter points on a square-ish grid inside `[0,1]^2` (t in [0.05, 0.95])."""
    n = max(int(round(np.sqrt(n_points))), 2)
    s, t = np.meshgrid(np.arange(n) / n, np.linspace(0.05, 0.95, n), indexing="ij")
    return np.stack([s, t], -1).reshape(-1, 2).astype(dtype)
