"""Correspondence transfer from the reference mesh's vertices to the deformed mesh."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxstrain import MeshSurface
from jaxstrain._mesh._transfer import transfer_correspondence
from tests.mesh_fixtures import grid_patch, jittered_cylinder, regular_cylinder, stretch


@pytest.fixture(scope="module")
def meshes():
    Va, Fa, uva = regular_cylinder(24, 7)
    Vb, Fb, uvb = jittered_cylinder(19, 6, seed=2)
    return MeshSurface(Va, Fa, uva, periodic_s=True), MeshSurface(Vb, Fb, uvb, periodic_s=True)


def test_identity_on_the_same_mesh_is_exact(meshes):
    a, _ = meshes
    c = transfer_correspondence(a, a)
    np.testing.assert_allclose(np.asarray(c.xyz), np.asarray(a.V), atol=1e-5)
    assert np.all(np.asarray(c.inside))


def test_other_triangulation_and_stretch(meshes):
    a, b = meshes
    bs = b.with_vertices(stretch(np.asarray(b.V)))
    c = transfer_correspondence(a, bs)
    # the points lie on the stretched cylinder near the stretched reference vertices
    target = stretch(np.asarray(a.V))
    x = np.asarray(c.xyz)
    np.testing.assert_allclose(x[:, 2], target[:, 2], atol=1e-5)  # z is linear in t: exact
    # inscribed polygon: radius between the chord midpoints' and the vertices' (1.2)
    uvb = np.asarray(b.uv)
    ds = np.abs(
        np.mod(
            uvb[np.asarray(b.F)][:, :, 0] - np.roll(uvb[np.asarray(b.F)][:, :, 0], 1, 1) + 0.5, 1
        )
        - 0.5
    )
    r = np.linalg.norm(x[:, :2], axis=1)
    assert np.all(r <= 1.2 + 1e-5) and np.all(r >= 1.2 * np.cos(np.pi * ds.max()) - 1e-5)
    ang = np.angle((x[:, 0] + 1j * x[:, 1]) / (target[:, 0] + 1j * target[:, 1]))
    assert np.abs(ang).max() < 0.02  # chord points vs linear-in-s angle: O(ds^3)
    # bookkeeping: face/bary reproduce xyz, bary sums to 1
    V, F = np.asarray(bs.V), np.asarray(bs.F)
    rebuilt = np.einsum("vk,vkd->vd", np.asarray(c.bary), V[F[np.asarray(c.face)]])
    np.testing.assert_allclose(rebuilt, np.asarray(c.xyz), atol=1e-5)
    np.testing.assert_allclose(np.asarray(c.bary).sum(1), 1.0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(c.displacement(a)), np.asarray(c.xyz) - np.asarray(a.V))


def test_map_rotates_and_result_objects_accepted(meshes):
    a, _ = meshes

    def quarter_turn(st):
        return st + jnp.array([0.25, 0.0])

    c = transfer_correspondence(a, a, quarter_turn)
    V = np.asarray(a.V)
    rotated = np.stack([-V[:, 1], V[:, 0], V[:, 2]], 1)
    np.testing.assert_allclose(np.asarray(c.xyz), rotated, atol=1e-5)
    assert float(np.asarray(c.st)[:, 0].max()) < 1.0  # wrapped

    class Result:  # stands in for RelaxResult: anything with .map
        map = staticmethod(quarter_turn)

    c2 = transfer_correspondence(a, a, Result())
    np.testing.assert_allclose(np.asarray(c2.xyz), np.asarray(c.xyz))


def test_outside_is_flagged(meshes):
    a, _ = meshes
    c = transfer_correspondence(a, a, lambda st: st + jnp.array([0.0, 0.1]))
    t = np.asarray(a.uv)[:, 1]
    np.testing.assert_array_equal(np.asarray(c.inside), t + 0.1 <= 1 + 1e-6)


@pytest.mark.bad_shapes
def test_errors(meshes):
    a, b = meshes
    with pytest.raises(ValueError, match="MeshSurfaces"):
        transfer_correspondence(a, "b")
    with pytest.raises(ValueError, match="callable"):
        transfer_correspondence(a, b, 3)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        transfer_correspondence(a, b, lambda st: st[:, :1])
    with pytest.raises(ValueError, match="NaN"):
        transfer_correspondence(a, b, lambda st: st * jnp.nan)
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    flat = MeshSurface(np.c_[uv, np.zeros(4)], np.array([[0, 1, 2], [0, 2, 3]]), uv)
    with pytest.raises(ValueError, match="periodic_s"):
        transfer_correspondence(flat, b)


def test_a_result_is_transferred_through_its_map_alone(meshes, tmp_path, monkeypatch):
    # the stored transfer program is keyed by the grid, not by the run: two results that differ
    # in their iteration counts and outcome share one program (a whole result in the key made
    # a new program for every run of the command line, 0.8 s with a warm cache)
    import equinox as eqx

    from jaxstrain import relax
    from jaxstrain._util import programs

    a, b = meshes
    result = relax(a, b.with_vertices(stretch(np.asarray(b.V))), grid=(10, 6), max_iterations=3, throw=False)
    other = eqx.tree_at(lambda r: (r.iterations, r.converged, r.result), result, ((7,), True, 0))
    lean = result.map_only()
    st = np.asarray(a.uv)[:20]
    np.testing.assert_array_equal(np.asarray(lean.map(st)), np.asarray(result.map(st)))
    monkeypatch.setattr(programs, "_DIR", tmp_path)
    c1 = transfer_correspondence(a, result.deformed, result)
    c2 = transfer_correspondence(a, result.deformed, other.map)
    np.testing.assert_array_equal(np.asarray(c1.xyz), np.asarray(c2.xyz))
    stored = [p.name for p in tmp_path.iterdir() if p.name.startswith("_transfer-")]
    assert len(stored) == 1, stored


def test_a_transfer_prepared_on_another_thread_is_the_one_used(meshes, tmp_path, monkeypatch):
    # `prepare_transfer` compiles the program on a thread (the command line does it while the
    # relaxation compiles); the next transfer waits for it and exports nothing again
    from jaxstrain._mesh._transfer import prepare_transfer
    from jaxstrain._relax._grid import SquareGrid
    from jaxstrain._relax._types import GridMap
    from jaxstrain._util import programs

    a, _ = meshes
    s, t = np.meshgrid(np.linspace(0, 1, 8, endpoint=False), np.linspace(0, 1, 5), indexing="ij")
    grid = jnp.asarray(np.stack([s, t], -1), jnp.float32)
    quarter = GridMap(grid + jnp.asarray([0.25, 0.0], jnp.float32), SquareGrid(8, 5, True))
    monkeypatch.setattr(programs, "_DIR", tmp_path)
    exports = []
    real_export = programs._export
    monkeypatch.setattr(programs, "_export", lambda *x: (exports.append(1), real_export(*x))[1])
    prepare_transfer(a, a, GridMap(grid, SquareGrid(8, 5, True)).map)  # another map of the same shapes
    c = transfer_correspondence(a, a, quarter.map)
    assert len(exports) == 1
    V = np.asarray(a.V)
    np.testing.assert_allclose(np.asarray(c.xyz), np.stack([-V[:, 1], V[:, 0], V[:, 2]], 1), atol=1e-5)


def _grid_patch(n=8):
    V, F = grid_patch(n, lambda x, y: 0.1 * x * y)
    return V, F, V[:, :2]


def test_a_vertex_in_no_face_is_not_inside():
    """Issue 30 item 13: a reference vertex in no face that the mesh keeps (a user uv is not
    renumbered) has no point to carry: NaN, face -1, `inside=False` in both numberings (it was
    located at its uv and reported inside)."""
    V, F, P = _grid_patch()
    V2 = np.r_[V[:5], [[0.5, 0.5, 9.0]], V[5:]]
    F2 = np.where(F >= 5, F + 1, F)
    uv2 = np.r_[P[:5], [[0.5, 0.5]], P[5:]]
    ref, dfm = MeshSurface(V2, F2, uv2), MeshSurface(V2 * [1.1, 1, 1], F2, uv2)
    assert len(ref.V) == len(V2)  # kept: nothing renumbered
    for numbering in ("input", "mesh"):
        c = transfer_correspondence(ref, dfm, None, numbering=numbering)
        inside = np.asarray(c.inside)
        assert not inside[5] and inside[np.arange(len(V2)) != 5].all()
        assert int(np.asarray(c.face)[5]) == -1 and np.isnan(np.asarray(c.xyz)[5]).all()
        assert np.isfinite(np.asarray(c.xyz)[np.arange(len(V2)) != 5]).all()
