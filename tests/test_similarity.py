"""similarity and similarity_matrix: strain left after relaxation as a shape distance."""

import jax
import numpy as np
import pytest

import jaxstrain
from jaxstrain import GridSurface, shapes
from jaxstrain._grid import parameter_grid
from jaxstrain._similarity import area_weights, as_grid_surfaces

# one small configuration for the batched tests, so they share one compiled program
GRID = (8, 5)
KW = dict(grid=GRID, max_iterations=40, chunk_size=4)
ONE = dict(grid=GRID, max_iterations=40)


def _uniform_energy(radial, axial):
    e1, e2 = (radial**2 - 1) / 2, (axial**2 - 1) / 2
    return e1 * e1 + e2 * e2


@pytest.fixture(scope="module")
def family():
    cyl = shapes.cylinder(1.0, 2.0)
    return [
        cyl,
        shapes.skewed(cyl, 0.05, 0.03),  # the same shape, another parameterisation
        shapes.cylinder(1.1, 2.0),
        shapes.cylinder(1.2, 1.8),
    ]


# --- analytic references -------------------------------------------------------------


def test_area_weights_sum_to_area():
    cyl = shapes.cylinder(1.5, 2.0)
    st = parameter_grid(16, 9, True)
    np.testing.assert_allclose(float(area_weights(cyl, st).sum()), 2 * np.pi * 1.5 * 2.0, rtol=1e-5)
    patch = shapes.plane_patch(2.0, 3.0)
    st = parameter_grid(5, 4, False)
    np.testing.assert_allclose(float(area_weights(patch, st).sum()), 6.0, rtol=1e-6)


def test_uniform_stretch_is_its_strain_energy():
    # uniform strain is a fixed point of the relaxation: the distance is the energy itself
    cyl = shapes.cylinder(1.0, 2.0)
    d = jaxstrain.similarity(cyl, shapes.skewed(shapes.cylinder(1.2, 1.8), 0.05, 0.03), **ONE)
    np.testing.assert_allclose(float(d), _uniform_energy(1.2, 0.9), rtol=2e-3)


def test_reparameterised_copy_is_near_zero(family):
    d = jaxstrain.similarity(family[0], family[1], **ONE)
    before = jaxstrain.strain(family[0], family[1], parameter_grid(*GRID, True))
    assert float(d) < 1e-6
    assert float(before.energy.mean()) > 1e-3  # the skew did cause strain


def test_symmetric_is_mean_of_directions(family):
    a, b = family[0], family[2]
    ab = float(jaxstrain.similarity(a, b, **ONE))
    ba = float(jaxstrain.similarity(b, a, **ONE))
    sym = float(jaxstrain.similarity(a, b, symmetric=True, **ONE))
    np.testing.assert_allclose(ab, _uniform_energy(1.1, 1.0), rtol=2e-3)
    np.testing.assert_allclose(ba, _uniform_energy(1 / 1.1, 1.0), rtol=2e-3)
    np.testing.assert_allclose(sym, 0.5 * (ab + ba), rtol=1e-6)


# --- invariants ------------------------------------------------------------------------


def test_increases_with_deformation():
    cyl = shapes.cylinder(1.0, 2.0)
    bends = [shapes.bent_cylinder(1.0, 2.0, r) for r in (12.0, 6.0, 3.0)]
    D = jaxstrain.similarity_matrix([cyl], bends, throw=False, **KW)
    assert D.shape == (1, 3)
    assert 0 < D[0, 0] < D[0, 1] < D[0, 2], D


def test_rigid_motion_invariance(family):
    cyl = family[2]
    R = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    R = R * np.sign(np.linalg.det(R))
    moved = jaxstrain.ParametricSurface(lambda st: R @ cyl.fn(st) + 1.0, periodic_s=True)
    D = jaxstrain.similarity_matrix([family[0]], [cyl, moved], **KW)
    np.testing.assert_allclose(D[0, 0], D[0, 1], rtol=1e-4)


# --- cross-checks ------------------------------------------------------------------------


def test_matrix_matches_pairwise_similarity(family):
    D, info = jaxstrain.similarity_matrix(family, return_info=True, **KW)
    assert D.shape == (4, 4)
    np.testing.assert_array_equal(np.diag(D), 0.0)
    np.testing.assert_array_equal(np.diag(info["result"]), -1)
    assert np.all(info["result"][~np.eye(4, dtype=bool)] == 0)
    grids = as_grid_surfaces(family, GRID)
    for i, j in [(0, 2), (2, 0), (0, 3), (1, 3)]:
        a = jax.tree.map(lambda p, i=i: p[i], grids)
        b = jax.tree.map(lambda p, j=j: p[j], grids)
        one = float(jaxstrain.similarity(a, b, **ONE))
        np.testing.assert_allclose(D[i, j], one, rtol=1e-3, atol=1e-7)
    assert D[0, 1] < 1e-5 and D[1, 0] < 1e-5  # copies
    assert D[0, 3] > D[0, 2] > 1e-3


def test_symmetric_matrix_and_targets(family):
    D = jaxstrain.similarity_matrix(family, **KW)
    S = jaxstrain.similarity_matrix(family, symmetric=True, **KW)
    np.testing.assert_allclose(S, S.T)
    np.testing.assert_allclose(S, 0.5 * (D + D.T), rtol=1e-6, atol=1e-12)
    T = jaxstrain.similarity_matrix(family[:2], family[2:], **KW)
    np.testing.assert_allclose(T, D[:2, 2:], rtol=1e-5, atol=1e-9)
    TS = jaxstrain.similarity_matrix(family[:2], family[2:], symmetric=True, **KW)
    np.testing.assert_allclose(TS, S[:2, 2:], rtol=1e-5, atol=1e-9)


def test_chunking_and_padding_do_not_change_values(family):
    a = jaxstrain.similarity_matrix(family, **KW)  # 12 pairs in chunks of 4
    b = jaxstrain.similarity_matrix(family[:3], **KW)  # 6 pairs: last chunk padded
    # other batch companions: equal to rounding (near-zero copies converge to noise ~1e-10)
    np.testing.assert_allclose(b, a[:3, :3], rtol=1e-5, atol=1e-9)


def test_stacked_grid_surface_input(family):
    stacked = as_grid_surfaces(family, GRID)
    assert isinstance(stacked, GridSurface) and stacked.points.shape[0] == 4
    np.testing.assert_array_equal(
        jaxstrain.similarity_matrix(stacked, **KW), jaxstrain.similarity_matrix(family, **KW)
    )


def test_progress_bar(family, capsys):
    jaxstrain.similarity_matrix(family[:2], progress=True, **KW)
    assert "similarity" in capsys.readouterr().err


def test_not_converged_raises_or_reports(family):
    with pytest.raises(RuntimeError, match="did not converge"):
        jaxstrain.similarity_matrix(family[:2], grid=GRID, max_iterations=1, chunk_size=4)
    D, info = jaxstrain.similarity_matrix(
        family[:2], grid=GRID, max_iterations=1, chunk_size=4, throw=False, return_info=True
    )
    assert np.all(np.isfinite(D)) and info["result"][0, 1] == 1 and info["iterations"][0, 1] == 1


# --- bad input -------------------------------------------------------------------------


def test_bad_input(family):
    patch = shapes.sphere_patch()
    with pytest.raises(ValueError, match="periodic_s"):
        jaxstrain.similarity_matrix([family[0], patch], **KW)
    with pytest.raises(ValueError, match="periodic_s"):
        jaxstrain.similarity(family[0], patch)
    with pytest.raises(ValueError, match="shapes"):
        jaxstrain.similarity_matrix([], **KW)
    with pytest.raises(ValueError, match=r"shapes\[1\]"):
        jaxstrain.similarity_matrix([family[0], "cylinder"], **KW)
    with pytest.raises(ValueError, match="features"):
        jaxstrain.similarity_matrix(family, features=([[0.5, 0.5]], [[0.5, 0.5]], 1.0), **KW)
    with pytest.raises(ValueError, match="grid"):
        jaxstrain.similarity_matrix(family, grid=(2, 5))
    with pytest.raises(ValueError, match="chunk_size"):
        jaxstrain.similarity_matrix(family, grid=GRID, chunk_size=0)
    with pytest.raises(ValueError, match="boundary"):
        jaxstrain.similarity_matrix(family, grid=GRID, boundary="glued")
