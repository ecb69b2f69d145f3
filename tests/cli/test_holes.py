"""`relax --holes auto`'s prediction that a tube folds on the strip (`strip_spread`)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import jaxstrain
from jaxstrain._cli._holes import STRIP_SPREAD, strip_spread
from jaxstrain._cli._inputs import load_mesh
from jaxstrain._cli._parts import heart_frame
from tests.mesh_fixtures import jittered_cylinder, regular_cylinder


def _surface(V, F):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # repairs of the raw frames
        return jaxstrain.MeshSurface(V, F)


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
    from jaxstrain._cli._holes import capped_inputs
    from jaxstrain._cli._inputs import mesh_surfaces
    from jaxstrain._cli._relax_commands import _grid_on_cap
    from jaxstrain._relax._sphere_grid import sphere_grid

    path = heart_frame(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        inputs = capped_inputs(mesh_surfaces([path, path]))
    ref, n_file = inputs.surfaces[0], len(inputs.uncapped.surfaces[0].F)
    st = np.asarray(sphere_grid(n).x)
    want = np.asarray(ref.locate(st)[0]).reshape(-1) >= n_file
    got = _grid_on_cap(ref, st, n_file)
    assert 0 < want.sum() < len(st)
    np.testing.assert_array_equal(got, want)
