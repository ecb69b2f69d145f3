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
ICP_POINTS = 256  # reference vertices the rigid fits move (a fixed random subset of larger meshes)
SCREEN_POINTS = 128  # of those, the ones that rank the 25 starts (64 ranked the capsule's wrongly)
PLANE_ITERATIONS = 10  # point-to-plane rounds of the best fits
CLEARLY_CLOSER = 0.8  # another rigid fit replaces the alignment's below this RMS ratio


def _kabsch(P, Q):
    """The rigid motions `x -> x @ A[k].T + b[k]` that best take points `P` (m, 3) onto each
    `Q[k]` (K, m, 3) (least squares): `A` (K, 3, 3), `b` (K, 3)."""
    cp, cq = P.mean(axis=0), Q.mean(axis=1)
    U, _, Vt = np.linalg.svd(np.einsum("kmi,mj->kij", Q - cq[:, None], P - cp))
    D = np.ones((len(Q), 3))
    D[:, 2] = np.sign(np.linalg.det(U @ Vt))
    A = (U * D[:, None]) @ Vt
    return A, cq - np.einsum("kij,j->ki", A, cp)


def orthogonal_fit(x, y) -> np.ndarray:
    """The orthogonal matrix `Q` (a rotation or a reflection) with `Q x_i` nearest `y_i`."""
    U, _, Vt = np.linalg.svd(np.asarray(y, np.float64).T @ np.asarray(x, np.float64))
    return U @ Vt


def closest_point_params(reference, deformed, R, x, memo=None) -> np.ndarray:
    """Where the reference's grid points (unit vectors `x` (N, 3) on its spherical map) land on
    the closed `deformed` mesh by closest point, as parameters of `deformed` (its own spherical
    map; unit vectors (N, 3)), after a rigid fit of the reference's vertices onto `deformed`
    (`rigid_fit`; `memo` a `ClosestMemo` of the deformed mesh, shared by the fits of one pair)."""
    x = np.asarray(x, np.float64)
    V, F = np.asarray(deformed.V, np.float64), np.asarray(deformed.F, np.int64)
    memo = ClosestMemo(V, F) if memo is None else memo
    A, b = rigid_fit(reference, deformed, R, memo=memo)
    P = np.asarray(reference(x), np.float64)
    _, face, cp = memo.closest(P @ A.T + b)
    bary = _barycentric(cp, V[F[face]])
    X = np.asarray(deformed.uv, np.float64)
    phi = np.einsum("nk,nkd->nd", bary, X[F[face]])
    return phi / np.linalg.norm(phi, axis=1, keepdims=True)


def _closest_points(V, F):
    """`X -> (squared distances, faces, closest points)` of points `X` on the mesh `(V, F)`
    (`igl.point_mesh_squared_distance`; its AABB tree built once where `igl.AABB` exists, and
    kept per mesh by `relax` (`closest_memo`): the fit and the start ask 23 times (440 before the
    batched fit), and rebuilding the tree was half of each query). Measured on a re-meshed LV
    pair (3k faces): 0.15 s of queries, most of the closest-point start; they hold the GIL, so
    neither a thread nor their pieces run beside the alignment's device work saved time (tried)."""
    import igl

    if not hasattr(igl, "AABB"):
        return lambda X: igl.point_mesh_squared_distance(X, V, F)
    tree = igl.AABB()
    tree.init(V, F)
    return lambda X: tree.squared_distance(V, F, np.ascontiguousarray(X))


class ClosestMemo:
    """The closest points of the deformed mesh `(V, F)` for `rigid_fit`, remembered per start:
    `memo(X, K)`, the moved points of `K` starts stacked (K m, 3), asks the mesh (`closest`,
    default `_closest_points`, built on first use) only for the starts whose points it has not
    seen; the same points get the same answers, so a fit gives what it gives without the memo,
    bit for bit. The fits from several alignments of one pair (`choose_by_relaxation`'s
    alternatives, then the chosen one again) differ only in the alignment's start: 24 of their
    25 starts, and the fit from an alignment already tried, are answered from the memo."""

    def __init__(self, V, F, closest=None):
        self._V, self._F, self._closest = V, F, closest
        self._known: dict[bytes, tuple] = {}

    @classmethod
    def of_mesh(cls, mesh):
        """A memo of the `MeshSurface` `mesh`, its AABB tree built once per mesh (`derived`)."""
        from .._util.derived import derived

        V, F = np.asarray(mesh.V, np.float64), np.asarray(mesh.F, np.int64)
        return cls(V, F, derived(mesh, "closest-points", lambda: _closest_points(V, F), mesh.V, mesh.F))

    @property
    def closest(self):
        """The mesh's `_closest_points`."""
        if self._closest is None:
            self._closest = _closest_points(self._V, self._F)
        return self._closest

    def __call__(self, X, K: int):
        X = np.ascontiguousarray(X).reshape(K, -1, 3)
        keys = [x.tobytes() for x in X]
        miss = [k for k, key in enumerate(keys) if key not in self._known]
        if miss:
            m = X.shape[1]
            d, face, cp = self.closest(np.ascontiguousarray(X[miss].reshape(-1, 3)))
            for j, k in enumerate(miss):
                self._known[keys[k]] = (d[j * m : (j + 1) * m], face[j * m : (j + 1) * m], cp[j * m : (j + 1) * m])
            if len(miss) == K:
                return d, face, cp
        parts = [self._known[key] for key in keys]
        return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


def rigid_fit(reference, deformed, R, closest=None, memo=None):
    """The rigid motion `(A, b)` (`x -> x @ A.T + b`) of the reference's vertices onto the
    deformed mesh with the least RMS closest-point distance, from each of 25 starts: the
    principal axes of the two vertex clouds aligned, the longest either way round and the others
    turned about it every 30 degrees (the other two axes of an elongated shape are nearly
    degenerate), and the fit of `reference(x)` to `deformed(R x)` at the reference's vertices
    (`R` the alignment of the parameter spheres). Every start takes `ICP_ITERATIONS` rounds of
    iterative closest points (point to point, `SCREEN_POINTS` of the reference's vertices); the
    alignment's and the best three then take `PLANE_ITERATIONS` rounds point to plane
    (`_plane_step`, `ICP_POINTS` vertices: a fixed random subset, the first `SCREEN_POINTS` of it
    screen). The alignment's fit is kept unless another is `CLEARLY_CLOSER`. Every start of a
    round is in one closest-point query. `closest`: `_closest_points` of the deformed mesh (built
    here by default); `memo`: a `ClosestMemo` of it instead (shared by the fits of one pair)."""
    P = np.asarray(reference.V, np.float64)
    V, F = np.asarray(deformed.V, np.float64), np.asarray(deformed.F, np.int64)
    memo = ClosestMemo(V, F, closest) if memo is None else memo
    ep, eq, shift = _axes(P), _axes(V), V.mean(axis=0) - P.mean(axis=0)
    keep = np.random.default_rng(0).permutation(len(P))[:ICP_POINTS]
    P, x = P[keep], np.asarray(reference.uv, np.float64)[keep]
    A0, b0 = _kabsch(P, np.asarray(deformed(x @ np.asarray(R, np.float64).T), np.float64)[None])
    As, bs = [A0[0]], [b0[0]]
    for flip in (1.0, -1.0):  # the long axis either way, and every 30 degrees about it
        for a in np.radians(np.arange(0, 360, 30)):
            c, s_ = np.cos(a), np.sin(a)
            turn = np.array([[flip, 0.0, 0.0], [0.0, c, -s_], [0.0, s_, c]]) @ np.diag([1.0, 1.0, flip])
            As.append(eq @ turn @ ep.T)
            bs.append(shift + P.mean(axis=0) - P.mean(axis=0) @ As[-1].T)
    A, b, S = np.stack(As), np.stack(bs), P[:SCREEN_POINTS]
    K = len(A)
    for _ in range(ICP_ITERATIONS):  # point to point: ranks the starts' basins
        A, b = _kabsch(S, memo(_moved(S, A, b), K)[2].reshape(K, len(S), 3))
    d2 = memo(_moved(S, A, b), K)[0].reshape(K, len(S))
    pick = np.concatenate([[0], 1 + np.argsort(d2[1:].mean(axis=1), kind="stable")[:3]])  # alignment's, best 3
    A, b = A[pick], b[pick]
    K = len(A)
    normals = _face_normals(V, F)
    for _ in range(PLANE_ITERATIONS):
        A, b = _plane_step(P, A, b, lambda X: memo(X, K), normals)
    rms = np.sqrt(memo(_moved(P, A, b), K)[0].reshape(K, len(P)).mean(axis=1))
    best = 1 + int(np.argmin(rms[1:]))
    # the alignment's fit unless another is clearly closer: on a symmetric shape the copies tie,
    # and the alignment (or its landmarks) chose among them
    k = best if rms[best] < CLEARLY_CLOSER * rms[0] else 0
    return A[k], b[k]


def _face_normals(V, F):
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), np.finfo(float).tiny)


def _plane_step(P, A, b, closest, normals):
    """One point-to-plane round for each rigid motion `(A[k], b[k])` of the points `P` (m, 3):
    the small turn `w` and shift `t` about the moved points' centre `c` that minimise
    `sum ((X + w x (X - c) + t - q) . n)^2` (`q` the closest points on the mesh, `n` their
    faces' normals), damped by `1e-6` of its trace where a direction slides (a surface of
    revolution)."""
    K, m = len(A), len(P)
    X = _moved(P, A, b)
    _, face, q = closest(X)
    X, q, n = X.reshape(K, m, 3), q.reshape(K, m, 3), normals[face].reshape(K, m, 3)
    c = X.mean(axis=1)
    J = np.concatenate([np.cross(X - c[:, None], n), n], axis=-1)  # (K, m, 6)
    H = np.einsum("kmi,kmj->kij", J, J)
    H += 1e-6 * np.trace(H, axis1=1, axis2=2)[:, None, None] * np.eye(6)
    d = -np.linalg.solve(H, np.einsum("kmi,km->ki", J, np.sum((X - q) * n, axis=-1))[..., None])[..., 0]
    W = _rotation(d[:, :3])
    return W @ A, np.einsum("kij,kj->ki", W, b - c) + c + d[:, 3:]


def _rotation(w):
    """Rotation matrices (K, 3, 3) of rotation vectors `w` (K, 3) (Rodrigues)."""
    th = np.linalg.norm(w, axis=1)[:, None, None]
    Kx = np.zeros((len(w), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    Kx -= np.swapaxes(Kx, 1, 2)
    s = np.where(th > 1e-12, np.sin(th) / np.maximum(th, 1e-12), 1.0)
    c = np.where(th > 1e-12, (1 - np.cos(th)) / np.maximum(th, 1e-12) ** 2, 0.5)
    return np.eye(3) + s * Kx + c * Kx @ Kx


def _moved(P, A, b):
    """`P` (m, 3) moved by each rigid motion `(A[k], b[k])`, stacked: (K m, 3), contiguous."""
    return np.ascontiguousarray((np.einsum("mj,kij->kmi", P, A) + b[:, None]).reshape(-1, 3))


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
