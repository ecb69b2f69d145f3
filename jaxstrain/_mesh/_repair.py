"""Meshes as they come: merge duplicate vertices, make the orientation consistent, repair ears.

`repair_mesh` fixes what files written by other programs often have and a
parameterisation cannot take, and says what it did (`RepairReport`):

- **exact duplicate vertices** (STL writes every triangle's corners; some exporters split
  the mesh along seams) are merged, and vertices in no face dropped;
- **inconsistent face orientation** is made consistent per connected component, keeping
  the orientation most of the component's faces had;
- **boundary ears** (faces with all three vertices on one boundary loop; decimated meshes
  often have them) would be zero-area uv triangles on a straight side of the square or on
  one row of the strip. Each is repaired by splitting one interior edge of the ear at its
  midpoint: the new vertex is interior, so no face is an ear any more, and the surface is
  unchanged (the midpoint lies on it). New vertices are appended at the end.

Anything else (non-manifold edges or vertices, a non-orientable surface) keeps a clear
`ValueError` (from `mesh_topology`).
"""

from __future__ import annotations

import numpy as np

from ._checks import check_mesh
from ._repair_report import RepairReport

__all__ = ["RepairReport", "repair_mesh"]

_EMPTY = np.zeros(0, np.int64)


def _merge(V, F):
    """Merge exact duplicates (into the first occurrence; the order of the survivors is
    kept), drop unreferenced vertices, faces with a repeated vertex and exact duplicate
    faces. **Returns:** `(V, F, vertex_map, merged, unreferenced, dropped, face_src)`."""
    nv = len(V)
    _, first, inv = np.unique(V, axis=0, return_index=True, return_inverse=True)
    inv = inv.ravel()
    rep = first[inv]  # representative (first occurrence) of each vertex
    merged = int(nv - len(first))
    F = rep[F]
    degenerate = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    src = np.flatnonzero(~degenerate)
    F = F[~degenerate]
    _, keep_f = np.unique(np.sort(F, axis=1), axis=0, return_index=True)
    dup = len(F) - len(keep_f)
    keep_f = np.sort(keep_f)
    F, src = F[keep_f], src[keep_f]
    used = np.zeros(nv, bool)
    used[F.ravel()] = True
    alive = used[rep]  # a vertex survives if its representative is used
    new_index = -np.ones(nv, np.int64)
    new_index[used] = np.arange(int(used.sum()))
    vertex_map = np.where(alive, new_index[rep], -1)
    unreferenced = int(np.sum(~used[first]))  # distinct positions in no face
    return V[used], new_index[F], vertex_map, merged, unreferenced, int(degenerate.sum()) + dup, src


def _check_edges(F, name="F"):
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    uniq, cnt = np.unique(np.sort(he, axis=1), axis=0, return_counts=True)
    if np.any(cnt > 2):
        bad = uniq[cnt > 2]
        raise ValueError(
            f"{name} is non-manifold: {len(bad)} edges are shared by more than two faces "
            f"(first {bad[:3].tolist()}); this is not repaired"
        )


def _corner_match(F_new, F_old):
    """(#F, 3, 3) with `[f, k, j] = 1` where corner `k` of `F_new[f]` is corner `j` of `F_old[f]`."""
    return (F_new[:, :, None] == F_old[:, None, :]).astype(float)


def _orient(F):
    """Consistent orientation per component (majority kept). **Returns:** `(F, reversed mask)`."""
    import igl

    FF, C = igl.bfs_orient(F)
    FF = np.asarray(FF, dtype=np.int64)
    C = np.asarray(C).ravel()
    same = np.zeros(len(F), bool)
    for r in range(3):
        same |= np.all(np.roll(FF, r, axis=1) == F, axis=1)
    out = FF.copy()
    for c in np.unique(C):
        idx = C == c
        if np.sum(~same[idx]) > np.sum(same[idx]):  # bfs kept the minority: turn it all over
            out[idx] = FF[idx][:, [0, 2, 1]]
    same_out = np.zeros(len(F), bool)
    for r in range(3):
        same_out |= np.all(np.roll(out, r, axis=1) == F, axis=1)
    return out, ~same_out


def _ears(F, corners=()):
    """Faces whose three vertices lie on one boundary loop, except those whose two boundary
    edges meet at one of `corners` (on the square such an ear spans two sides: harmless)."""
    import igl

    out = np.zeros(len(F), bool)
    nv = int(F.max()) + 1
    bnd = set()
    for lp in igl.boundary_loop_all(F):
        lp = np.asarray(lp, dtype=np.int64)
        on = np.zeros(nv, bool)
        on[lp] = True
        out |= on[F].all(axis=1)
        bnd |= {(int(a), int(b)) for a, b in zip(lp, np.roll(lp, -1), strict=True)}
        bnd |= {(int(b), int(a)) for a, b in zip(lp, np.roll(lp, -1), strict=True)}
    ears = np.flatnonzero(out)
    corners = {int(c) for c in corners}
    if not corners:
        return ears

    def at_corner(tri):
        a, b, c = (int(x) for x in tri)
        return any(
            m in corners and (p, m) in bnd and (m, q) in bnd
            for p, m, q in ((c, a, b), (a, b, c), (b, c, a))
        )

    return np.asarray([f for f in ears if not at_corner(F[f])], dtype=np.int64)


def _split_edge(V, F, src, M, a, b):
    """Split edge (a, b) at its midpoint: its (one or two) faces become two each (appended)."""
    m = len(V)
    V = np.concatenate([V, 0.5 * (V[a] + V[b])[None]])
    rows, rsrc, rM = [], [], []
    keep = np.ones(len(F), bool)
    for f in np.flatnonzero(np.isin(F, [a, b]).sum(axis=1) == 2):
        tri = F[f]
        for r in range(3):  # rotate so that the face reads (x, y, z) with {x, y} = {a, b}
            x, y, z = np.roll(tri, -r)
            if {x, y} == {a, b}:
                break
        ex, ey, ez = (M[f][list(tri).index(v)] for v in (x, y, z))  # corners in the input face
        em = 0.5 * (ex + ey)
        keep[f] = False
        rows += [[x, m, z], [m, y, z]]
        rsrc += [src[f], src[f]]
        rM += [np.stack([ex, em, ez]), np.stack([em, ey, ez])]
    F = np.concatenate([F[keep], np.asarray(rows, dtype=np.int64)])
    return V, F, np.concatenate([src[keep], rsrc]), np.concatenate([M[keep], np.asarray(rM)])


def _split_ears(V, F, src, M, corners):
    """Split one interior edge (the longest) of each ear until none is left."""
    done = []
    n_ears = len(_ears(F, corners))
    for _ in range(4 * n_ears + 4):
        cur = _ears(F, corners)
        if not cur.size:
            break
        tri = F[cur[0]]
        he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        uniq, cnt = np.unique(np.sort(he, axis=1), axis=0, return_counts=True)
        count = {tuple(e): c for e, c in zip(uniq.tolist(), cnt.tolist(), strict=True)}
        interior = [
            (int(a), int(b))
            for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0]))
            if count[tuple(sorted((int(a), int(b))))] == 2
        ]
        if not interior:
            raise ValueError(
                f"a boundary ear has no interior edge (a lone triangle, vertices "
                f"{tri.tolist()}): it is its own component and cannot be repaired"
            )
        a, b = max(interior, key=lambda e: np.linalg.norm(V[e[0]] - V[e[1]]))
        done.append((a, b))
        V, F, src, M = _split_edge(V, F, src, M, a, b)
    else:  # pragma: no cover - every split removes an ear and makes none
        raise RuntimeError("ear repair did not terminate")
    return V, F, src, M, np.asarray(done, dtype=np.int64).reshape(-1, 2)


def repair_mesh(
    V, F, *, ears: str = "split", merge: bool = True, orient: bool = True, corners=None
):
    """Repair a triangle mesh as it comes from a file, so that it can be parameterised.

    **Arguments:**

    - `V`: #V by 3 vertex positions; `F`: #F by 3 triangles.
    - `ears`: `"split"` (default) splits one interior edge of every boundary ear (a face
      with all three vertices on one boundary loop of a disk or annulus) at its midpoint; `"refuse"` raises a
      `ValueError` naming the ears; `"keep"` leaves them.
    - `merge`: merge exact duplicate vertices (and drop vertices in no face and faces the
      merge leaves degenerate or doubled).
    - `orient`: make the face orientation consistent within each connected component,
      keeping the orientation of the majority of its faces.
    - `corners`: on a disk, the four boundary vertices (input numbering) that will be the
      square's corners (`parameterize(corners=...)`); default: those `parameterize` picks.
      An ear whose two boundary edges meet at a corner spans two sides of the square
      and is kept. `report.corners` gives them in the repaired numbering.

    **Returns:** `(V2, F2, report)`: the repaired mesh and a `RepairReport` (`describe()`
    for one line; `to_input(x)` maps per-vertex arrays back to the input's numbering;
    `apply(V_other)` repairs another frame of the same connectivity the same way).

    Raises `ValueError` for bad arrays, faces that repeat a vertex, non-manifold edges or
    vertices, a non-orientable surface, and (with `ears="refuse"`) ears.
    """
    from ._param import default_corners, mesh_topology

    if ears not in ("split", "refuse", "keep"):
        raise ValueError(f"ears must be 'split', 'refuse' or 'keep', got {ears!r}")
    V0, F0 = check_mesh(V, F, "V", "F", allow_degenerate=True)
    V0, F0 = np.asarray(V0, dtype=float), np.asarray(F0, dtype=np.int64)
    nv_in, nf_in = len(V0), len(F0)
    rep = (F0[:, 0] == F0[:, 1]) | (F0[:, 1] == F0[:, 2]) | (F0[:, 0] == F0[:, 2])
    if rep.any():
        raise ValueError(
            f"V has {int(rep.sum())} zero-area faces of F that repeat a vertex index "
            f"(first: {np.flatnonzero(rep)[:5].tolist()}); they are not repaired, remove them"
        )
    if merge:
        V1, F1, vertex_map, merged, unreferenced, dropped, src = _merge(V0, F0)
    else:
        V1, F1, src = V0, F0, np.arange(nf_in)
        vertex_map, merged, unreferenced, dropped = np.arange(nv_in), 0, 0, 0
    M = np.tile(np.eye(3), (len(F1), 1, 1))  # merging keeps each face's corner order
    _check_edges(F1)
    reversed_mask = np.zeros(len(F1), bool)
    if orient:
        F_prev = F1
        F1, reversed_mask = _orient(F1)
        M = np.einsum("fkj,fji->fki", _corner_match(F1, F_prev), M)
    reversed_in = np.sort(src[reversed_mask])
    topo = mesh_topology(V1, F1)  # non-manifold vertices, non-orientable: clear errors
    square = None
    if topo.kind == "disk":
        if corners is None:
            square = default_corners(V1, max(topo.loops, key=len))
        else:
            c = np.asarray(corners).ravel()
            ok = np.issubdtype(c.dtype, np.integer) and c.size == 4
            if not ok or c.min() < 0 or c.max() >= nv_in or np.any(vertex_map[c] < 0):
                raise ValueError(f"corners must be 4 boundary vertex indices, got {c.tolist()}")
            square = vertex_map[c].tolist()
    # ears matter only to the meshes parameterize maps (others are refused there anyway)
    ear = _ears(F1, square or ()) if topo.kind in ("disk", "annulus") else _EMPTY
    ear_in = src[ear]  # as faces of the input
    splits = np.zeros((0, 2), np.int64)
    V2, F2 = V1, F1
    if ear.size and ears == "refuse":
        raise ValueError(
            f"F has {ear.size} boundary ears (faces with all three vertices on one boundary loop: "
            f"faces {ear_in[:10].tolist()} of the input); they become zero-area uv triangles. "
            "Split one interior edge of each at its midpoint (MeshSurface(..., repair='auto') "
            "or jaxstrain.repair_mesh do), or remove them"
        )
    if ear.size and ears == "split":
        V2, F2, src, M, splits = _split_ears(V1, F1, src, M, square or ())
        mesh_topology(V2, F2)
    return (
        V2,
        F2,
        RepairReport(
            n_vertices_in=nv_in,
            n_faces_in=nf_in,
            n_vertices_out=len(V2),
            n_faces_out=len(F2),
            merged_vertices=merged,
            unreferenced_vertices=unreferenced,
            dropped_faces=dropped,
            reversed_faces=reversed_in,
            ear_faces=np.asarray(ear_in, dtype=np.int64),
            split_edges=splits,
            vertex_map=np.asarray(vertex_map, dtype=np.int64),
            face_source=np.asarray(src, dtype=np.int64),
            face_bary=M,
            corners=None if square is None else tuple(int(c) for c in square),
        ),
    )
