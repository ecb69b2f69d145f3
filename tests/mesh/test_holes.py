"""`MeshSurface(..., holes=...)`: boundary loops capped for the sphere where a strip grid cannot
follow the map, recorded in the repair report, and results given back on the input's mesh."""

import warnings

import numpy as np
import pytest

import jaxstrain
from jaxstrain import MeshSurface, transfer_correspondence
from jaxstrain._mesh._caps import uncap_points
from jaxstrain._relax._results import ACCEPTED
from tests.mesh_fixtures import HEART, heart, regular_cylinder


def _quiet(*args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return MeshSurface(*args, **kwargs)


def test_raw_lv_is_capped_by_default_and_kept_on_request():
    V, F = heart(0)
    with pytest.warns(UserWarning, match=r"capped 2 boundary loops \(holes='auto': .* cells vary in shape by a factor \d+"):
        mesh = MeshSurface(V, F)
    assert mesh.domain == "sphere"
    rep = mesh.repair
    assert sorted(len(loop) for loop in rep.cap_loops) == [24, 48]  # aortic, mitral rings
    assert mesh.V.shape[0] == len(V) + 2 and mesh.F.shape[0] == len(F) + 72
    assert len(rep.cap_owner) == 72 and "capped 2 boundary loops" in rep.describe()
    np.testing.assert_array_equal(mesh.vertex_map, np.arange(len(V)))  # input vertices first
    kept = _quiet(V, F, holes="keep")
    assert kept.domain == "strip" and not kept.repair.cap_loops


def test_even_tube_keeps_its_strip_and_cap_closes_it():
    V, F, _ = regular_cylinder()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing to say: an even cylinder stays a tube
        assert MeshSurface(V, F).domain == "strip"
    with pytest.warns(UserWarning, match=r"capped 2 boundary loops \(holes='cap'\)"):
        capped = MeshSurface(V, F, holes="cap")
    assert capped.domain == "sphere"
    with pytest.raises(ValueError, match="holes must be one of"):
        MeshSurface(V, F, holes="close")


def test_holes_records_the_choice_and_capped_closes_a_kept_tube():
    """`holes` says what was decided ("auto": a tube kept on the strip that `relax` may cap);
    `capped()` is the mesh `holes="cap"` makes: the same vertices, faces and repair."""
    V, F, _ = regular_cylinder(n_s=16, n_t=6)
    tube = MeshSurface(V, F)
    assert tube.holes == "auto" and tube.domain == "strip"
    assert _quiet(V, F, holes="keep").holes == "keep" and _quiet(V, F, holes="cap").holes == "cap"
    closed, want = _quiet(V, F, holes="cap"), tube.capped("because")
    assert closed.holes == "cap" and closed.domain == "sphere" and closed.capped() is closed
    assert want.holes == "cap" and want.domain == "sphere" and want.repair.cap_reason == "because"
    assert want.repair.cap_loops == closed.repair.cap_loops and len(want.repair.cap_owner) == 32
    np.testing.assert_allclose(np.asarray(want.V), np.asarray(closed.V), atol=1e-6)
    np.testing.assert_array_equal(np.asarray(want.F), np.asarray(closed.F))
    np.testing.assert_allclose(np.linalg.norm(np.asarray(want.uv), axis=1), 1.0, atol=1e-5)


def test_relax_caps_a_tube_whose_strip_relaxation_is_not_accepted():
    """Two `holes="auto"` tubes whose strip relaxation stops (here at `max_iterations=1`, result 1)
    are relaxed again capped, once: a `CappedRelaxResult` saying why, with the strip's result and
    the capped meshes, which `transfer_correspondence` of the two tubes uses (rows of the input's
    vertices, faces of the input's). Under `holes="keep"` the strip's result stands."""
    from jaxstrain._pairing._holes import CappedRelaxResult

    V, F, _ = regular_cylinder(n_s=16, n_t=6)
    ref, dfm = MeshSurface(V, F), MeshSurface(V * [1.1, 1.1, 0.9], F)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = jaxstrain.relax(ref, dfm, max_iterations=1, throw=False, align=None)
    assert isinstance(result, CappedRelaxResult) and result.domain == "sphere"
    assert int(result.strip.result) == 1 and "strip relaxation did not converge" in result.holes
    assert result.reference.holes == "cap" and result.holes in result.reference.repair.cap_reason
    corr = transfer_correspondence(ref, dfm, result)
    assert corr.xyz.shape == (len(V), 3) and np.asarray(corr.face).max() < len(F)
    kept = jaxstrain.relax(_quiet(V, F, holes="keep"), _quiet(V, F, holes="keep"), max_iterations=1, throw=False)
    assert isinstance(kept, jaxstrain.RelaxResult) and kept.periodic_s and int(kept.result) == 1


def test_a_choice_of_strip_keeps_the_loops():
    V, F = heart(0)
    assert _quiet(V, F, periodic_s=True).domain == "strip"


def test_another_frame_places_the_cap_centres():
    V0, F = heart(0)
    V8, _ = heart(8)
    ref = _quiet(V0, F)
    other = ref.with_input_vertices(V8)
    Vo = np.asarray(other.V, np.float64)
    for k, loop in enumerate(ref.repair.cap_loops):
        np.testing.assert_allclose(Vo[len(V0) + k], V8[list(loop)].mean(axis=0), atol=1e-4)


def test_points_on_a_cap_move_to_the_edge_they_border():
    V, F = heart(0)
    mesh = _quiet(V, F)
    rep = mesh.repair
    n0 = len(F)
    caps = np.asarray(mesh.F)[n0:]
    face = n0 + np.array([0, 5, 30])
    bary = np.array([[0.2, 0.3, 0.5], [0.6, 0.2, 0.2], [0.0, 0.1, 0.9]])
    f, b, on_cap = uncap_points(rep, face, bary)
    assert on_cap.all() and np.all(f < n0)
    Vm = np.asarray(mesh.V, np.float64)
    for i, (row, w) in enumerate(zip(face, bary, strict=True)):
        cb, ca, _ = caps[row - n0]
        p = b[i] @ Vm[np.asarray(mesh.F)[f[i]]]
        expected = (w[0] * Vm[cb] + w[1] * Vm[ca]) / (w[0] + w[1])  # on edge a b, from the centre
        np.testing.assert_allclose(p, expected, atol=1e-5)
        assert np.isclose(b[i].sum(), 1.0) and np.count_nonzero(b[i]) <= 2


def test_transfer_on_capped_meshes_answers_on_the_input_faces():
    V0, F = heart(0)
    V8, _ = heart(8)
    ref = _quiet(V0, F)
    dfm = ref.with_input_vertices(V8)
    corr = transfer_correspondence(ref, dfm)  # identity: every input vertex onto its frame-8 self
    assert corr.xyz.shape == V0.shape and np.all(np.asarray(corr.face) < len(F))
    np.testing.assert_allclose(np.asarray(corr.xyz), V8, atol=1e-3)

    import jax.numpy as jnp

    centre = jnp.asarray(np.asarray(ref.uv)[len(V0)])

    def onto_cap(st):  # every point next to the first cap's centre: on that cap
        q = 0.999 * centre + 0.001 * st
        return q / jnp.linalg.norm(q, axis=-1, keepdims=True)

    corr = transfer_correspondence(ref, dfm, onto_cap)
    assert not np.asarray(corr.inside).any() and np.all(np.asarray(corr.face) < len(F))
    loop = list(ref.repair.cap_loops[0])
    ring = V8[loop]
    # every answer lies on the first loop's ring (an edge between two of its vertices)
    d = np.min(np.linalg.norm(np.asarray(corr.xyz)[:, None] - ring[None], axis=-1), axis=1)
    edge = np.max(np.linalg.norm(np.diff(ring, axis=0), axis=1))
    assert d.max() <= edge


def test_three_loops_of_a_flat_sheet_say_they_were_capped():
    import trimesh

    from tests.mesh.test_param import plane_grid

    V, F = plane_grid(11)
    cen = V[F].mean(1)[:, :2]
    holes = (np.linalg.norm(cen - [0.3, 0.5], axis=1) < 0.12) | (np.linalg.norm(cen - [0.7, 0.5], axis=1) < 0.12)
    m = trimesh.Trimesh(V, F[~holes], process=False)
    m.remove_unreferenced_vertices()
    with pytest.raises(ValueError, match="3 boundary loops were capped .* no spherical map"):
        _quiet(m.vertices, m.faces)
    with pytest.raises(ValueError, match="3 boundary loop"):
        _quiet(m.vertices, m.faces, holes="keep")


@pytest.mark.parametrize("pair", [(0, 4), (8, 0)])
def test_library_relaxes_the_raw_lv_with_default_arguments(pair):
    """Issue 26: `relax(MeshSurface(V0, F0), MeshSurface(Vk, Fk))` on the raw two-valve LV stopped
    with "no step without a fold-over" on the strip; capped by default it converges."""
    a, b = (_quiet(*heart(k)) for k in pair)
    result = jaxstrain.relax(a, b)  # throw=True: raises unless converged
    assert result.converged and result.result in ACCEPTED and result.result != 2
    corr = transfer_correspondence(a, b, result)
    assert corr.xyz.shape == (len(heart(pair[0])[0]), 3) and np.all(np.isfinite(np.asarray(corr.xyz)))


@pytest.mark.slow
def test_library_relaxes_the_epicardium_with_four_openings():
    def epi(k):
        V, F = jaxstrain.read_mesh(str(HEART / f"patient1_EPICARDIAL_{k:03d}.obj"))
        return V, F

    (V0, F0), (V8, F8) = epi(0), epi(8)
    with pytest.warns(UserWarning, match=r"capped 4 boundary loops \(holes='auto': 4 boundary loops"):
        ref = MeshSurface(V0, F0)
    dfm = _quiet(V8, F8)
    result = jaxstrain.relax(ref, dfm)
    assert result.converged and result.result != 2


def test_frames_of_one_template_hold_the_rotation_and_stay_near_it():
    """A capped pair of one template starts at the template correspondence; free, the map drifted
    along the sphere's near-neutral rotations (LV 000 -> 022: median 2.37 mm from the template);
    held by default where no alignment was searched: 0.58 mm."""
    V0, F = heart(0)
    V22, _ = heart(22)
    ref = _quiet(V0, F)
    dfm = ref.with_input_vertices(V22)
    result = jaxstrain.relax(ref, dfm)
    err = np.linalg.norm(np.asarray(transfer_correspondence(ref, dfm, result).xyz) - V22, axis=1)
    assert np.median(err) < 1.2


def test_one_face_hole_is_capped_as_a_puncture_and_real_disks_are_kept():
    """Issue 30 item 10: a closed mesh with one face removed is a closed surface with a puncture:
    `holes="auto"` caps it (saying why); a hemisphere and a deep bag keep their rim."""
    from tests.sphere_fixtures import icosphere

    for level in (1, 3):  # 80 faces (the loop 0.55 x sqrt(area) long) and 1280 (0.12)
        V, F = icosphere(level)
        V, F = np.asarray(V), np.asarray(F)
        with pytest.warns(UserWarning, match=r"capped 1 boundary loops \(holes='auto': its one boundary loop \(3 edges, .* is a puncture"):
            mesh = MeshSurface(V, np.delete(F, 7, 0))
        assert mesh.domain == "sphere" and len(mesh.repair.cap_loops) == 1
    z = V[F].mean(axis=1)[:, 2]
    for keep in (z < 0.0, z < 0.9):  # a hemisphere; a sphere without its cap above z = 0.9
        disk = _quiet(V, F[keep])
        assert disk.domain != "sphere" and not disk.repair.cap_loops
