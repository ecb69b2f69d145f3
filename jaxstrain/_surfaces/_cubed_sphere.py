"""The equiangular cubed sphere: a quasi-uniform structured grid on the unit sphere.

Six faces of `n x n` cells. Face `c` has the frame `FACE_FRAMES[c] = (e, e1, e2)` (rows, right
handed: `e1 x e2 = e`, so `(e1, e2)` runs counter-clockwise seen from outside); a point `p` with
`p . e` largest lies on face `c`, with gnomonic coordinates `a = p.e1 / p.e`, `b = p.e2 / p.e` in
`[-1, 1]` and equiangular coordinates `xi = arctan(a)`, `eta = arctan(b)` in `[-pi/4, pi/4]`.
Grid points are the cell centres `xi_i = -pi/4 + (i + 1/2) pi / (2 n)`, flat index
`c n^2 + i n + j` (so `points.reshape(6, n, n, 3)` is the face-major layout); no point lies on a
cube edge or corner.

Neighbours follow `jaxstrain._relax._grid.OFFSETS` (the 8 offsets `(di, dj)` in the centre's face
coordinates). Across a face edge the neighbour is the cell on the next face that shares the
cell edge (or corner, for diagonals): the equiangular cell edges of two faces match along the cube
edge. At the 24 cells that touch one of the 8 cube corners, where 3 faces (3 cells) meet, the
diagonal neighbour across the corner does not exist: its slot holds the centre itself with weight
0 (`weights`, like a non-periodic border in `jaxstrain._relax._grid.neighbour_weights`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

# rows: axis e, first tangent e1, second tangent e2 (e1 x e2 = e)
FACE_FRAMES = np.array(
    [
        [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        [[-1, 0, 0], [0, 0, 1], [0, 1, 0]],
        [[0, 1, 0], [0, 0, 1], [1, 0, 0]],
        [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
        [[0, 0, 1], [1, 0, 0], [0, 1, 0]],
        [[0, 0, -1], [0, 1, 0], [1, 0, 0]],
    ],
    dtype=np.float64,
)

# the 8 neighbour offsets, same order as jaxstrain._relax._grid.OFFSETS
OFFSETS = np.array(
    [(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)], dtype=np.int32
)


def cube_face_coords(P):
    """Cube face and equiangular coordinates of points on the sphere (NumPy).

    **Arguments:** `P`: (N, 3) non-zero vectors (need not be unit).

    **Returns:** `(face (N,), u (N,), v (N,))`, `u, v` in `[0, 1]`: `u = (xi / (pi/4) + 1) / 2`.
    """
    P = np.asarray(P, dtype=np.float64)
    proj = P @ FACE_FRAMES[:, 0].T  # N, 6
    face = np.argmax(proj, axis=1)
    fr = FACE_FRAMES[face]
    den = proj[np.arange(len(P)), face]
    a = np.einsum("ij,ij->i", P, fr[:, 1]) / den
    b = np.einsum("ij,ij->i", P, fr[:, 2]) / den
    u = 0.5 * (np.arctan(a) / (np.pi / 4) + 1.0)
    v = 0.5 * (np.arctan(b) / (np.pi / 4) + 1.0)
    return face, np.clip(u, 0.0, 1.0), np.clip(v, 0.0, 1.0)


def cube_cell_of(P, n: int):
    """Flat cell index `c n^2 + i n + j` (N,) of the cubed-sphere cell holding each point of `P`."""
    face, u, v = cube_face_coords(P)
    i = np.clip(np.floor(u * n).astype(np.int64), 0, n - 1)
    j = np.clip(np.floor(v * n).astype(np.int64), 0, n - 1)
    return face * n * n + i * n + j


def _face_points(n: int, ks):
    """Unit vectors (6, len, len, 3) at equiangular angles `ks` (fractions of pi/2 from -pi/4)."""
    return face_grid_points(np.tan(-np.pi / 4 + ks * (np.pi / 2)))


def face_grid_points(t):
    """Unit vectors (6, len, len, 3) of the grids `(t_i, t_j)` of gnomonic coordinates on each
    cube face (`FACE_FRAMES`: the face centre plus `t_i` and `t_j` times its two axes)."""
    A, B = np.meshgrid(t, t, indexing="ij")
    Y = (
        FACE_FRAMES[:, None, None, 0]
        + A[None, :, :, None] * FACE_FRAMES[:, None, None, 1]
        + B[None, :, :, None] * FACE_FRAMES[:, None, None, 2]
    )
    return Y / np.linalg.norm(Y, axis=-1, keepdims=True)


def _solid_angle(a, b, c):
    num = np.einsum("...j,...j->...", a, np.cross(b, c))
    den = 1.0 + np.sum(a * b, -1) + np.sum(b * c, -1) + np.sum(c * a, -1)
    return 2.0 * np.arctan2(num, den)


@dataclass(frozen=True)
class CubedSphere:
    """An equiangular cubed-sphere grid (see the module docstring). Arrays are NumPy.

    - `n`: cells per face side; `size = 6 n^2` points.
    - `points` (6n^2, 3): unit vectors at the cell centres (`points.reshape(6, n, n, 3)`).
    - `neighbours` (6n^2, 8): flat indices of the 8 neighbours in `OFFSETS` order; a missing
      diagonal (the 24 corner cells) holds the centre's own index.
    - `weights` (6n^2, 8): 1 for a neighbour, 0 for the missing diagonal.
    - `reverse` (6n^2, 8): slot `k'` with `neighbours[neighbours[p, k], k'] == p` (-1 if missing):
      the transpose of the stencil as a gather (`scatter_neighbours` without a scatter).
    - `frames` (6n^2, 3, 2): orthonormal tangent frames `(t1, t2)`, `t1` along increasing `i`
      (`d point / d xi`), `t2 = normal x t1`; right-handed with the outward normal.
    - `cell_areas` (6n^2,): solid angle of each grid cell (sums to `4 pi`).
    - `dual_quads` (6n^2 - 6, 4), `dual_triangles` (8, 3): the grid points around each cell
      corner (4 around ordinary corners, 3 around the cube corners), counter-clockwise seen from
      outside: the cells of the point grid, e.g. for a fold check (`det > 0` for each corner
      triangle).
    """

    n: int
    points: np.ndarray
    neighbours: np.ndarray
    weights: np.ndarray
    reverse: np.ndarray
    frames: np.ndarray
    cell_areas: np.ndarray
    dual_quads: np.ndarray
    dual_triangles: np.ndarray

    @property
    def size(self) -> int:
        return 6 * self.n * self.n

    @property
    def grid_points(self) -> np.ndarray:
        """Points in face-major layout (6, n, n, 3)."""
        return self.points.reshape(6, self.n, self.n, 3)


def cubed_sphere(n: int) -> CubedSphere:
    """Build the equiangular cubed-sphere grid with `n x n` cells on each of the 6 faces.

    **Arguments:** `n`: cells per face side (an integer >= 2).

    **Returns:** a `CubedSphere` (points, 8-neighbour table, weights, reverse slots, tangent
    frames, cell areas, dual cells); see its docstring and the module docstring for the
    conventions (the missing diagonal at the cube corners has weight 0 and points to the centre).
    """
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 2:
        raise ValueError(f"cubed_sphere: n must be an integer >= 2, got {n!r}")
    return _cubed_sphere(int(n))


@functools.lru_cache(maxsize=16)
def _cubed_sphere(n: int) -> CubedSphere:
    """`cubed_sphere(n)`, built once per `n` (9 ms at n = 8, 46 ms at n = 24; a warm `relax` on the
    sphere asked for it five times), its arrays read-only: every caller shares them."""
    N = 6 * n * n
    centres = _face_points(n, (np.arange(n) + 0.5) / n).reshape(N, 3)
    vid, corner_xyz = _corner_vertices(n)
    # cell -> its 4 corner vertices, by local corner (a, b)
    cv = np.stack([vid[:, a : a + n, b : b + n] for a in (0, 1) for b in (0, 1)], -1)
    cv = cv.reshape(N, 2, 2)
    vc, cnt = _vertex_cells(cv, corner_xyz.shape[0])
    nbr, weights, reverse = _stencil(cv, vc)
    # cell areas (solid angles of the spherical quads)
    q = corner_xyz[cv.reshape(N, 4)]  # corners (0,0), (0,1), (1,0), (1,1)
    area = _solid_angle(q[:, 0], q[:, 2], q[:, 3]) + _solid_angle(q[:, 0], q[:, 3], q[:, 1])
    ring = functools.partial(_dual_ring, vc, corner_xyz, centres)
    arrays = dict(
        points=centres,
        neighbours=nbr,
        weights=weights,
        reverse=reverse,
        frames=_tangent_frames(centres, n),
        cell_areas=area,
        dual_quads=np.asarray(ring(np.flatnonzero(cnt == 4), 4), dtype=np.int64).reshape(-1, 4),
        dual_triangles=np.asarray(ring(np.flatnonzero(cnt == 3), 3), dtype=np.int64).reshape(-1, 3),
    )
    for a in arrays.values():
        a.flags.writeable = False
    return CubedSphere(n=n, **arrays)


def _corner_vertices(n: int):
    """`(vid (6, n+1, n+1), xyz (#vertices, 3))`: the shared vertex at each face's cell corners."""
    corners = _face_points(n, np.arange(n + 1) / n)  # 6, n+1, n+1, 3
    # exact identity of the cell corners: every coordinate of a corner on the cube surface is one
    # of t_k = tan(-pi/4 + k pi/(2n)), k = 0..n, with t_{n-k} = -t_k; key the corner by those k
    kk = np.arange(n + 1)
    K = np.zeros((6, n + 1, n + 1, 3), dtype=np.int64)
    for c in range(6):
        e, e1, e2 = FACE_FRAMES[c]
        for axis_vec, idx in ((e, np.full((n + 1, n + 1), n)), (e1, kk[:, None]), (e2, kk[None, :])):
            ax = int(np.flatnonzero(axis_vec)[0])
            s = axis_vec[ax]
            K[c, :, :, ax] = np.broadcast_to(idx if s > 0 else n - idx, (n + 1, n + 1))
    keys = K.reshape(-1, 3)
    code = keys[:, 0] * (n + 1) ** 2 + keys[:, 1] * (n + 1) + keys[:, 2]
    vid = np.unique(code, return_inverse=True)[1]
    vid = vid.reshape(6, n + 1, n + 1)
    corner_xyz = np.zeros((vid.max() + 1, 3))
    corner_xyz[vid.ravel()] = corners.reshape(-1, 3)
    return vid, corner_xyz


def _vertex_cells(cv, nvert: int):
    """`(vc (nvert, 4), count (nvert,))`: the up to 4 cells at each corner vertex (-1: none)."""
    vc = np.full((nvert, 4), -1, dtype=np.int64)
    flat_v = cv.reshape(cv.shape[0], 4)
    order = np.argsort(flat_v.ravel(), kind="stable")
    sv = flat_v.ravel()[order]
    cells_sorted = order // 4
    start = np.searchsorted(sv, np.arange(nvert))
    cnt = np.bincount(sv, minlength=nvert)
    rank = np.arange(sv.size) - start[sv]
    vc[sv, rank] = cells_sorted
    return vc, cnt


def _stencil(cv, vc):
    """`(neighbours, weights, reverse)` (N, 8) in `OFFSETS` order (see `CubedSphere`)."""
    N = cv.shape[0]
    p_idx = np.arange(N)
    nbr = np.full((N, 8), -1, dtype=np.int64)

    def others(v):  # (N, 4) cells at vertices v (N,), excluding the centre cell
        c = vc[v]
        return np.where(c == p_idx[:, None], -1, c)

    # edge neighbours first: the other cell holding both corners of the shared cell edge
    slot = {tuple(o): k for k, o in enumerate(OFFSETS.tolist())}
    for (di, dj) in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        if di:
            a = 0 if di < 0 else 1
            va, vb = cv[:, a, 0], cv[:, a, 1]
        else:
            b = 0 if dj < 0 else 1
            va, vb = cv[:, 0, b], cv[:, 1, b]
        ca, cb = others(va), others(vb)
        common = (ca[:, :, None] == cb[:, None, :]) & (ca[:, :, None] >= 0)
        hit = common.any(axis=2)
        assert np.all(hit.sum(axis=1) == 1)
        nbr[:, slot[(di, dj)]] = ca[p_idx, np.argmax(hit, axis=1)]
    # diagonals: the cell at the shared corner that is neither the centre nor an edge neighbour
    for (di, dj) in ((-1, -1), (1, -1), (-1, 1), (1, 1)):
        v = cv[:, 0 if di < 0 else 1, 0 if dj < 0 else 1]
        c = others(v)
        e1n, e2n = nbr[:, slot[(di, 0)]], nbr[:, slot[(0, dj)]]
        ok = (c >= 0) & (c != e1n[:, None]) & (c != e2n[:, None])
        assert np.all(ok.sum(axis=1) <= 1)
        nbr[:, slot[(di, dj)]] = np.where(ok.any(axis=1), c[p_idx, np.argmax(ok, axis=1)], -1)
    weights = (nbr >= 0).astype(np.float64)
    missing = nbr < 0
    nbr = np.where(missing, p_idx[:, None], nbr)
    # reverse slots
    back = nbr[nbr] == p_idx[:, None, None]  # N, 8, 8
    back &= ~missing[nbr]
    reverse = np.where(back.any(axis=2) & ~missing, np.argmax(back, axis=2), -1)
    return nbr, weights, reverse


def _tangent_frames(centres, n: int):
    """Frames (N, 3, 2): `t1` = the face's `e1` in the tangent plane (d point / d xi)."""
    face = np.repeat(np.arange(6), n * n)
    e1 = FACE_FRAMES[face, 1]
    t1 = e1 - np.sum(e1 * centres, axis=1, keepdims=True) * centres
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(centres, t1)
    return np.stack([t1, t2], axis=-1)


def _dual_ring(vc, corner_xyz, centres, sel, m: int):
    """The grid points around each corner vertex `sel` (`m` each), counter-clockwise."""
    cs = vc[sel, :m]
    nrm = corner_xyz[sel]
    ref = np.cross(nrm, [0.3, 0.5, 0.7])
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    ref2 = np.cross(nrm, ref)
    d = centres[cs] - nrm[:, None]
    ang = np.arctan2(np.einsum("vkj,vj->vk", d, ref2), np.einsum("vkj,vj->vk", d, ref))
    return np.take_along_axis(cs, np.argsort(ang, axis=1), axis=1)


def default_sphere_n(*surfaces) -> int:
    """A grid size from the meshes: `6 n^2` near a quarter of the smaller vertex count, `n` in
    [8, 32]; 16 when no surface is a mesh."""
    counts = [int(s.V.shape[0]) for s in surfaces if hasattr(s, "V") and hasattr(s, "F")]
    if not counts:
        return 16
    return int(np.clip(round(np.sqrt(min(counts) / 24.0)), 8, 32))
