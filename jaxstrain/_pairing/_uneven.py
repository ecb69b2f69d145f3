"""The warning that a few cells of the relaxation grid hold most of the reference surface (exact
cell shares for a `MeshSurface` reference)."""

from __future__ import annotations

import warnings

import numpy as np
from jaxtyping import ArrayLike, Float

UNEVEN_CELL_FACTOR = 20.0  # warn when a grid cell holds this many times its even share of area


def surface_area_shares(P: Float[ArrayLike, "ns nt 3"], periodic_s: bool) -> np.ndarray:
    """Share of the surface area in each grid cell, (ns or ns-1, nt-1), from the grid points
    `P` (ns, nt, 3) (each cell as two triangles)."""
    P = np.asarray(P, float)
    Q = np.concatenate([P, P[:1]], axis=0) if periodic_s else P
    a, b, c, d = Q[:-1, :-1], Q[1:, :-1], Q[1:, 1:], Q[:-1, 1:]
    area = 0.5 * (np.linalg.norm(np.cross(b - a, c - a), axis=-1) + np.linalg.norm(np.cross(c - a, d - a), axis=-1))
    total = area.sum()
    return area / total if total > 0 else area


def reference_area_shares(P, periodic_s: bool, reference=None) -> np.ndarray:
    """Share of the reference surface in each grid cell: exact (each uv triangle clipped to the
    cells) when `reference` is a `MeshSurface`, else the chord areas of the grid
    points `P` (ns, nt, 3) (`surface_area_shares`). The chords of a grid that does not resolve
    the surface underestimate a crowded cell (measured on the harmonic map of the two-valve LV
    strip at 24x20: 42.6x by chords, 99.5x exact)."""
    import jax

    from .._mesh._surface import MeshSurface

    if not isinstance(reference, MeshSurface) or isinstance(reference.V, jax.core.Tracer):
        return surface_area_shares(P, periodic_s)
    from .._mesh._distortion import cell_area_shares

    arrays = (np.asarray(reference.V), np.asarray(reference.F), np.asarray(reference.uv))
    return cell_area_shares(*arrays, periodic_s, np.asarray(P).shape[:2])


def warn_if_uneven(P, periodic_s: bool, reference=None):
    """Warn when a few cells of the grid hold most of the reference surface (the relaxation
    cannot resolve the surface there; measured on the two-valve LV strip: one cell of 16x10
    held 30 %, and `relax` diverged even on the exact self-map). `reference`: the surface as
    given to `relax` (a `MeshSurface`: exact shares, `reference_area_shares`)."""
    shares = reference_area_shares(P, periodic_s, reference)
    if shares.size and shares.max() > UNEVEN_CELL_FACTOR / shares.size:
        i, j = np.unravel_index(int(np.argmax(shares)), shares.shape)
        warnings.warn(
            f"the reference parameterisation is very uneven: grid cell ({i}, {j}) holds "
            f"{100 * shares.max():.1f}% of the surface area ({shares.size * shares.max():.0f}x its even "
            "share), so the grid does not resolve the surface there and the relaxation may diverge "
            "(result 5) or stall; use a finer grid or an even parameterisation (MeshSurface "
            "balances its computed uv by default: balance=True)",
            stacklevel=3,
        )
