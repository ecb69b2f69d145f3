"""Following reference points through relaxed maps: direct maps, frame-to-frame legs, closure.

A tracked point set is, for frame k, the parameter points `p_k` (one per vertex of the reference
mesh) on frame k's surface. A relaxation `a -> b` carries points of `a` to points of `b` by its
`map`; where `relax` aligned a square-domain pair, its `phi` maps onto the aligned mesh
(`RelaxResult.deformed`), which then stands for frame b from there on (`arrival`).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._mesh import MeshSurface, transfer_correspondence
from .._pairing import relax


class VertexMap(eqx.Module):
    """A map known at the reference mesh's vertices only: `map(reference.uv)` returns `values`,
    the vertices' parameter points on a frame (what `transfer_correspondence` needs)."""

    values: Float[Array, "n d"]

    def map(self, st):
        """The tabulated values; `st` must be the reference's uv (same shape)."""
        if st.shape != self.values.shape:
            raise ValueError(f"VertexMap is tabulated at {self.values.shape[0]} points, got {st.shape}")
        return self.values


def arrival(surface: MeshSurface, result) -> MeshSurface:
    """The mesh a relaxation's `map` lands on: its aligned `deformed` (square domain), else `surface`."""
    aligned = getattr(result, "deformed", None)
    if isinstance(aligned, MeshSurface) and aligned.V.shape == surface.V.shape and aligned.F.shape == surface.F.shape:
        return aligned
    return surface


def relax_leg(source: MeshSurface, target: MeshSurface, points, options: dict):
    """Relax `source -> target` and carry `points` (parameters on `source`) across.

    **Returns:** `(result, points on target, the surface they are parameters of)`.
    """
    result = relax(source, target, throw=False, **options)
    return result, result.map(points), arrival(target, result)


def positions(reference: MeshSurface, surface: MeshSurface, points) -> np.ndarray:
    """3D positions (float64, the reference's input numbering, NaN for input vertices in no face)
    of the reference vertices whose parameter points on `surface` are `points`."""
    corr = transfer_correspondence(reference, surface, VertexMap(points).map)
    return np.asarray(corr.xyz, np.float64)


def leg_order(n: int, reference: int, periodic: bool) -> list[tuple[int, int]]:
    """The frame-to-frame legs `(source, target)` from the reference: around the cycle
    `r -> r+1 -> ... -> r-1` (periodic), or out from `r` both ways (`r -> r+1 -> ... -> T-1` and
    `r -> r-1 -> ... -> 0`). The closing leg `r-1 -> r` is not in the list."""
    if periodic:
        return [((reference + i - 1) % n, (reference + i) % n) for i in range(1, n)]
    forward = [(k - 1, k) for k in range(reference + 1, n)]
    backward = [(k + 1, k) for k in range(reference - 1, -1, -1)]
    return forward + backward


def miss(back: np.ndarray, V_ref: np.ndarray) -> tuple[float, float]:
    """Median and max distance of points carried back to the reference from where they started."""
    d = np.linalg.norm(back - V_ref, axis=1)
    d = d[np.isfinite(d)]
    return (float(np.median(d)), float(np.max(d))) if d.size else (float("nan"), float("nan"))


def median_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-frame median distance between two stacks of positions (T, n, 3) (NaN rows left out)."""
    d = np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64), axis=-1)
    return np.nanmedian(d, axis=-1)


def reverse_leg_order(n: int, reference: int) -> list[tuple[int, int]]:
    """The legs backward around a cycle from the reference, `r -> r-1 -> ... -> r+1`."""
    return [((reference - i + 1) % n, (reference - i) % n) for i in range(1, n)]


def shares_uv(a: MeshSurface, b: MeshSurface) -> bool:
    """Whether two meshes are frames of one template: the same faces and uv (vertices may move),
    so a parameter point of one is the same template point of the other."""
    return a is b or (a.uv.shape == b.uv.shape and a.F.shape == b.F.shape and bool(np.array_equal(a.F, b.F))
                      and bool(np.array_equal(a.uv, b.uv)))


def same_parameters(a: MeshSurface, b: MeshSurface) -> bool:
    """Whether parameter points of `a` are the same points of `b` (one object, or one mesh with
    one uv)."""
    return a is b or (shares_uv(a, b) and bool(np.array_equal(a.V, b.V)))


def reparameterise(reference: MeshSurface, source: MeshSurface, target_uv, points, periodic_s: bool) -> np.ndarray:
    """Parameter points on `source` (one per vertex of `reference`) as parameters of another
    parameterisation of its vertices, `target_uv` (one row per vertex of `source`, e.g. the uv of
    its aligned mesh, or where a previous map put them): each point's face and barycentric
    coordinates on `source`, applied to `target_uv` (normalised on the sphere)."""
    corr = transfer_correspondence(reference, source, VertexMap(jnp.asarray(points)).map, numbering="mesh")
    face, bary = np.asarray(corr.face), np.asarray(corr.bary, np.float64)
    uv = np.asarray(target_uv, np.float64)[np.asarray(source.F)[face]]  # (n, 3, d)
    if uv.shape[-1] == 2 and periodic_s:  # s wraps: the corners next to the first one
        s = uv[..., 0]
        uv[..., 0] = s[:, :1] + ((s - s[:, :1] + 0.5) % 1.0) - 0.5
    out = np.einsum("nk,nkd->nd", bary, uv)
    return _onto_domain(out, periodic_s)


def blend_points(a, b, weight_b: float, periodic_s: bool) -> np.ndarray:
    """`(1 - weight_b) a + weight_b b` of two sets of parameter points of one surface: on the
    sphere (3-vectors) normalised, on a tube (`periodic_s`) `s` blended the short way around and
    wrapped into [0, 1)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape[-1] == 2 and periodic_s:
        b = b.copy()
        b[:, 0] = a[:, 0] + ((b[:, 0] - a[:, 0] + 0.5) % 1.0) - 0.5
    return _onto_domain((1.0 - weight_b) * a + weight_b * b, periodic_s)


def _onto_domain(points, periodic_s: bool) -> np.ndarray:
    if points.shape[-1] == 3:  # the sphere: unit vectors
        return points / np.linalg.norm(points, axis=-1, keepdims=True)
    if periodic_s:
        points = points.copy()
        points[:, 0] = points[:, 0] % 1.0
    return points
