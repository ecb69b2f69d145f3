"""float32 on raw coordinates (issue 19, case 2): strain does not depend on translating either
surface or on a common scale, so coordinates are centred (and scaled) in float64 before anything
is rounded to float32; outputs keep the input's units; what float32 still cannot hold is named."""

from __future__ import annotations

import warnings

import jax
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain._util.precision import PrecisionWarning
from tests.mesh_fixtures import heart

V0, F0 = heart(0)
V8, _ = heart(8)
E1 = np.asarray(js.mesh_strain(V0, V8, F0).E1)
ST = np.random.default_rng(0).uniform(0.1, 0.9, (64, 2))


@pytest.mark.parametrize("shift", [1e6, 1e8])
def test_mesh_strain_is_invariant_to_a_far_offset(shift):
    """Before: max |dE1| 0.127 at 1e6 (microscope stage offsets in nm) and E1 up to 8192 at 1e8."""
    e = np.asarray(js.mesh_strain(V0 + shift, V8 + shift, F0).E1)
    assert np.abs(e - E1).max() < 1e-5


def test_mesh_strain_translating_each_surface_separately():
    e = np.asarray(js.mesh_strain(V0 + [1e6, -2e6, 3e5], V8 - 3e7, F0).E1)
    assert np.abs(e - E1).max() < 1e-5


@pytest.mark.parametrize("scale", [1e10, 1e-10, 1e20])
def test_mesh_strain_is_invariant_to_a_common_scale(scale):
    """Before: coordinates scaled by 1e10 made every E1 NaN (and --json printed NaN)."""
    e = np.asarray(js.mesh_strain(V0 * scale, V8 * scale, F0).E1)
    assert np.all(np.isfinite(e)) and np.abs(e - E1).max() < 1e-5


def test_mesh_surface_far_from_the_origin_is_centred_in_float64():
    near = js.MeshSurface(V0, F0, holes="keep")  # the strip (ST): the raw LV would be capped
    far = js.MeshSurface(V0 + 1e6, F0, holes="keep")
    assert near.origin is None and far.origin is not None
    np.testing.assert_allclose(np.asarray(far.V, np.float64) + far.origin, V0 + 1e6, atol=1e-4, rtol=0)
    d_near = js.strain(near, near.with_vertices(V8), ST)
    d_far = js.strain(far, far.with_vertices(V8 + 1e6), ST)
    assert np.abs(np.asarray(d_far.E1) - np.asarray(d_near.E1)).max() < 1e-4
    corr = js.transfer_correspondence(far, far.with_vertices(V8 + 1e6))
    np.testing.assert_allclose(np.asarray(corr.xyz, np.float64), V8 + 1e6, atol=0.2, rtol=0)  # units kept


def test_relax_outputs_are_in_the_input_coordinates():
    kw = dict(max_iterations=2, throw=False)  # (the capped LV's relaxation amplifies rounding)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the capping's line: the raw LV relaxes on the sphere
        near = js.MeshSurface(V0, F0)
        far = js.MeshSurface(V0 + 1e6, F0)
    a = js.relax(near, near.with_input_vertices(V8), **kw)
    b = js.relax(far, far.with_input_vertices(V8 + 1e6), **kw)
    for x, y in ((b.ref_points, a.ref_points), (b.def_points, a.def_points)):
        np.testing.assert_allclose(np.asarray(x, np.float64), np.asarray(y, np.float64) + 1e6, atol=0.2, rtol=0)
    assert np.abs(np.asarray(b.strain_after.E1) - np.asarray(a.strain_after.E1)).max() < 1e-3


def _closed_pair():
    """An ellipsoid (radius up to 1.2) and the same stretched by 1.2: one connectivity."""
    from tests.sphere_fixtures import ellipsoid

    V, F = ellipsoid(2, (1.0, 1.1, 1.2))
    return V, 1.2 * V, F


def _closed_relax_and_transfer(shift: float):
    V, W, F = _closed_pair()
    ref, dfm = js.MeshSurface(V + shift, F), js.MeshSurface(W + shift, F)
    result = js.relax(ref, dfm, throw=False)
    return result, js.transfer_correspondence(ref, dfm, result)


def test_closed_pair_far_from_the_origin_keeps_its_positions():
    """Issue 30, case 8: a closed pair offset by 1e6 gave `vertex_xyz` off by a median of
    0.029 on a radius of 1.2 (measured here): the origin was added back in float32, whose
    spacing at 1e6 is 0.06. Now in float64: the positions of the run without the offset,
    plus the offset; float64 inputs give float64 positions."""
    shift = 1e6
    V, W, F = _closed_pair()
    size = np.ptp(W, axis=0).max()
    near, near_xyz = _closed_relax_and_transfer(0.0)
    far, far_xyz = _closed_relax_and_transfer(shift)
    for a, b in ((near_xyz.xyz, far_xyz.xyz), (near.ref_points, far.ref_points), (near.def_points, far.def_points)):
        err = np.linalg.norm(np.asarray(b, np.float64) - shift - np.asarray(a, np.float64), axis=-1)
        assert err.max() < 1e-4 * size, (np.median(err), err.max())
        assert np.asarray(b).dtype == np.float64
    moved = np.asarray(far_xyz.displacement(js.MeshSurface(V + shift, F)))
    np.testing.assert_allclose(moved, np.asarray(near_xyz.xyz) - V, atol=1e-4 * size, rtol=0)


def _tiny_triangles():
    """A triangle 1e-5 of the bounding box beside one big triangle (1e-7 is refused as zero-area)."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.5, 0.5, 0], [0.5 + 1e-5, 0.5, 0], [0.5, 0.5 + 1e-5, 0]])
    return V, np.array([[0, 1, 2], [3, 4, 5]])


def test_what_float32_cannot_represent_is_named():
    V, F = _tiny_triangles()
    if jax.config.jax_enable_x64:
        pytest.skip("float32 only")
    with pytest.warns(PrecisionWarning, match="jax_enable_x64"):
        js.mesh_strain(V, V * 1.1, F)
    with jax.enable_x64(True), warnings.catch_warnings():
        warnings.simplefilter("error", PrecisionWarning)
        e = np.asarray(js.mesh_strain(V, V * 1.1, F).E1)
    np.testing.assert_allclose(e, 0.5 * (1.1**2 - 1), rtol=1e-9)


def test_float32_numpy_input_is_checked_in_the_program():
    """float32 NumPy vertices go to the program as they are: the short-edge warning and the
    rescaling of an extent float32 products overflow come from the program's own reductions."""
    if jax.config.jax_enable_x64:
        pytest.skip("float32 only")
    V, F = _tiny_triangles()
    V = (V + 3.0).astype(np.float32)
    with pytest.warns(PrecisionWarning) as record:
        js.mesh_principal_strains(V, V * np.float32(1.1), F)
    said = [str(w.message) for w in record]
    assert [m.split(":")[0] for m in said] == ["V_ref", "V_def"] and all("jax_enable_x64" in m for m in said)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PrecisionWarning)
        small = js.mesh_strain(V0.astype(np.float32), (V0 * 1.1).astype(np.float32), F0)
        big = js.mesh_strain((V0 * 1e12).astype(np.float32), (V0 * 1.1e12).astype(np.float32), F0)
    # unscaled, |u x w|^2 of 1e12-sized edges overflows float32 (inf/NaN strain)
    for field in (small, big):  # float32 rounding of the inputs themselves: ~2e-4 relative
        np.testing.assert_allclose(np.asarray(field.E1), 0.5 * (1.1**2 - 1), rtol=1e-3)


def test_mesh_surface_of_huge_size_warns():
    """Sizes whose fourth power overflows float32 (the metric's determinant): warn, naming x64."""
    if jax.config.jax_enable_x64:
        pytest.skip("float32 only")
    with pytest.warns(PrecisionWarning, match="over- or underflows float32"):
        js.MeshSurface(V0 * 1e10, F0)


def test_grid_surface_far_from_the_origin_warns():
    if jax.config.jax_enable_x64:
        pytest.skip("float32 only")
    s, t = np.meshgrid(np.linspace(0, 1, 8), np.linspace(0, 1, 6), indexing="ij")
    pts = np.stack([s, t, s * t], -1) * 1e-3 + 1e2
    with pytest.warns(PrecisionWarning, match="points"):
        js.GridSurface(pts)
    with warnings.catch_warnings():
        warnings.simplefilter("error", PrecisionWarning)
        js.GridSurface(pts - 1e2)
