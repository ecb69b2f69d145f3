"""`--holes`: the library's `MeshSurface(holes=...)` as the command line uses it (the prediction that
a tube folds on the strip, `strip_spread`; the caps; the epicardium's four openings)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import jaxstrain
from jaxstrain._cli._inputs import load_mesh
from jaxstrain._cli._parts import heart_frame
from jaxstrain._mesh._caps import STRIP_SPREAD
from jaxstrain._mesh._caps import strip_spread as _spread
from tests.mesh_fixtures import jittered_cylinder, regular_cylinder


def strip_spread(surface) -> float:
    return _spread(surface.V, surface.F, surface.uv, surface.periodic_s)


def _surface(V, F):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # repairs of the raw frames
        return jaxstrain.MeshSurface(V, F, holes="keep")  # the strip, whose spread is measured


@pytest.mark.parametrize("make", [regular_cylinder, jittered_cylinder])
def test_even_cylinders_have_no_spread(make):
    V, F, _ = make()
    assert strip_spread(_surface(V, F)) < 1.2  # measured 1.0 and 1.09


def test_spread_is_invariant_to_rigid_motion_and_scale():
    V, F, _ = jittered_cylinder()
    R = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    a = strip_spread(_surface(V, F))
    b = strip_spread(_surface(3.0 * V @ R.T + [10.0, -2.0, 5.0], F))
    assert np.isclose(a, b, rtol=1e-3)


@pytest.mark.parametrize(("taper", "low", "high"), [(0.75, 8.0, 25.0), (0.97, 200.0, 0.6 * STRIP_SPREAD)])
def test_tapered_tubes_stay_on_the_strip(taper, low, high):
    """Cones from radius 1 to 1 - taper: the spread grows with the taper (measured 13.6 and 355:
    both relax on the strip, 0 and 0 results), and stays below the cap threshold."""
    V, F, _ = regular_cylinder(n_s=48, n_t=25)
    z = V[:, 2] / 2.0  # 0..1 along the axis
    V = V * np.stack([1.0 - taper * z, 1.0 - taper * z, np.ones_like(z)], axis=1)
    assert low < strip_spread(_surface(V, F)) < high


def test_raw_two_valve_lv_is_predicted_to_fold_and_the_cut_tube_is_not():
    V, F = load_mesh(heart_frame(0))
    assert strip_spread(_surface(V, F)) > 1.5 * STRIP_SPREAD  # measured 2424
    keep, Ft = jaxstrain.ventricle_tube(V, F)
    assert strip_spread(_surface(V[keep], np.asarray(Ft))) < STRIP_SPREAD / 50  # measured 10.6


@pytest.mark.parametrize("n", [8, 24])
def test_grid_points_on_the_caps_match_the_mesh_location(n):
    """`grid_on_cap` is tested on the host against the cap faces only (no compiled program):
    the same points as locating the grid among all faces of the capped LV (n = 24 has points
    whose antipode lies in a cap, which a test of the barycentric signs alone takes for inside)."""
    from jaxstrain._mesh._caps import grid_on_cap
    from jaxstrain._relax._sphere_grid import sphere_grid

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = jaxstrain.MeshSurface(*load_mesh(heart_frame(0)), holes="cap")
    n_file = len(ref.F) - len(ref.repair.cap_owner)
    st = np.asarray(sphere_grid(n).x)
    want = np.asarray(ref.locate(st)[0]).reshape(-1) >= n_file
    got = grid_on_cap(ref, st)
    assert 0 < want.sum() < len(st)
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("offset", [0.0, 1e6])
def test_the_command_line_caps_the_library_surface(offset):
    """The command line's surfaces are the library's `MeshSurface(V, F, holes="auto")` (the LV is
    capped), also far from the origin, and another frame of the template is the first one's
    `with_input_vertices` (the same caps, centres placed for it)."""
    from jaxstrain._cli._inputs import mesh_surfaces

    V0, F = load_mesh(heart_frame(0))
    V8, _ = load_mesh(heart_frame(8))
    meshes = [(V0 + offset, F), (V8 + offset, F)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a, b = mesh_surfaces(["a.obj", "b.obj"], meshes, holes="auto").surfaces
        ref = jaxstrain.MeshSurface(V0 + offset, F)
    dfm = ref.with_input_vertices(V8 + offset)
    assert len(ref.repair.cap_loops) == 2 and a.repair == ref.repair and a.origin == ref.origin
    for x, y in ((a, ref), (b, dfm)):
        np.testing.assert_array_equal(np.asarray(x.V), np.asarray(y.V))
        np.testing.assert_array_equal(np.asarray(x.uv), np.asarray(y.uv))
        np.testing.assert_array_equal(np.asarray(x.F), np.asarray(y.F))


def test_cap_centres_move_with_the_mesh():
    """The command line scales meshes by a power of 4 and the library centres far-away ones: cap
    centres (the loops' means) move with translation and scale, so the capped geometry is the same."""
    V, F = load_mesh(heart_frame(0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = jaxstrain.MeshSurface(V, F, holes="cap")
        b = jaxstrain.MeshSurface(4.0 * V + [3e5, -2e5, 1e5], F, holes="cap")
    assert a.repair.cap_loops == b.repair.cap_loops
    n = len(a.repair.cap_loops)
    ca = np.asarray(a.V, np.float64)[-n:]
    cb = np.asarray(b.V, np.float64)[-n:] + np.asarray(b.origin)
    np.testing.assert_allclose(cb, 4.0 * ca + [3e5, -2e5, 1e5], atol=1e-2)  # float32 centred values


def test_a_mesh_with_four_holes_is_capped_and_relaxed(tmp_path, capsys):
    """The epicardium has four valve openings: no parameter domain of its own. `--holes auto`
    (the default) caps all four and relaxes on the sphere; `--holes keep` names the topology."""
    import json

    from jaxstrain._cli._main import main

    epi0, epi8 = heart_frame(0, "EPICARDIAL"), heart_frame(8, "EPICARDIAL")
    out = tmp_path / "r.npz"
    code = main(["relax", str(epi0), str(epi8), "-o", str(out), "--grid", "6", "6", "--no-figure", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["holes_capped"] == 4 and "4 boundary loops" in summary["holes_reason"]
    data = np.load(out)
    V8, F8 = load_mesh(epi8)
    assert data["vertex_xyz"].shape == (len(load_mesh(epi0)[0]), 3)
    face = data["vertex_face"]
    assert face.min() >= 0 and face.max() < len(F8)  # faces of the deformed file, none on a cap
    # the points lie on the deformed file's surface
    rebuilt = np.einsum("nk,nkx->nx", data["vertex_bary"], V8[F8[face]])
    np.testing.assert_allclose(rebuilt, data["vertex_xyz"], atol=1e-3)
    code = main(["relax", str(epi0), str(epi8), "-o", str(tmp_path / "k.npz"), "--holes", "keep", "--no-figure"])
    assert code == 2 and "boundary loop" in capsys.readouterr().err


def test_boundary_loops_are_counted_on_the_repaired_mesh():
    """A tube whose seam vertices the file duplicates has one boundary loop as written and two
    repaired: `holes` decides on the repaired mesh (what is capped or parameterised)."""
    from jaxstrain._mesh._caps import boundary_loops

    V, F, uv = regular_cylinder()
    seam = np.flatnonzero(np.isclose(uv[:, 0], 0))
    copy = dict(zip(seam.tolist(), range(len(V), len(V) + len(seam)), strict=True))
    centre = V[F].mean(1)
    F2 = F.copy()
    for f in np.flatnonzero(np.arctan2(centre[:, 1], centre[:, 0]) < 0):  # one side of the seam
        F2[f] = [copy.get(int(v), int(v)) for v in F[f]]
    V2 = np.concatenate([V, V[seam]])
    assert len(boundary_loops(F2)) == 1  # as written
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert len(jaxstrain.MeshSurface(V2, F2, holes="cap").repair.cap_loops) == 2
