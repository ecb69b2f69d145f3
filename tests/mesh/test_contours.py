"""tube_from_contours: a periodic MeshSurface from stacked closed contours."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain
from jaxstrain import shapes
from jaxstrain._mesh._contours import tube_from_contours
from tests.conftest import tol


def _cylinder_contours(n_rings=9, n_pts=40, radius=1.0, length=2.0):
    s = np.arange(n_pts) / n_pts
    t = np.linspace(0, 1, n_rings)
    a = 2 * np.pi * s
    return np.stack(
        [
            np.stack([radius * np.cos(a), radius * np.sin(a), np.full_like(a, length * tk)], 1)
            for tk in t
        ]
    )


def test_sampling_is_the_correspondence():
    C = _cylinder_contours()
    tube = tube_from_contours(C)
    assert tube.periodic_s
    R, n = C.shape[:2]
    st = np.stack(np.meshgrid(np.arange(n) / n, np.arange(R) / (R - 1), indexing="xy"), -1)
    np.testing.assert_allclose(np.asarray(tube(st)), C, atol=1e-5)
    # beyond s = 1 the tube wraps
    np.testing.assert_allclose(np.asarray(tube(st + np.array([1.0, 0.0]))), C, atol=1e-5)


def test_strain_against_parametric_cylinder():
    """Inscribed polygonal tube vs the exact cylinder: strain = chord factor only."""
    n = 64
    tube = tube_from_contours(_cylinder_contours(n_rings=5, n_pts=n))
    st = np.random.default_rng(0).uniform([0, 0.05], [1, 0.95], size=(200, 2))
    f = jaxstrain.strain(tube, shapes.cylinder(1.0, 2.0), st)
    chord = np.sin(np.pi / n) / (np.pi / n)  # polygon side / arc
    e_circ = 0.5 * (chord**-2 - 1)
    np.testing.assert_allclose(np.asarray(f.E1), e_circ, atol=2e-5)
    np.testing.assert_allclose(np.asarray(f.E2), 0.0, atol=2e-5)


def test_stretched_tube_strain_exact(precision):
    """Same sampling, tube scaled 1.2 radially and 0.9 axially: every facet strains exactly so."""
    A = tube_from_contours(_cylinder_contours())
    B = tube_from_contours(_cylinder_contours(radius=1.2, length=1.8))
    assert A.V.dtype == (np.float64 if precision == "float64" else np.float32)
    st = np.random.default_rng(1).uniform(size=(100, 2))
    f = jaxstrain.strain(A, B, st)
    atol = tol(precision, 1e-5, 1e-12)
    np.testing.assert_allclose(np.asarray(f.E1), 0.5 * (1.2**2 - 1), atol=atol)
    np.testing.assert_allclose(np.asarray(f.E2), 0.5 * (0.9**2 - 1), atol=atol)


def test_list_input_resampling_and_repeated_point():
    C = _cylinder_contours(n_rings=3, n_pts=30)
    rings = [np.concatenate([C[0], C[0][:1]]), C[1][::2], C[2]]  # closed copy, coarser ring
    with pytest.raises(ValueError, match="same number of points"):
        tube_from_contours(rings)
    tube = tube_from_contours(rings, n_points=24)
    assert tube.V.shape == (72, 3)
    np.testing.assert_allclose(np.asarray(tube(jnp.array([0.0, 0.0]))), C[0][0], atol=1e-6)


@pytest.mark.bad_shapes
def test_bad_contours():
    C = _cylinder_contours(n_rings=4, n_pts=12)
    with pytest.raises(ValueError, match="at least 2 rings"):
        tube_from_contours(C[:1])
    with pytest.raises(ValueError, match="wind the same way"):
        tube_from_contours(np.stack([C[0], C[1][::-1], C[2], C[3]]))
    bad = C.copy()
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match=r"contours\[1\].*NaN"):
        tube_from_contours(bad)
    with pytest.raises(ValueError, match="shape"):
        tube_from_contours(C[..., :2])
