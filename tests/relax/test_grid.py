"""The relaxation grid: conventions, neighbours, fold detection, interpolation."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxstrain import parameter_grid
from jaxstrain._relax._grid import (
    OFFSETS,
    bilinear,
    cell_areas,
    grid_ok,
    neighbour_weights,
    neighbours,
    prolongate,
    scatter_neighbours,
    shift,
)


def test_grid_convention_periodic_and_open():
    st = np.asarray(parameter_grid(4, 3, periodic_s=True))
    assert st.shape == (4, 3, 2)
    np.testing.assert_allclose(st[:, 0, 0], [0, 0.25, 0.5, 0.75])
    np.testing.assert_allclose(st[0, :, 1], [0, 0.5, 1])
    st = np.asarray(parameter_grid(5, 3, periodic_s=False))
    np.testing.assert_allclose(st[:, 0, 0], [0, 0.25, 0.5, 0.75, 1.0])


@pytest.mark.bad_shapes
@pytest.mark.parametrize("bad", [2, 0, 2.5, True])
def test_grid_rejects_small_or_non_integer(bad):
    with pytest.raises(ValueError, match="ns"):
        parameter_grid(bad, 4)


def test_shift_and_neighbours_match_numpy_roll():
    a = np.random.default_rng(0).normal(size=(5, 4, 3))
    for di, dj in OFFSETS:
        np.testing.assert_allclose(np.asarray(shift(jnp.asarray(a), di, dj)), np.roll(a, (-di, -dj), (0, 1)), rtol=1e-6)
    nb = np.asarray(neighbours(jnp.asarray(a)))
    assert nb.shape == (5, 4, 8, 3)
    np.testing.assert_allclose(nb[2, 1, 4], a[3, 1], rtol=1e-6)  # OFFSETS[4] = (1, 0)


def test_scatter_is_transpose_of_neighbours():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(5, 4, 2))
    b = rng.normal(size=(5, 4, 8, 2))
    lhs = np.sum(np.asarray(neighbours(jnp.asarray(a))) * b)
    rhs = np.sum(a * np.asarray(scatter_neighbours(jnp.asarray(b))))
    np.testing.assert_allclose(lhs, rhs, rtol=1e-5)


def test_neighbour_weights_borders():
    w = neighbour_weights(4, 3, periodic_s=False)
    assert w[0, 0].sum() == 3  # corner
    assert w[1, 0].sum() == 5  # edge
    assert w[1, 1].sum() == 8
    wp = neighbour_weights(4, 3, periodic_s=True)
    assert wp[0, 0].sum() == 5 and wp[0, 1].sum() == 8


def test_fold_detection_and_seam():
    st = parameter_grid(6, 4, periodic_s=True)
    assert bool(grid_ok(st, True, 0.0))
    areas = np.asarray(cell_areas(st, True))
    assert areas.shape == (6, 3, 4) and np.all(areas > 0)  # the seam cell is unwrapped
    folded = st.at[2, 1, 0].set(st[4, 1, 0])  # a point pushed past its neighbour
    assert not bool(grid_ok(folded, True, 0.0))
    outside = st.at[2, 1, 1].set(1.2)
    assert not bool(grid_ok(outside, True, 0.0))


def test_bilinear_periodic_and_prolongation_exact_for_linear_displacement():
    st_c = parameter_grid(8, 5, periodic_s=True)
    st_f = parameter_grid(16, 9, periodic_s=True)

    # bilinear across the seam: values periodic in s
    v = jnp.sin(2 * jnp.pi * st_c[..., 0])
    q = jnp.array([[0.99, 0.3], [-0.01, 0.3]])
    out = np.asarray(bilinear(v, q, True))
    np.testing.assert_allclose(out[0], out[1], atol=1e-6)
    # a displacement linear in t is reproduced exactly at grid lines of t
    phi_c = st_c + jnp.stack([0.01 * st_c[..., 1], jnp.zeros_like(st_c[..., 1])], -1)
    phi_f = prolongate(phi_c, st_c, st_f, True)
    np.testing.assert_allclose(np.asarray(phi_f - st_f)[..., 0], 0.01 * np.asarray(st_f[..., 1]), atol=1e-6)
