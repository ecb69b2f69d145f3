"""A start for the relaxation of two closed meshes that does not assume their spherical maps differ
by a rotation: the closest points after a rigid fit in 3D.

Two spherical parameterisations of one closed shape (each conformal, then balanced to near-equal
area) agree only up to a rotation where the shape is round. An elongated one is far from
conformally round, and area balancing is not unique: measured on a capsule (radius 1, length 5,
one bump) and a re-meshed, permuted, moved copy of it, the best rotation between the two maps
leaves a median 0.34 rad (20 degrees) between corresponding points, and the relaxation, which
refines locally, ended 4.5 (of a size of 5) from the truth. In 3D the two copies overlay: after
a rigid fit (principal axes or the alignment, refined by iterative closest points) the closest
point of each reference grid point on the deformed mesh is a start whose error is the
closest-point error.
"""

from __future__ import annotations

import numpy as np

ICP_ITERATIONS = 10
CLEARLY_CLOSER = 0.8  # another rigid fit replaces the alignment's below this RMS ratio


def _kabsch(P, Q):
    """The rigid motion `x -> x @ A.T + b` that best takes points `P` onto `Q` (least squares)."""
    cp, cq = P.mean(axis=0), Q.mean(axis=0)
    U, _, Vt = np.linalg.svd((Q - cq).T @ (P - cp))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    A = U @ D @ Vt
    return A, cq - cp @ A.T


def orthogonal_fit(x, y) -> np.ndarray:
    """The orthogonal matrix `Q` (a rotation or a reflection) with `Q x_i` nearest `y_i`."""
    U, _, Vt = np.linalg.svd(np.asarray(y, np.float64).T @ np.asarray(x, np.float64))
    return U @ Vt


def closest_point_params(reference, deformed, R, x) -> np.ndarray:
    """Where the reference's grid points (unit vectors `x` (N, 3) on its spherical map) land on
    the closed `deformed` mesh by closest point, as parameters of `deformed` (its own spherical
    map; unit vectors (N, 3)), after a rigid fit of the reference's vertices onto `deformed`
    (`rigid_fit`)."""
    x = np.asarray(x, np.float64)
    V, F = np.asarray(deformed.V, np.float64), np.asarray(deformed.F, np.int64)
    closest = _closest_points(V, F)
    A, b = rigid_fit(reference, deformed, R, closest)
    P = np.asarray(reference(x), np.float64)
    _, face, cp = closest(P @ A.T + b)
    bary = _barycentric(cp, V[F[face]])
    X = np.asarray(deformed.uv, np.float64)
    phi = np.einsum("nk,nkd->nd", bary, X[F[face]])
    return phi / np.linalg.norm(phi, axis=1, keepdims=True)


def _closest_points(V, F):
    """`X -> (squared distances, faces, closest points)` of points `X` on the mesh `(V, F)`
    (`igl.point_mesh_squared_distance`; its AABB tree built once where `igl.AABB` exists: the
    ICP below asks ~440 times, and rebuilding the tree was half of each query)."""
    import igl

    if not hasattr(igl, "AABB"):
        return lambda X: igl.point_mesh_squared_distance(X, V, F)
    tree = igl.AABB()
    tree.init(V, F)
    return lambda X: tree.squared_distance(V, F, np.ascontiguousarray(X))


def rigid_fit(reference, deformed, R, closest=None):
    """The rigid motion `(A, b)` (`x -> x @ A.T + b`) of the reference's vertices onto the
    deformed mesh with the least RMS closest-point distance after iterative closest points
    (`ICP_ITERATIONS` rounds, then four times as many for the best three), from each of 25 starts: the principal axes of the two vertex clouds
    aligned, the longest either way round and the others turned about it every 30 degrees (the
    other two axes of an elongated shape are nearly degenerate), and the fit of `reference(x)` to
    `deformed(R x)` at the reference's vertices (`R` the alignment of the parameter spheres).
    The alignment's fit is kept unless another is `CLEARLY_CLOSER`. `closest`:
    `_closest_points` of the deformed mesh (built here by default)."""
    P = np.asarray(reference.V, np.float64)
    V, F = np.asarray(deformed.V, np.float64), np.asarray(deformed.F, np.int64)
    closest = _closest_points(V, F) if closest is None else closest
    x = np.asarray(reference.uv, np.float64)
    starts = [_kabsch(P, np.asarray(deformed(x @ np.asarray(R, np.float64).T), np.float64))]
    ep, eq = _axes(P), _axes(V)
    for flip in (1.0, -1.0):  # the long axis either way, and every 30 degrees about it
        for a in np.radians(np.arange(0, 360, 30)):
            c, s_ = np.cos(a), np.sin(a)
            turn = np.array([[flip, 0.0, 0.0], [0.0, c, -s_], [0.0, s_, c]]) @ np.diag([1.0, 1.0, flip])
            A = eq @ turn @ ep.T
            starts.append((A, V.mean(axis=0) - P.mean(axis=0) @ A.T))
    def icp(A, b, rounds):
        for _ in range(rounds):
            A, b = _kabsch(P, closest(P @ A.T + b)[2])
        return A, b, float(np.sqrt(np.mean(closest(P @ A.T + b)[0])))

    aligned = icp(*starts[0], 5 * ICP_ITERATIONS)
    fits = sorted((icp(A, b, ICP_ITERATIONS) for A, b in starts[1:]), key=lambda f: f[2])
    best = min((icp(A, b, 4 * ICP_ITERATIONS) for A, b, _ in fits[:3]), key=lambda f: f[2])
    # the alignment's fit unless another is clearly closer: on a symmetric shape the copies tie,
    # and the alignment (or its landmarks) chose among them
    return (best if best[2] < CLEARLY_CLOSER * aligned[2] else aligned)[:2]


def _axes(P):
    """Principal axes (columns, descending variance) of a point cloud, as a proper rotation."""
    w, E = np.linalg.eigh(np.cov((P - P.mean(axis=0)).T))
    E = E[:, ::-1]
    if np.linalg.det(E) < 0:
        E[:, 2] *= -1
    return E


def _barycentric(p, T):
    """Barycentric coordinates (N, 3) of points `p` (N, 3) in triangles `T` (N, 3, 3)."""
    v0, v1, v2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 0], p - T[:, 0]
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = np.where(np.abs(d00 * d11 - d01 * d01) > 0, d00 * d11 - d01 * d01, 1.0)
    v, w = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
    return np.clip(np.stack([1 - v - w, v, w], axis=1), 0.0, 1.0)
