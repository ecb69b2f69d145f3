"""Step control (`_core._safe_step`): the step is shortened only where it would fold a cell,
on the square/strip grid and on the cubed sphere alike."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxstrain import parameter_grid
from jaxstrain._relax._core import _safe_step
from jaxstrain._relax._grid import folded_points, grid_ok
from jaxstrain._relax._sphere_grid import (
    dual_dets,
    sphere_folded_points,
    sphere_grid,
    sphere_grid_ok,
    to_sphere,
)


def _square_case(periodic):
    st = parameter_grid(12, 8, periodic_s=periodic)
    d = np.zeros(st.shape)
    d[..., 0] = 0.2 / 12  # a fifth of a cell everywhere: fold-free on its own
    bad = (5, 3)
    d[bad] = [0.0, 0.5]  # one point asks for four cells up: it folds the cells above it
    return st, jnp.asarray(d, st.dtype), bad


@pytest.mark.parametrize("periodic", [True, False])
def test_square_step_is_shortened_only_near_the_fold(periodic):
    st, d, bad = _square_case(periodic)
    floor = 1e-3 * 0.5 / (12 * 7)
    if not periodic:  # keep the open grid's columns s = 0, 1 in D
        d = d.at[0, :, 0].set(0.0).at[-1, :, 0].set(0.0)
    assert not bool(grid_ok(st + d, periodic, floor))  # the full step folds
    phi, _, ok = _safe_step(st, d, 12, lambda p: folded_points(p, periodic, floor))
    assert bool(ok) and bool(grid_ok(phi, periodic, floor))
    moved = np.asarray(phi - st)
    # points two cells or more from the folding point take their whole step
    far = np.ones(st.shape[:2], bool)
    far[bad[0] - 2 : bad[0] + 3, bad[1] - 2 : bad[1] + 3] = False
    np.testing.assert_allclose(moved[far], np.asarray(d)[far], atol=1e-7)
    # the folding point took a shortened step, not none
    assert 0.0 < moved[bad][1] < 0.5 * float(d[bad][1])


def test_folded_points_marks_the_corners_of_an_inverted_cell():
    st = np.asarray(parameter_grid(6, 5, periodic_s=True))
    phi = st.copy()
    phi[2, 2, 1] = st[2, 3, 1] + 0.1  # above its upper neighbour: its cells invert
    bad = np.asarray(folded_points(jnp.asarray(phi), True, 0.0))
    assert bad[2, 2] and bad[2, 3] and bad[1, 2] and bad[3, 3]
    assert not bad[4, 0] and not bad[0, 4]
    assert not bool(grid_ok(jnp.asarray(phi), True, 0.0))


def test_sphere_step_is_shortened_only_near_the_fold():
    g = sphere_grid(6)
    y0 = jnp.zeros((g.x.shape[0], 2), g.x.dtype)
    rng = np.random.default_rng(0)
    d = np.asarray(0.02 * rng.normal(size=y0.shape))  # small, fold-free
    bad = 40
    d[bad] = [1.0, 0.0]  # far past its neighbours
    d = jnp.asarray(d, y0.dtype)
    floor = 1e-3 * float(jnp.min(dual_dets(to_sphere(y0, g), g)))
    assert not bool(sphere_grid_ok(y0 + d, g, floor))
    phi, _, ok = _safe_step(y0, d, 12, lambda y: sphere_folded_points(y, g, floor))
    assert bool(ok) and bool(sphere_grid_ok(phi, g, floor))
    moved = np.asarray(phi - y0)
    full = np.all(np.isclose(moved, np.asarray(d), atol=1e-7), axis=1)
    assert full.mean() > 0.9  # most of the grid took its whole step
    assert not full[bad] and np.linalg.norm(moved[bad]) > 0
