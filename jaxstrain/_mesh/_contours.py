"""A tube mesh from stacked closed contours (the paper's outflow-tract workflow)."""

from __future__ import annotations

import numpy as np
from jaxtyping import ArrayLike, Float

from ._surface import MeshSurface


def _resample_closed(c: np.ndarray, n: int) -> np.ndarray:
    """`n` points equally spaced by arc length on a closed polyline, starting at `c[0]`."""
    closed = np.concatenate([c, c[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    q = np.arange(n) * cum[-1] / n
    return np.stack([np.interp(q, cum, closed[:, k]) for k in range(3)], axis=1)


def _newell_normal(c: np.ndarray) -> np.ndarray:
    """Area vector of a closed polygon (Newell's method): its direction gives the winding."""
    return 0.5 * np.cross(c, np.roll(c, -1, axis=0)).sum(axis=0)


def tube_mesh_from_contours(contours, n_points: int | None = None):
    """`(V, F, uv)` of the tube through stacked closed contours; see `tube_from_contours`."""
    if isinstance(contours, np.ndarray) or hasattr(contours, "shape"):
        rings = [np.asarray(c, dtype=float) for c in np.asarray(contours, dtype=float)]
        arr = np.asarray(contours)
        if arr.ndim != 3 or arr.shape[-1] != 3:
            raise ValueError(f"contours must have shape (n_rings, n_pts, 3), got {arr.shape}")
    else:
        rings = [np.asarray(c, dtype=float) for c in contours]
    if len(rings) < 2:
        raise ValueError(f"contours must hold at least 2 rings, got {len(rings)}")
    for r, c in enumerate(rings):
        if c.ndim != 2 or c.shape[1] != 3:
            raise ValueError(f"contours[{r}] must have shape (n_pts, 3), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ValueError(f"contours[{r}] contains NaN or inf")
    # a repeated first point closes the contour explicitly: drop it
    rings = [c[:-1] if len(c) > 3 and np.allclose(c[0], c[-1]) else c for c in rings]
    if n_points is not None:
        if int(n_points) < 3:
            raise ValueError(f"n_points must be >= 3, got {n_points}")
        rings = [_resample_closed(c, int(n_points)) for c in rings]
    n = {len(c) for c in rings}
    if len(n) != 1:
        raise ValueError(
            f"all contours must have the same number of points, got {sorted(n)}; "
            "pass n_points= to resample them by arc length"
        )
    n = n.pop()
    if n < 3:
        raise ValueError(f"contours need at least 3 points each, got {n}")
    X = np.stack(rings)  # R, n, 3
    R = X.shape[0]
    axis = X[-1].mean(0) - X[0].mean(0)
    if np.linalg.norm(axis) == 0:
        raise ValueError("the first and last contours have the same centroid: no tube axis")
    wind = np.array([_newell_normal(c) @ axis for c in X])
    if np.any(wind == 0) or (np.any(wind > 0) and np.any(wind < 0)):
        bad = np.flatnonzero(np.sign(wind) != np.sign(wind[0]))
        raise ValueError(
            f"contours must all wind the same way around the tube axis; contours {bad.tolist()} "
            "run the other way (reverse them)"
        )
    V = X.reshape(-1, 3)
    r = np.arange(R - 1)[:, None]
    k = np.arange(n)[None, :]
    a = r * n + k
    b = r * n + (k + 1) % n
    c = (r + 1) * n + (k + 1) % n
    d = (r + 1) * n + k
    quads = np.stack([a, b, c, d], axis=-1).reshape(-1, 4)
    diag_ac = np.linalg.norm(V[quads[:, 0]] - V[quads[:, 2]], axis=1)
    diag_bd = np.linalg.norm(V[quads[:, 1]] - V[quads[:, 3]], axis=1)
    t1 = np.where((diag_ac <= diag_bd)[:, None], quads[:, [0, 1, 2]], quads[:, [0, 1, 3]])
    t2 = np.where((diag_ac <= diag_bd)[:, None], quads[:, [0, 2, 3]], quads[:, [1, 2, 3]])
    F = np.stack([t1, t2], axis=1).reshape(-1, 3)
    uv = np.stack([np.tile(np.arange(n) / n, R), np.repeat(np.arange(R) / (R - 1), n)], axis=1)
    return V, F, uv


def tube_from_contours(
    contours: Float[ArrayLike, "n_rings n_pts 3"] | list, n_points: int | None = None, **kwargs
) -> MeshSurface:
    """A periodic `MeshSurface` through stacked closed contours, the sampling as correspondence.

    Ring `r` (of `R`) and point `k` (of `n`) become vertex `r n + k` with
    parameter coordinates `uv = (k / n, r / (R - 1))`: `s` runs around each
    contour (periodic), `t` from the first contour (`t = 0`) to the last
    (`t = 1`). Consecutive rings are joined by quads split along the shorter
    diagonal. Two tubes built from contours sampled alike therefore correspond
    point by point (the initial correspondence that `relax` refines).

    **Arguments:**

    - `contours`: array (R, n, 3) or a list of R arrays (n_r, 3) of closed
      polylines (R >= 2, no need to repeat the first point). All must wind the
      same way around the tube axis and start at corresponding points.
    - `n_points`: resample every contour to this many points, equally spaced by
      arc length from its first point (needed when the counts differ).
    - `kwargs`: passed to `MeshSurface` (e.g. `resolution`).

    **Returns:** `MeshSurface(V, F, uv, periodic_s=True)`.
    """
    V, F, uv = tube_mesh_from_contours(contours, n_points)
    return MeshSurface(V, F, uv, periodic_s=True, **kwargs)
