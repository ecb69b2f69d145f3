"""Are two meshes the same surface up to a rigid motion? (A guard for correspondences through the
parameter domain: the strain between two copies of one surface must be about 0.)"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SAME_RTOL = 1e-3  # Hausdorff distance below this fraction of the bounding-box diagonal


@dataclass(frozen=True)
class SameSurface:
    """Result of `same_surface`: `same` and the measured symmetric (vertex-to-surface) Hausdorff
    distance after the best rigid motion found (`rotation` (3, 3), `translation` (3,): `b ~ a R^T + t`),
    also relative to the bounding-box diagonal of `a`."""

    same: bool
    hausdorff: float
    relative: float
    rotation: np.ndarray
    translation: np.ndarray


def _distances(P, V, F):
    import igl

    d2, _, closest = igl.point_mesh_squared_distance(
        np.ascontiguousarray(P, dtype=np.float64), np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int64)
    )
    return np.sqrt(np.maximum(np.asarray(d2), 0.0)), np.asarray(closest)


def _hausdorff(Va, Fa, Vb, Fb) -> float:
    return max(float(_distances(Va, Vb, Fb)[0].max()), float(_distances(Vb, Va, Fa)[0].max()))


def _area_moments(V, F):
    """Total area, area-weighted centroid and second-moment eigen-decomposition of a mesh."""
    p = V[F]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    c = p.mean(axis=1)
    total = float(area.sum())
    centre = (area[:, None] * c).sum(0) / max(total, np.finfo(float).tiny)
    d = c - centre
    cov = (area[:, None, None] * d[:, :, None] * d[:, None, :]).sum(0) / max(total, np.finfo(float).tiny)
    w, axes = np.linalg.eigh(cov)
    return total, centre, w, axes


def _kabsch(A, B):
    """Rotation R and translation t minimising |A R^T + t - B|."""
    ca, cb = A.mean(0), B.mean(0)
    H = (A - ca).T @ (B - cb)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    R = Vt.T @ D @ U.T
    return R, cb - ca @ R.T


def _icp(Va, R, t, closest, diag: float, iterations: int):
    """Rigid ICP: `(R, t, mean distance)` after at most `iterations` Kabsch steps to `closest(P)`."""
    for _ in range(iterations):
        target = closest(Va @ R.T + t)
        R_new, t_new = _kabsch(Va, target)
        step = np.abs(R_new - R).max() + np.abs(t_new - t).max() / diag
        R, t = R_new, t_new
        if step < 1e-12:
            break
    return R, t, float(np.mean(np.linalg.norm(Va @ R.T + t - closest(Va @ R.T + t), axis=1)))


def _rotations(n: int, seed: int = 0) -> np.ndarray:
    """`n` rotations spread over SO(3) (uniform random unit quaternions, fixed seed)."""
    from ._sphere_search import quaternion_matrices

    q = np.random.default_rng(seed).normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return quaternion_matrices(*q.T)


def _starts(tree, Va, ca, cb, axa, axb, keep: int = 3):
    """Starting rotations for ICP: the principal-axes alignments (4 proper orientations) and
    rotations spread over SO(3), ranked by a cheap score (vertex-to-vertex distance of a
    sample of `a`'s vertices, centroids matched); the best `keep`."""
    sample = Va[np.random.default_rng(1).choice(len(Va), size=min(len(Va), 256), replace=False)]
    signs = [np.diag([x, y, z]) for x in (1, -1) for y in (1, -1) for z in (1, -1)]
    pca = [R for R in (axb @ d @ axa.T for d in signs) if np.linalg.det(R) > 0]  # proper only
    candidates = np.concatenate([np.asarray(pca), _rotations(500)])
    score = [float(np.mean(tree.query((sample - ca) @ R.T + cb)[0])) for R in candidates]
    return candidates[np.argsort(score)[:keep]]


def same_surface(Va, Fa, Vb, Fb, rtol: float = SAME_RTOL, *, rigid: bool = True) -> SameSurface:
    """Whether meshes `a` and `b` are one surface, up to a rigid motion if `rigid`.

    First without moving `a`; then, if the two have the same area and second moments of area
    (within `10 * rtol`), by ICP (point to surface) from the best few of the principal-axes
    alignments and 500 rotations spread over SO(3).
    Same: symmetric vertex-to-surface Hausdorff distance `<= rtol` times `a`'s bounding-box
    diagonal. Cheap for meshes of thousands of faces (libigl's AABB tree).
    """
    Va = np.asarray(Va, np.float64)
    Vb = np.asarray(Vb, np.float64)
    Fa = np.asarray(Fa, np.int64)
    Fb = np.asarray(Fb, np.int64)
    diag = float(np.linalg.norm(np.ptp(Va, axis=0))) or 1.0
    eye, zero = np.eye(3), np.zeros(3)
    h = _hausdorff(Va, Fa, Vb, Fb)
    best = SameSurface(h <= rtol * diag, h, h / diag, eye, zero)
    if best.same or not rigid:
        return best
    area_a, ca, wa, axa = _area_moments(Va, Fa)
    area_b, cb, wb, axb = _area_moments(Vb, Fb)
    loose = 10.0 * rtol
    if abs(area_a - area_b) > loose * area_a or np.any(np.abs(wa - wb) > loose * max(wa.max(), 1e-300)):
        return best
    from scipy.spatial import cKDTree

    tree = cKDTree(Vb)
    fits = []
    for R in _starts(tree, Va, ca, cb, axa, axb, keep=8):  # closest vertices: fast, exact for a copy
        R, t, residual = _icp(Va, R, cb - ca @ R.T, lambda P: Vb[tree.query(P)[1]], diag, 40)
        fits.append((residual, R, t))
    for _, R, t in sorted(fits, key=lambda f: f[0])[:2]:  # then closest points on the surface
        R, t, _ = _icp(Va, R, t, lambda P: _distances(P, Vb, Fb)[1], diag, 30)
        h = _hausdorff(Va @ R.T + t, Fa, Vb, Fb)
        if h < best.hausdorff:
            best = SameSurface(h <= rtol * diag, h, h / diag, R, t)
        if best.same:
            break
    return best
