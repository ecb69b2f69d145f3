"""Meshes as they come (`repair_mesh`, `MeshSurface(repair=...)`): duplicate vertices, orientation,
boundary ears, refusals, and per-vertex results in the input's numbering."""

from __future__ import annotations

import warnings

import igl
import numpy as np
import pytest

import jaxstrain
from jaxstrain import MeshSurface, RepairReport, repair_mesh, transfer_correspondence
from jaxstrain._mesh._balance import balance_uv
from jaxstrain._mesh._checks import check_uv_triangles, unwrap_triangles
from jaxstrain._mesh._distortion import cell_area_shares
from jaxstrain._mesh._param import _boundary_ears, default_corners, mesh_topology, parameterize
from tests.mesh_fixtures import heart


def square(n=6, corner_ears=False, side_ear=False):
    """A gently curved n x n grid over the unit square (no ears: each corner cell is cut
    along the diagonal through the corner). With `corner_ears` the cells at corners (0, 0)
    and (1, 1) use the other diagonal, which leaves a corner triangle with three boundary
    vertices (an ear, harmless where the square's corner is its middle vertex). With
    `side_ear` the cells (2, 0) and (3, 0) are re-cut so that one face has three vertices on
    the side t = 0 (a zero-area uv triangle, as decimation leaves them)."""

    def v(i, j):
        return i * n + j

    F = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1)
            ac = (i + j) % 2 == 0  # cut along a-c, else b-d
            if (i, j) in ((0, 0), (n - 2, n - 2)):
                ac = not corner_ears
            elif (i, j) in ((n - 2, 0), (0, n - 2)):
                ac = False
            if side_ear and j == 0 and i in (2, 3):
                continue
            F += [[a, b, c], [a, c, d]] if ac else [[a, b, d], [b, c, d]]
    if side_ear:
        b0, b1, b2, u0, u1, u2 = v(2, 0), v(3, 0), v(4, 0), v(2, 1), v(3, 1), v(4, 1)
        F += [[b0, b1, b2], [b0, b2, u2], [b0, u2, u1], [b0, u1, u0]]
    s, t = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    s, t = s.ravel(), t.ravel()
    V = np.c_[s, t, 0.2 * np.sin(2 * s) * np.cos(t)]
    return V, np.asarray(F)


def canon(F):
    """Faces with their smallest vertex first (same orientation), for comparisons."""
    F = np.asarray(F)
    r = np.argmin(F, axis=1)
    return np.stack([F[np.arange(len(F)), (r + k) % 3] for k in range(3)], axis=1)


def parameterises(V, F, **kw):
    uv, periodic = parameterize(V, F, balance=False, **kw)
    tri, face = unwrap_triangles(uv, F, periodic)
    check_uv_triangles(tri, face)
    return uv, periodic


def geometric_corners(V):
    """The vertices at the four corners of `square`'s grid, in boundary order."""
    return [int(np.argmin(np.linalg.norm(V[:, :2] - c, axis=1))) for c in ([0, 0], [1, 0], [1, 1], [0, 1])]


@pytest.fixture(scope="module")
def lv0():
    return heart(0)


def test_clean_mesh_is_unchanged(lv0):
    V, F = lv0
    V2, F2, rep = repair_mesh(V, F)
    assert isinstance(rep, RepairReport) and not rep.changed and not rep.renumbered
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)
    np.testing.assert_array_equal(rep.vertex_map, np.arange(len(V)))
    np.testing.assert_array_equal(rep.face_source, np.arange(len(F)))
    assert rep.describe() == "mesh needed no repair (1572 vertices, 3072 faces)"
    with pytest.raises(AttributeError):
        rep.merged_vertices = 3  # frozen
    # value semantics (a static field of MeshSurface: equal reports share compiled programs)
    assert rep == repair_mesh(V, F)[2] and hash(rep) == hash(repair_mesh(V, F)[2])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no repair: no warning
        mesh = MeshSurface(V, F, balance=False)
    assert mesh.repair == rep and np.array_equal(mesh.vertex_map, np.arange(len(V)))


def test_duplicate_vertices_are_merged_stl_style():
    V, F = square()
    Vs = V[F].reshape(-1, 3)  # every face its own three corners, as STL stores them
    Fs = np.arange(len(Vs)).reshape(-1, 3)
    V2, F2, rep = repair_mesh(Vs, Fs)
    assert rep.merged_vertices == len(Vs) - len(V) and rep.renumbered
    assert len(V2) == len(V) and len(F2) == len(F)
    np.testing.assert_array_equal(V2[rep.vertex_map], Vs)  # vertex_map: input -> repaired
    np.testing.assert_array_equal(rep.to_input(V2), Vs)
    canon_f = {tuple(sorted(f)) for f in np.asarray(F).tolist()}
    back = np.asarray([np.flatnonzero((V == p).all(1))[0] for p in V2])
    assert {tuple(sorted(f)) for f in back[F2].tolist()} == canon_f
    assert "merged" in rep.describe()
    parameterises(V2, F2)


def test_merge_drops_unreferenced_and_degenerate():
    V, F = square(4)
    V = np.concatenate([V, [[5.0, 5.0, 5.0]], V[:1]])  # a stray vertex and a copy of vertex 0
    n = len(V)
    F = np.concatenate([F, [[0, n - 1, 1]]])  # degenerate once n-1 merges into 0
    V2, F2, rep = repair_mesh(V, F)
    assert rep.unreferenced_vertices == 1 and rep.merged_vertices == 1 and rep.dropped_faces == 1
    assert rep.vertex_map[n - 2] == -1 and rep.vertex_map[n - 1] == rep.vertex_map[0]
    assert len(V2) == n - 2 and len(F2) == len(F) - 1
    assert np.isnan(rep.to_input(V2)[n - 2]).all()
    # a face that repeats an index in the input is refused, not repaired
    with pytest.raises(ValueError, match=r"1 zero-area faces .*repeat a vertex index \(first: \[0\]"):
        repair_mesh(*square(4)[:1], np.concatenate([[[0, 0, 1]], square(4)[1]]))


def test_orientation_made_consistent_majority_kept():
    V, F = square(8)
    rng = np.random.default_rng(0)
    flip = rng.choice(len(F), size=len(F) // 4, replace=False)
    Fb = F.copy()
    Fb[flip] = Fb[flip][:, [0, 2, 1]]
    with pytest.raises(ValueError, match="not consistently oriented"):
        mesh_topology(V, Fb)
    V2, F2, rep = repair_mesh(V, Fb)
    assert rep.reoriented_faces == len(flip)
    assert rep.reversed_faces.tolist() == sorted(flip.tolist())
    np.testing.assert_array_equal(canon(F2), canon(F))  # the majority's (original) orientation
    Fm = F[:, [0, 2, 1]].copy()  # with most faces flipped the majority is the flipped one
    Fm[flip] = F[flip]
    _, F3, rep3 = repair_mesh(V, Fm)
    np.testing.assert_array_equal(canon(F3), canon(F[:, [0, 2, 1]]))
    assert rep3.reoriented_faces == len(flip)
    # face_bary maps repaired corners onto the input face's corners (a permutation here)
    np.testing.assert_array_equal(np.einsum("fkj,fj->fk", rep.face_bary, Fb[rep.face_source]), F2)
    # MeshSurface: user uv gets only the orientation repaired (numbering kept)
    with pytest.warns(UserWarning, match=f"reversed {len(flip)} faces"):
        mesh = MeshSurface(V, Fb, uv=V[:, :2])
    np.testing.assert_array_equal(canon(np.asarray(mesh.F)), canon(F))


def test_corner_ears_at_the_square_corners_are_kept_others_split():
    V, F = square(6, corner_ears=True)
    ears = _boundary_ears(F, mesh_topology(V, F).loops)
    assert ears.size == 2
    corners = geometric_corners(V)  # both ears meet at a corner: harmless
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, F2, rep = repair_mesh(V, F, corners=corners)
        mesh = MeshSurface(V, F, corners=corners, balance=False)
    assert not rep.changed and rep.corners == tuple(corners) and mesh.repair == rep
    # corners elsewhere: both ears lie on one side of the square and are split
    away = [1, 5 * 6 + 1, 35 - 1, 5]  # next to each grid corner, in boundary order
    V2, F2, rep = repair_mesh(V, F, corners=away)
    assert len(rep.split_edges) == 2 and sorted(rep.ear_faces.tolist()) == sorted(ears.tolist())
    np.testing.assert_array_equal(V2[: len(V)], V)  # existing vertices keep their numbers
    assert len(V2) == len(V) + 2 and len(F2) == len(F) + 4
    for k, (a, b) in enumerate(rep.split_edges):
        np.testing.assert_allclose(V2[len(V) + k], 0.5 * (V[a] + V[b]))
    np.testing.assert_allclose(igl.doublearea(V2, F2).sum(), igl.doublearea(V, F).sum(), rtol=1e-12)
    assert "split 2 interior edges of 2 boundary ears" in rep.describe()
    parameterises(V2, F2, corners=list(rep.corners))
    with pytest.warns(UserWarning, match="split 2 interior edges"):
        MeshSurface(V, F, corners=away)
    # the default corners are those parameterize picks
    loop = max(mesh_topology(V, F).loops, key=len)
    assert repair_mesh(V, F)[2].corners == tuple(default_corners(V, loop))


def test_side_ear_split_makes_the_square_map_possible():
    V, F = square(6, side_ear=True)
    assert _boundary_ears(F, mesh_topology(V, F).loops).size == 1
    with pytest.raises(ValueError, match="all three vertices on the boundary"):
        parameterize(V, F)
    V2, F2, rep = repair_mesh(V, F, corners=geometric_corners(V))
    assert sorted(rep.split_edges.ravel().tolist()) == [12, 24]  # the ear's interior edge b0-b2
    np.testing.assert_allclose(igl.doublearea(V2, F2).sum(), igl.doublearea(V, F).sum(), rtol=1e-12)
    uv, periodic = parameterises(V2, F2)
    assert not periodic
    out = balance_uv(V2, F2, uv, False, grid=(6, 6))
    tri, face = unwrap_triangles(out, F2, False)
    check_uv_triangles(tri, face)
    # barycentric coordinates of the split faces' corners in their input face
    P = np.einsum("fkj,fjx->fkx", rep.face_bary, V[F[rep.face_source]])
    np.testing.assert_allclose(P, V2[F2], atol=1e-12)


def test_ears_refused():
    V, F = square(6, side_ear=True)
    ear = int(_boundary_ears(F, mesh_topology(V, F).loops)[0])
    with pytest.raises(ValueError, match=rf"1 boundary ears .*faces \[{ear}\]"):
        repair_mesh(V, F, ears="refuse")
    with pytest.raises(ValueError, match=rf"needs repair \(split 1 .*faces \[{ear}\]"):
        MeshSurface(V, F, repair="refuse")
    _, F2, rep = repair_mesh(V, F, ears="keep")
    assert len(F2) == len(F) and rep.ear_faces.size == 1 and "kept 1 boundary ears" in rep.describe()
    with pytest.raises(ValueError, match="ears must be"):
        repair_mesh(V, F, ears="cut")
    with pytest.raises(ValueError, match="repair must be 'auto' or 'refuse'"):
        MeshSurface(V, F, repair="split")


def test_non_manifold_edge_refused():
    V, F = square(4)
    V = np.concatenate([V, [[0.4, 0.4, 1.0]]])
    F = np.concatenate([F, [[5, 10, len(V) - 1]]])  # a fin on the interior edge (5, 10)
    with pytest.raises(ValueError, match="non-manifold: 1 edges"):
        repair_mesh(V, F)
    with pytest.raises(ValueError, match="non-manifold: 1 edges"):
        MeshSurface(V, F)


def test_pinched_vertex_refused():
    V, F = square(3)
    W = (V - V[0]) + V[-1]  # a second square whose corner (0, 0) lands on the first's (1, 1)
    with pytest.raises(ValueError, match="non-manifold at 1 vertices"):
        repair_mesh(np.concatenate([V, W]), np.concatenate([F, F + len(V)]))


def test_mobius_refused():
    n = 12
    V = []
    for ang in np.linspace(0, 2 * np.pi, n, endpoint=False):
        for w in (-0.2, 0.2):
            r = 1 + w * np.cos(ang / 2)
            V.append([r * np.cos(ang), r * np.sin(ang), w * np.sin(ang / 2)])
    F = []
    for i in range(n):
        j = (i + 1) % n
        a0, a1 = 2 * i, 2 * i + 1
        b0, b1 = (2 * j, 2 * j + 1) if j else (1, 0)  # the half twist
        F += [[a0, b0, a1], [a1, b0, b1]]
    with pytest.raises(ValueError, match="oriented"):
        repair_mesh(np.asarray(V), np.asarray(F))


def test_bad_arrays():
    V, F = square(3)
    with pytest.raises(ValueError, match="out of range"):
        repair_mesh(V, F + 100)
    with pytest.raises(ValueError, match="shape"):
        repair_mesh(V[:, :2], F)
    with pytest.raises(ValueError, match="NaN"):
        repair_mesh(np.where(V == V[0], np.nan, V), F)


@pytest.fixture(scope="module")
def decimated(lv0):
    """The LV decimated by edge collapse (igl.decimate) to four sizes; they leave 1-3 ears."""
    V, F = lv0
    out = {}
    for target in (2500, 2000, 1500, 1000):
        U, G, _, _ = igl.decimate(V, F, target)
        # libigl returns "longlong" faces: int64, but a dtype the jaxtyping hook does not take
        out[target] = (np.asarray(U).astype(np.float64), np.asarray(G).astype(np.int64))
    return out


@pytest.mark.parametrize("target", [2500, 2000, 1500, 1000])
def test_decimated_lv_repairs_parameterises_and_balances(decimated, target):
    U, G = decimated[target]
    with pytest.raises(ValueError, match="all three vertices on the boundary"):
        parameterize(U, G)
    with pytest.warns(UserWarning, match="boundary ears"):
        mesh = MeshSurface(U, G, holes="keep")  # repaired and balanced by default, on the strip
    rep = mesh.repair
    assert len(rep.split_edges) >= 1 and mesh.V.shape[0] == len(U) + len(rep.split_edges)
    np.testing.assert_array_equal(np.asarray(mesh.V)[: len(U)], U.astype(np.asarray(mesh.V).dtype))
    assert mesh.periodic_s
    sh = cell_area_shares(np.asarray(mesh.V), np.asarray(mesh.F), np.asarray(mesh.uv), True)
    assert sh.max() * sh.size <= 4.0
    assert mesh.distortion()["flipped"] == 0


def test_transfer_and_frames_in_the_input_numbering(lv0):
    """A reference stored STL-style (every face its own corners) and a deformed mesh with an ear:
    `transfer_correspondence` answers per vertex of the reference *file*, on the deformed
    file's faces; another frame of the reference file goes through `with_input_vertices`."""
    V0, F = lv0
    V8, _ = heart(8)
    Vs0, Vs8 = V0[F].reshape(-1, 3), V8[F].reshape(-1, 3)
    Fs = np.arange(len(Vs0)).reshape(-1, 3)
    with pytest.warns(UserWarning, match="merged"):
        ref = MeshSurface(Vs0, Fs, holes="keep")
    assert ref.V.shape == V0.shape and ref.vertex_map.shape == (len(Vs0),)
    dfm = ref.with_input_vertices(Vs8)
    corr = transfer_correspondence(ref, dfm)  # identity map: each file vertex onto its frame-8 self
    assert corr.xyz.shape == Vs0.shape and corr.numbering == "input"
    np.testing.assert_allclose(np.asarray(corr.xyz), Vs8, atol=1e-4)
    np.testing.assert_allclose(np.asarray(corr.displacement(ref)), Vs8 - Vs0, atol=1e-4)
    # face and bary refer to the deformed input's faces: rebuild the points from them
    xyz = np.einsum("nk,nkx->nx", np.asarray(corr.bary), Vs8[Fs[np.asarray(corr.face)]])
    np.testing.assert_allclose(xyz, Vs8, atol=1e-4)
    mesh_rows = transfer_correspondence(ref, dfm, numbering="mesh")
    assert mesh_rows.xyz.shape == V0.shape
    with pytest.raises(ValueError, match="numbering must be"):
        transfer_correspondence(ref, dfm, numbering="file")
    # an ear-split deformed mesh: faces reported are its input faces
    U, G, _, _ = igl.decimate(V8, F, 2000)
    U, G = np.asarray(U).astype(np.float64), np.asarray(G).astype(np.int64)  # not "longlong"
    with pytest.warns(UserWarning, match="boundary ears"):
        other = MeshSurface(U, G)
    c = transfer_correspondence(ref, other)
    assert int(np.max(np.asarray(c.face))) < len(G)
    xyz = np.einsum("nk,nkx->nx", np.asarray(c.bary), U[G[np.asarray(c.face)]])
    np.testing.assert_allclose(xyz, np.asarray(c.xyz), atol=1e-4)


def test_apply_repeats_the_ear_splits():
    V, F = square(6, side_ear=True)
    V2, F2, rep = repair_mesh(V, F)
    Vb = 2.0 * V + 1.0  # another frame of the same connectivity
    np.testing.assert_allclose(rep.apply(Vb), 2.0 * V2 + 1.0)
    with pytest.raises(ValueError, match="shape"):
        rep.apply(Vb[:-1])


def test_lv_apical_cup_with_an_ear(lv0):
    """Cutting the LV at half height leaves one ear on the cut (measured); repaired, the cup
    maps to the square and balances."""
    import trimesh

    V, F = lv0
    z = V[:, 2]
    keep = (z[F] < z.min() + 0.5 * np.ptp(z)).all(1)
    m = trimesh.Trimesh(V, F[keep], process=False)
    m.remove_unreferenced_vertices()
    Vd, Fd = np.asarray(m.vertices), np.asarray(m.faces)
    with pytest.raises(ValueError, match="all three vertices on the boundary"):
        parameterize(Vd, Fd)
    with pytest.warns(UserWarning, match="split 1 interior edges of 1 boundary ears"):
        mesh = MeshSurface(Vd, Fd)
    assert not mesh.periodic_s
    assert mesh.distortion(grid=(16, 16))["cell_share_max"] < 1.5


def test_public_names():
    assert jaxstrain.repair_mesh is repair_mesh and jaxstrain.RepairReport is RepairReport
