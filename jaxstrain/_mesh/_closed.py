"""Closed triangle meshes: the genus-0 check, capping holes, spherical triangle measures, distortion.

A spherical triangle (corners `X[F]` on the unit sphere) counts as flipped when `det[x0, x1, x2]
<= 0` (its chord plane does not have the origin behind it). With no flipped triangle, a total
spherical area of `4 pi` means the triangles cover the sphere once: the map is bijective.
"""

from __future__ import annotations

import numpy as np

from .._surfaces._cubed_sphere import cube_cell_of
from ._checks import check_mesh, face_areas, unused_and_repeating

SUPPORTED_CLOSED = (
    "supported: a closed, connected, manifold genus-0 mesh (-> the sphere), a disk (one boundary "
    "loop -> the unit square) or an annulus/open tube (two loops -> the periodic strip)"
)

# ----------------------------------------------------------------------------------------------
# input checks and small geometry helpers


def check_closed_genus0(V, F, name: str = "F"):
    """Check that `(V, F)` is a closed, connected, manifold, oriented genus-0 triangle mesh.

    Half-edge bookkeeping with integer keys (no `np.unique(axis=0)`): every directed edge must
    occur once and its twin once (closed, edge-manifold, consistently oriented), the faces
    around each vertex must form one fan (vertex-manifold), the vertex graph must be connected,
    and the Euler characteristic must be 2.

    **Arguments:**

    - `V`: #V by 3 vertex positions.
    - `F`: #F by 3 vertex indices (counter-clockwise seen from outside).

    **Returns:** `(V, F)` as float64 and int64 arrays.

    **Raises:** `ValueError` naming what is wrong: boundary loops (open), several components,
    genus > 0, non-manifold edges or vertices, inconsistent orientation, vertices in no face,
    faces repeating a vertex, zero-area faces, bad shapes.
    """
    import igl
    import scipy.sparse as sp
    from scipy.sparse import csgraph

    V, F = check_mesh(V, F, "V", name)
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    nv, nf = V.shape[0], F.shape[0]
    pre = "the mesh has no parameterisation" if name == "F" else f"the mesh of {name} has no parameterisation"
    _check_faces(F, nv, pre)
    src, dst, order, skey, n_open, n_edges = _half_edges(F, nv, pre)
    # components of the vertex graph
    adj = sp.coo_matrix((np.ones(src.size), (src, dst)), shape=(nv, nv))
    ncomp = int(csgraph.connected_components(adj, directed=False)[0])
    euler = nv - n_edges + nf
    problems = []
    if ncomp != 1:
        problems.append(
            f"it has {ncomp} connected components (separate surfaces: split it, e.g. with "
            "trimesh's split, and give each surface on its own)"
        )
    if n_open:
        n_loops = len(igl.boundary_loop_all(F))
        problems.append(
            f"it is open: {n_open} boundary edges in {n_loops} boundary loop(s) (close them, e.g. "
            "with cap_holes)"
        )
    if not problems:
        _check_fans(src, order, skey, nv, pre)
        if euler != 2:
            g = (2 - euler) // 2
            problems.append(
                f"it is a closed surface of genus {g} (a torus-like shape with {g} handle(s) or "
                "tunnel(s)), which maps to no sphere, square or strip; cut it along a loop around "
                "each handle into a tube or disk, or fill the tunnels"
            )
    if problems:
        raise ValueError(
            f"{pre}: " + "; ".join(problems)
            + f" ({nv} vertices, {n_edges} edges, {nf} faces, Euler characteristic {euler}); "
            + SUPPORTED_CLOSED
        )
    return V, F


def _check_faces(F, nv: int, pre: str) -> None:
    """Refuse vertices in no face and faces that repeat a vertex (`pre`: the message's start)."""
    unused, rep = unused_and_repeating(F, nv)
    if unused.size:
        raise ValueError(
            f"{pre}: V has {unused.size} vertices in no face (first {unused[:5].tolist()}); remove "
            f"them (e.g. trimesh's remove_unreferenced_vertices); {SUPPORTED_CLOSED}"
        )
    if rep.size:
        raise ValueError(f"{pre}: {rep.size} faces repeat a vertex (first {rep[:5].tolist()}); {SUPPORTED_CLOSED}")


def _half_edges(F, nv: int, pre: str):
    """`(src, dst, order, sorted keys, boundary edges, edges)` of the half-edges; refuses edges of
    more than two faces or used twice in one direction. `order` sorts the keys `src * nv + dst`."""
    src = F.ravel()  # half-edge h = 3 f + k runs F[f, k] -> F[f, k + 1]
    dst = F[:, [1, 2, 0]].ravel()
    key = src * nv + dst
    und = np.minimum(src, dst) * nv + np.maximum(src, dst)
    u_keys, u_cnt = np.unique(und, return_counts=True)
    if np.any(u_cnt > 2):
        bad = u_keys[u_cnt > 2]
        raise ValueError(
            f"{pre}: it is non-manifold: {bad.size} edges are shared by more than two faces "
            f"(first {[(int(k // nv), int(k % nv)) for k in bad[:3]]}); {SUPPORTED_CLOSED}"
        )
    order = np.argsort(key)
    skey = key[order]
    dup = skey[1:] == skey[:-1]
    if dup.any():
        raise ValueError(
            f"{pre}: it is not consistently oriented (or non-orientable): {int(dup.sum())} edges "
            "are used twice in the same direction (fix the winding, e.g. "
            f"trimesh.repair.fix_winding); {SUPPORTED_CLOSED}"
        )
    return src, dst, order, skey, int(np.sum(u_cnt == 1)), u_keys.size


def _check_fans(src, order, skey, nv: int, pre: str) -> None:
    """Refuse non-manifold vertices of a closed, consistently oriented mesh."""
    import scipy.sparse as sp
    from scipy.sparse import csgraph

    # fans: the half-edge h (i -> j) of face f is followed around i by the twin of the
    # half-edge (k -> i) of the same face; one cycle per vertex iff vertex-manifold
    nh = src.size
    prev_in_face = 3 * (np.arange(nh) // 3) + (np.arange(nh) + 2) % 3
    twin_key = src * nv + src[prev_in_face]  # twin of (k -> i) is (i -> k)
    pos = np.searchsorted(skey, twin_key)
    nxt = order[pos]
    g = sp.coo_matrix((np.ones(nh), (np.arange(nh), nxt)), shape=(nh, nh))
    n_fans, cyc = csgraph.connected_components(g, directed=True, connection="weak")
    if n_fans != nv:
        fans = np.zeros(nv, dtype=np.int64)
        np.add.at(fans, src[np.unique(cyc, return_index=True)[1]], 1)
        bad = np.flatnonzero(fans > 1)
        raise ValueError(
            f"{pre}: it is non-manifold at {bad.size} vertices (first {bad[:5].tolist()}): "
            f"the faces around them do not form one fan; {SUPPORTED_CLOSED}"
        )


def sphere_orientation(X, F):
    """`det[x0, x1, x2]` (#F,) of each spherical triangle: > 0 when it is not flipped."""
    x0, x1, x2 = X[F[:, 0]], X[F[:, 1]], X[F[:, 2]]
    return np.einsum("ij,ij->i", x0, np.cross(x1, x2))


def spherical_areas(X, F):
    """Areas (#F,) of the geodesic triangles with corners `X[F]` on the unit sphere.

    Signed solid angle (Van Oosterom & Strackee 1983): negative for flipped triangles.
    """
    a, b, c = X[F[:, 0]], X[F[:, 1]], X[F[:, 2]]
    num = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = 1.0 + np.einsum("ij,ij->i", a, b) + np.einsum("ij,ij->i", b, c) + np.einsum("ij,ij->i", c, a)
    return 2.0 * np.arctan2(num, den)


def is_bijective(X, F, tol: float = 1e-6) -> bool:
    """`True` when no spherical triangle is flipped and the triangles cover the sphere once."""
    if np.any(sphere_orientation(X, F) <= 0):
        return False
    return bool(abs(spherical_areas(X, F).sum() / (4 * np.pi) - 1.0) < tol)


def normalize_rows(X):
    """Rows of `X` scaled to unit length."""
    return X / np.linalg.norm(X, axis=1, keepdims=True)


def vertex_areas(V, F):
    """Barycentric vertex areas (#V,): a third of the area of each incident face."""
    a = face_areas(V, F) / 3.0
    return np.bincount(F.ravel(), weights=np.repeat(a, 3), minlength=V.shape[0])


# ----------------------------------------------------------------------------------------------
# closing holes


def cap_holes(V, F):
    """Close every boundary loop of a triangle mesh by a fan around an added centroid vertex.

    **Arguments:**

    - `V`: #V by 3 vertex positions.
    - `F`: #F by 3 faces, consistently oriented.

    **Returns:** `(V2, F2)`: `V2` is `V` with one vertex per boundary loop appended (the mean of
    the loop's vertices, in the order of `igl.boundary_loop_all`), `F2` is `F` followed by the
    fan faces, oriented like their neighbours (each boundary edge `a -> b` of a face gets the cap
    face `(b, a, centre)`). A mesh without boundary is returned unchanged (copies).
    """
    import igl

    V, F = check_mesh(V, F, "V", "F")
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    loops = igl.boundary_loop_all(F)
    if not loops:
        return V.copy(), F.copy()
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    # directed half-edges without a twin are the boundary edges, oriented by their face
    key = he[:, 0] * V.shape[0] + he[:, 1]
    twin = he[:, 1] * V.shape[0] + he[:, 0]
    bnd = he[~np.isin(key, twin)]
    nxt = dict(zip(bnd[:, 0].tolist(), bnd[:, 1].tolist(), strict=True))
    new_v, new_f = [], []
    for k, loop in enumerate(loops):
        loop = np.asarray(loop, dtype=np.int64)
        c = V.shape[0] + k
        new_v.append(V[loop].mean(axis=0))
        for a in loop.tolist():
            b = nxt[a]
            new_f.append((b, a, c))
    return np.vstack([V, np.asarray(new_v)]), np.vstack([F, np.asarray(new_f, dtype=np.int64)])



def _corner_angles(P, F):
    """Corner angles (#F, 3) of the flat triangles `P[F]`."""
    out = []
    for k in range(3):
        a = P[F[:, (k + 1) % 3]] - P[F[:, k]]
        b = P[F[:, (k + 2) % 3]] - P[F[:, k]]
        out.append(np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b)))
    return np.stack(out, axis=1)


def _dilatation(V, F, X):
    """Conformal dilatation `K = s1 / s2 >= 1` (#F,) of the affine map of each 3D triangle onto
    its chord triangle (singular values of the 2x2 map in orthonormal frames)."""

    def frame2d(P):
        e1 = P[F[:, 1]] - P[F[:, 0]]
        e2 = P[F[:, 2]] - P[F[:, 0]]
        l1 = np.linalg.norm(e1, axis=1)
        u = e1 / l1[:, None]
        x2 = np.einsum("ij,ij->i", e2, u)
        y2 = np.linalg.norm(e2 - x2[:, None] * u, axis=1)
        M = np.zeros((len(F), 2, 2))
        M[:, 0, 0], M[:, 0, 1], M[:, 1, 1] = l1, x2, y2
        return M

    A = frame2d(V)
    B = frame2d(X)
    J = B @ np.linalg.inv(A)
    s = np.linalg.svd(J, compute_uv=False)
    return s[:, 0] / np.maximum(s[:, 1], 1e-300)


def _weighted_quantile(x, w, q):
    o = np.argsort(x)
    c = np.cumsum(w[o])
    return x[o][np.minimum(np.searchsorted(c, np.asarray(q) * c[-1]), len(x) - 1)]


def sphere_distortion(V, F, X, grid_n: int | None = 8) -> dict:
    """Area and angle distortion of a spherical map `X` of the mesh `(V, F)`.

    Area ratios compare each face's share of the sphere (spherical triangle area over `4 pi`)
    with its share of the surface (3D area over the total); 1 is equal-area. Angles compare the
    corners of each 3D triangle with those of its chord triangle; the dilatation `K >= 1` is the
    ratio of the singular values of the affine map between them (1 is conformal). Statistics are
    weighted by 3D area where marked.

    **Arguments:**

    - `V`, `F`: the mesh; `X`: #V by 3 unit vectors.
    - `grid_n`: also measure how a cubed-sphere grid with `grid_n x grid_n` cells per face
      resolves the surface (each face's 3D area assigned to the cell holding its centroid); `None`
      to skip.

    **Returns:** a dict of floats: `flipped` (faces with `det <= 0`), `coverage` (total spherical
    area over `4 pi`: 1 when bijective), `area_ratio_min`/`_max`, `area_ratio_p01`/`_p99`
    (area-weighted 1% and 99% quantiles), `area_log_rms` (area-weighted RMS of the log ratio),
    `angle_mean_abs_deg`, `angle_rms_deg`, `angle_max_deg` (3D vs chord corner angles),
    `dilatation_mean` (area-weighted), `dilatation_p99`, `dilatation_max`; with `grid_n`:
    `grid_max_share` (the fullest cell's share of the 3D area times the number of cells: 1 is
    even), `grid_half_area_cells` (the fewest cells holding half the area, as a fraction of all
    cells: 0.5 is even).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    X = np.asarray(X, dtype=np.float64)
    if X.shape != V.shape:
        raise ValueError(f"X must have the shape of V {V.shape}, got {X.shape}")
    A = face_areas(V, F)
    w = A / A.sum()
    s = spherical_areas(X, F)
    ratio = (s / (4 * np.pi)) / w
    with np.errstate(divide="ignore", invalid="ignore"):
        lr = np.log(np.where(ratio > 0, ratio, np.nan))
    dang = np.degrees(np.abs(_corner_angles(X, F) - _corner_angles(V, F)))
    K = _dilatation(V, F, X)
    out = dict(
        flipped=int(np.sum(sphere_orientation(X, F) <= 0)),
        coverage=float(s.sum() / (4 * np.pi)),
        area_ratio_min=float(ratio.min()),
        area_ratio_max=float(ratio.max()),
        area_ratio_p01=float(_weighted_quantile(ratio, w, 0.01)),
        area_ratio_p99=float(_weighted_quantile(ratio, w, 0.99)),
        area_log_rms=float(np.sqrt(np.nansum(w * lr * lr))),
        angle_mean_abs_deg=float(np.sum(w[:, None] * dang) / 3.0),
        angle_rms_deg=float(np.sqrt(np.sum(w[:, None] * dang**2) / 3.0)),
        angle_max_deg=float(dang.max()),
        dilatation_mean=float(np.sum(w * K)),
        dilatation_p99=float(_weighted_quantile(K, w, 0.99)),
        dilatation_max=float(K.max()),
    )
    if grid_n:
        ncell = 6 * grid_n * grid_n
        cell = cube_cell_of(X[F].mean(axis=1), grid_n)
        share = np.bincount(cell, weights=w, minlength=ncell)
        srt = np.sort(share)[::-1]
        out["grid_max_share"] = float(srt[0] * ncell)
        out["grid_half_area_cells"] = float((np.searchsorted(np.cumsum(srt), 0.5) + 1) / ncell)
    return out


def has_boundary(F) -> bool:
    """`True` when some edge of the triangles `F` belongs to one face only (an open mesh)."""
    F = np.asarray(F, dtype=np.int64)
    nv = int(F.max()) + 1
    src, dst = F.ravel(), F[:, [1, 2, 0]].ravel()
    und = np.minimum(src, dst) * nv + np.maximum(src, dst)
    _, cnt = np.unique(und, return_counts=True)
    return bool(np.any(cnt == 1))
