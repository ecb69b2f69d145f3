"""Parameterisation of meshes onto the unit square (disk) or the periodic strip (annulus/tube)."""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.sparse.linalg import spsolve

from ._checks import check_mesh, unused_and_repeating

SUPPORTED = (
    "supported: a disk (one boundary loop) -> the unit square, or an annulus/open tube "
    "(two boundary loops) -> the periodic strip; both connected, manifold, genus 0 (MeshSurface "
    "maps a closed genus-0 mesh to the sphere)"
)


@dataclass(frozen=True)
class Topology:
    """Topology of a triangle mesh: `loops` are ordered boundary loops (vertex index arrays)."""

    n_vertices: int
    n_edges: int
    n_faces: int
    n_components: int
    loops: tuple
    euler: int
    genus: int

    @property
    def kind(self) -> str:
        """`"disk"`, `"annulus"`, `"closed"` or `"other"`."""
        if self.n_components != 1 or self.genus != 0:
            return "other"
        return {0: "closed", 1: "disk", 2: "annulus"}.get(len(self.loops), "other")

    def describe(self) -> str:
        return (
            f"{self.n_components} component(s), {len(self.loops)} boundary loop(s), "
            f"genus {self.genus}, Euler characteristic {self.euler}"
        )


def _edges(F):
    """Directed half-edges (3#F, 2) and unique undirected edges with counts."""
    he = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    und = np.sort(he, axis=1)
    uniq, inv, cnt = np.unique(und, axis=0, return_inverse=True, return_counts=True)
    return he, uniq, inv.reshape(-1), cnt


def mesh_topology(V, F, name: str = "F") -> Topology:
    """Check manifoldness and orientation of a triangle mesh and report its topology.

    Raises `ValueError` for non-manifold edges or vertices, inconsistently
    oriented faces and vertices in no face.
    """
    V, F = check_mesh(V, F, "V", name, allow_degenerate=True)
    nv = V.shape[0]
    unused, rep = unused_and_repeating(F, nv)
    if unused.size:
        raise ValueError(
            f"V has {unused.size} vertices in no face of {name} (first {unused[:5].tolist()}); "
            "remove them (e.g. trimesh's remove_unreferenced_vertices)"
        )
    if rep.size:
        raise ValueError(f"{name} has faces repeating a vertex (first {rep[:5].tolist()})")
    he, uniq, inv, cnt = _edges(F)
    if np.any(cnt > 2):
        bad = uniq[cnt > 2]
        raise ValueError(
            f"{name} is non-manifold: {len(bad)} edges are shared by more than two faces "
            f"(first {bad[:3].tolist()})"
        )
    # orientation: an interior edge must be used once in each direction
    fwd = he[:, 0] < he[:, 1]
    n_fwd = np.bincount(inv, weights=fwd, minlength=len(uniq))
    twice = (cnt == 2) & (n_fwd != 1)
    if np.any(twice):
        raise ValueError(
            f"{name} is not consistently oriented (or non-orientable): {int(twice.sum())} edges "
            "are used twice in the same direction (fix the winding, e.g. trimesh.repair.fix_winding)"
        )
    vm = np.asarray(igl.is_vertex_manifold(F)).astype(bool).ravel()
    if not vm.all():
        bad = np.flatnonzero(~vm)
        raise ValueError(
            f"{name} is non-manifold at {bad.size} vertices (first {bad[:5].tolist()}): "
            "the faces around them do not form one fan"
        )
    adj = sp.coo_matrix((np.ones(len(uniq)), (uniq[:, 0], uniq[:, 1])), shape=(nv, nv))
    ncomp, _ = csgraph.connected_components(adj, directed=False)
    loops = tuple(np.asarray(lp, dtype=np.int64) for lp in igl.boundary_loop_all(F))
    euler = nv - len(uniq) + len(F)
    genus = (2 * ncomp - euler - len(loops)) // 2
    return Topology(nv, len(uniq), len(F), int(ncomp), loops, int(euler), int(genus))


def _weights(V, F, weights: str):
    """Symmetric edge-weight matrix W (#V by #V): cotangent (FEM Dirichlet energy) or uniform."""
    if weights == "cotan":
        L = igl.cotmatrix(V, F).tocsr()
        W = L - sp.diags(L.diagonal())
    elif weights == "uniform":
        _, uniq, _, _ = _edges(F)
        nv = V.shape[0]
        W = sp.coo_matrix((np.ones(len(uniq)), (uniq[:, 0], uniq[:, 1])), shape=(nv, nv))
        W = (W + W.T).tocsr()
    else:
        raise ValueError(f"weights must be 'cotan' or 'uniform', got {weights!r}")
    return W


def _dirichlet_solve(W, fixed, values):
    """Minimise sum_ij W_ij (x_i - x_j)^2 with x[fixed] = values (columns of `values`)."""
    nv = W.shape[0]
    K = (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()
    free = np.setdiff1d(np.arange(nv), fixed)
    x = np.zeros((nv,) + values.shape[1:])
    x[fixed] = values
    rhs = -K[free][:, fixed] @ values
    x[free] = np.asarray(spsolve(K[free][:, free].tocsc(), rhs)).reshape(x[free].shape)
    return x


def _arc_param(V, loop):
    """Cumulative arc length along a closed loop, normalised to [0, 1) (first vertex at 0)."""
    seg = np.linalg.norm(V[np.roll(loop, -1)] - V[loop], axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / seg.sum()


def default_corners(V, loop) -> list[int]:
    """The square's default corners: the boundary vertices nearest 0, 1/4, 1/2, 3/4 of the
    arc length from `loop[0]`."""
    p = _arc_param(V, loop)
    return [int(loop[np.argmin(np.abs(p - q))]) for q in (0.0, 0.25, 0.5, 0.75)]


def _signed_area_sign(uv, F, periodic_s):
    from ._checks import signed_areas, unwrap_triangles

    tri, _ = unwrap_triangles(uv, F, periodic_s)
    a = signed_areas(tri)
    return np.sum(a > 0) - np.sum(a < 0)


def square_parameterization(V, F, loop, corners=None, weights: str = "cotan"):
    """Harmonic map of a disk onto `[0,1]^2`, boundary laid on the square by arc length.

    `corners`: four boundary vertex indices in boundary order (either
    direction); `corners[0]` goes to (0,0), `corners[2]` to (1,1), and
    `corners[1]`, `corners[3]` to (1,0) and (0,1) or the other way round, so
    that the map keeps the mesh's orientation (positive UV areas). Default:
    the boundary vertices nearest to 0, 1/4, 1/2, 3/4 of the arc length from
    `loop[0]`.
    """
    loop = np.asarray(loop)
    if corners is None:
        p = _arc_param(V, loop)
        idx = [int(np.argmin(np.abs(p - q))) for q in (0.0, 0.25, 0.5, 0.75)]
    else:
        corners = np.asarray(corners).ravel()
        pos = {int(v): i for i, v in enumerate(loop)}
        if corners.size != 4 or any(int(c) not in pos for c in corners):
            raise ValueError(
                f"corners must be 4 boundary vertex indices, got {corners.tolist()} "
                f"(the boundary has {loop.size} vertices)"
            )
        idx = [pos[int(c)] for c in corners]
        start = idx[0]
        loop = np.roll(loop, -start)
        idx = [(i - start) % loop.size for i in idx]
        if not (idx[0] < idx[1] < idx[2] < idx[3]):
            loop = np.concatenate([loop[:1], loop[1:][::-1]])
            idx = [(-i) % loop.size for i in idx]
            if not (idx[0] < idx[1] < idx[2] < idx[3]):
                raise ValueError(f"corners {corners.tolist()} are not in boundary order")
    if len(set(idx)) < 4:
        raise ValueError(f"the boundary has too few vertices ({loop.size}) for four square corners")
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    bc = np.zeros((loop.size, 2))
    seg = np.linalg.norm(V[np.roll(loop, -1)] - V[loop], axis=1)
    for k in range(4):
        a, b = idx[k], idx[(k + 1) % 4]
        ids = np.arange(a, b if b > a else b + loop.size) % loop.size
        cum = np.concatenate([[0.0], np.cumsum(seg[ids])])
        frac = cum[:-1] / cum[-1]
        bc[ids] = square[k] + frac[:, None] * (square[(k + 1) % 4] - square[k])
    uv = _dirichlet_solve(_weights(V, F, weights), loop, bc)
    if _signed_area_sign(uv, F, False) < 0:
        uv = uv[:, ::-1].copy()  # boundary ran clockwise: mirror (corner 0 stays at (0,0))
    return uv


def _dual_cut(F, loop_a, loop_b, uniq, inv):
    """Edge jumps (+-1) along a shortest dual path (faces) from loop a to loop b.

    **Returns:** `delta` (#E,), the jump of `s` along each undirected edge
    oriented from its lower to its higher vertex index: a closed 1-form whose
    period around either loop is +-1.
    """
    nf = len(F)
    ne = len(uniq)
    edge_of = inv.reshape(3, nf).T  # face -> its three edges (0-1, 1-2, 2-0)
    order = np.argsort(inv, kind="stable")
    cnt = np.bincount(inv, minlength=ne)
    first = order[np.cumsum(cnt) - cnt] % nf  # a face of each edge
    last = order[np.cumsum(cnt) - 1] % nf  # the other face (== first on the boundary)
    interior = cnt == 2
    pairs = np.stack([first[interior], last[interior]], axis=1)
    on_a = np.zeros(F.max() + 1, bool)
    on_a[loop_a] = True
    on_b = np.zeros(F.max() + 1, bool)
    on_b[loop_b] = True
    bnd = np.flatnonzero(cnt == 1)
    bnd_a = bnd[on_a[uniq[bnd]].all(axis=1)]
    bnd_b = bnd[on_b[uniq[bnd]].all(axis=1)]
    src = nf  # super source joined to the faces on loop a
    rows = np.concatenate([pairs[:, 0], first[bnd_a]])
    cols = np.concatenate([pairs[:, 1], np.full(len(bnd_a), src)])
    G = sp.coo_matrix((np.ones(rows.size), (rows, cols)), shape=(nf + 1, nf + 1))
    dist, pred = csgraph.shortest_path(
        G, directed=False, unweighted=True, indices=src, return_predecessors=True
    )
    targets = {int(first[e]): int(e) for e in bnd_b}
    end = min(targets, key=lambda f: dist[f])
    path = [end]
    while pred[path[-1]] != src:
        path.append(pred[path[-1]])
    path = path[::-1]  # faces from loop a to loop b
    set_a = set(bnd_a.tolist())
    start_edge = next(e for e in edge_of[path[0]] if e in set_a)
    crossings = [start_edge]
    for f0, f1 in zip(path[:-1], path[1:], strict=True):
        crossings.append(next(e for e in edge_of[f0] if e in set(edge_of[f1])))
    crossings.append(targets[end])
    delta = np.zeros(ne)
    left, right = uniq[crossings[0]]
    for k, e in enumerate(crossings):
        i, j = uniq[e]
        if k:
            if left in (i, j):
                right = j if i == left else i
            elif right in (i, j):
                left = j if i == right else i
            else:  # pragma: no cover - consecutive crossings share a face
                raise RuntimeError("dual path is broken")
        delta[e] = 1.0 if left < right else -1.0
    return delta


def strip_parameterization(V, F, loops, t0_vertex=None, weights: str = "cotan"):
    """Periodic-strip parameterisation of an annulus: `t` from loop 0 (t=0) to loop 1 (t=1), `s` around.

    `t` is harmonic with `t = 0`, `1` on the two loops; `s` is the harmonic
    1-form with period 1 around the tube (the discrete harmonic conjugate of
    `t`: least-squares Dirichlet energy of `s` with a unit jump across a cut
    along a shortest dual path, Neumann on both loops, `s = 0` at one vertex).
    Loop 0 is the one holding `t0_vertex`, else the longer loop (arc length).
    """
    a, b = loops
    if t0_vertex is not None:
        if int(t0_vertex) in set(b.tolist()):
            a, b = b, a
        elif int(t0_vertex) not in set(a.tolist()):
            raise ValueError(f"t0_vertex {t0_vertex} is on neither boundary loop")
    else:
        length = [np.linalg.norm(V[np.roll(lp, -1)] - V[lp], axis=1).sum() for lp in (a, b)]
        if length[1] > length[0]:
            a, b = b, a
    W = _weights(V, F, weights)
    fixed = np.concatenate([a, b])
    t = _dirichlet_solve(W, fixed, np.concatenate([np.zeros(a.size), np.ones(b.size)]))
    _, uniq, inv, _ = _edges(F)
    delta = _dual_cut(F, a, b, uniq, inv)
    # minimise sum_e w_e (s_j - s_i + delta_e)^2 over s, with s[a[0]] = 0
    w = np.asarray(W[uniq[:, 0], uniq[:, 1]]).ravel()
    nv = V.shape[0]
    ne = len(uniq)
    D = sp.coo_matrix(
        (
            np.r_[-np.ones(ne), np.ones(ne)],
            (np.r_[np.arange(ne), np.arange(ne)], np.r_[uniq[:, 0], uniq[:, 1]]),
        ),
        shape=(ne, nv),
    ).tocsr()
    K = (D.T @ sp.diags(w) @ D).tocsr()
    rhs = -(D.T @ (w * delta))
    free = np.setdiff1d(np.arange(nv), [a[0]])
    s = np.zeros(nv)
    s[free] = spsolve(K[free][:, free].tocsc(), rhs[free])
    uv = np.stack([np.mod(s, 1.0), np.clip(t, 0.0, 1.0)], axis=1)
    if _signed_area_sign(uv, F, True) < 0:
        uv[:, 0] = np.mod(-s, 1.0)
    return uv, (t.min(), t.max())


BALANCE_GRID = (24, 20)  # the grid whose largest cell share stops the balancing (CLI default)


def parameterize(
    V,
    F,
    *,
    periodic_s: bool | None = None,
    corners=None,
    t0_vertex=None,
    weights: str = "cotan",
    balance: bool = True,
) -> tuple[np.ndarray, bool]:
    """Parameter coordinates `uv` (#V by 2) for a disk or annulus triangle mesh.

    - One boundary loop (disk): harmonic map onto `[0,1]^2`, boundary laid on
      the square by arc length (`corners`: four boundary vertices in boundary
      order; `corners[0]` goes to (0,0), `corners[2]` to (1,1)); `periodic_s = False`.
    - Two boundary loops (annulus, open tube): periodic strip, `t` harmonic from
      loop 0 (`t = 0`, the loop holding `t0_vertex`, else the longer one) to loop 1,
      `s` its harmonic conjugate with period 1 around the tube; `periodic_s = True`.

    Both solve sparse linear systems with cotangent weights (`weights="cotan"`,
    nearly conformal) and, if that flips any UV triangle, retry with uniform
    (Tutte) weights, which are positive and avoid the flips negative
    cotangents of obtuse triangles can cause.

    `balance=True` (default) then re-maps the domain onto itself so that equal
    areas of the surface get near-equal areas of `D` (a fold-free descent of an
    area-balancing energy with a small conformal term, `_balance.balance_uv`;
    the boundary stays on the square's sides, corners fixed, or on the strip's
    rows). The harmonic map of a two-valve ventricle crowds the apex: one cell
    of a 24x20 grid held 99x its even share, balanced 1.2x (the shipped LV).

    Raises `ValueError` for other topologies (closed, genus > 0, more loops,
    several components, non-manifold) and when the result still has flipped
    triangles.

    **Returns:** `(uv, periodic_s)`.
    """
    from ._checks import check_uv_triangles, unwrap_triangles

    V, F = check_mesh(V, F, "V", "F")
    V = V.astype(float)
    topo = mesh_topology(V, F)
    kind = topo.kind
    if kind not in ("disk", "annulus"):
        what = {"closed": "a closed surface (no boundary: MeshSurface maps it to the sphere)"}.get(
            kind, "an unsupported topology"
        )
        raise ValueError(f"cannot parameterise F: it is {what}: {topo.describe()}; {SUPPORTED}")
    periodic = kind == "annulus"
    if periodic_s is not None and bool(periodic_s) != periodic:
        raise ValueError(
            f"periodic_s={periodic_s} does not fit the mesh: it is a {kind} "
            f"({topo.describe()}), which maps to the "
            + ("periodic strip (periodic_s=True)" if periodic else "square (periodic_s=False)")
        )
    tried = [weights] + (["uniform"] if weights == "cotan" else [])
    err = None
    for w in tried:
        if periodic:
            uv, _ = strip_parameterization(V, F, topo.loops, t0_vertex, w)
        else:
            loop = max(topo.loops, key=len)
            uv = square_parameterization(V, F, loop, corners, w)
        tri, face = unwrap_triangles(uv, F, periodic)
        try:
            check_uv_triangles(tri, face, f"the {w}-weight parameterisation")
        except ValueError as e:
            err = e
            continue
        if balance:
            from ._balance import balance_uv

            uv = balance_uv(V, F, uv, periodic, grid=BALANCE_GRID)
        return uv, periodic
    ears = _boundary_ears(F, topo.loops)
    if ears.size:
        raise ValueError(
            f"cannot parameterise F: {ears.size} faces have all three vertices on the boundary "
            f"(first {ears[:5].tolist()}); such 'ears' on a straight side of the square (or on one "
            "loop of the strip) become zero-area UV triangles. MeshSurface(V, F) splits them "
            "(repair='auto', the default), as does jaxstrain.repair_mesh; or supply uv"
        ) from None
    raise ValueError(f"{err}; supply uv yourself") from None


def _boundary_ears(F, loops) -> np.ndarray:
    """Faces whose three vertices all lie on one boundary loop."""
    out = np.zeros(len(F), bool)
    for lp in loops:
        on = np.zeros(F.max() + 1, bool)
        on[lp] = True
        out |= on[F].all(axis=1)
    return np.flatnonzero(out)
