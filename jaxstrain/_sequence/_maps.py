"""Following reference points through relaxed maps: direct maps, frame-to-frame legs, closure.

A tracked point set is, for frame k, the parameter points `p_k` (one per vertex of the reference
mesh) on frame k's surface. A relaxation `a -> b` carries points of `a` to points of `b` by its
`map`; where `relax` aligned a square-domain pair, its `phi` maps onto the aligned mesh
(`RelaxResult.deformed`), which then stands for frame b from there on (`arrival`).
"""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jaxtyping import Array, Float

from .._mesh import MeshSurface, transfer_correspondence
from .._relax import relax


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
