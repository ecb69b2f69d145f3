"""The smooth surface on the sphere from samples (one bicubic patch per cube face)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxstrain import shapes
from jaxstrain._surfaces._sphere_gridsurface import GHOST, SphereGridSurface, patch_points
from tests.sphere_fixtures import random_directions


@pytest.fixture(scope="module")
def ellipsoid():
    exact = shapes.ellipsoid(1.0, 2.0, 3.0, domain="sphere")
    return exact, SphereGridSurface.from_surface(exact, 24)


def test_reproduces_a_smooth_surface_and_its_jacobian(ellipsoid):
    exact, grid = ellipsoid
    P = jnp.asarray(random_directions(2000, seed=7), jnp.float32)
    P = jnp.concatenate([P, jnp.asarray([[1.0, 1.0, 1.0]]) / np.sqrt(3.0)])  # a cube corner
    p, J = grid.point_and_jacobian(P)
    pe, Je = exact.point_and_jacobian(P)
    # measured (m = 24): position 2.9e-6, Jacobian 1.5e-4 (axes 1-3); O(h^4), O(h^3)
    assert np.abs(np.asarray(p - pe)).max() < 2e-4
    assert np.abs(np.asarray(J - Je)).max() < 5e-3
    # the samples are interpolated
    S = jnp.asarray(patch_points(24).reshape(-1, 3), jnp.float32)
    assert np.abs(np.asarray(grid(S) - exact(S))).max() < 1e-5


def test_float64():
    """Under `jax_enable_x64` (`--float64`): the cube face index is int64 there, the cells int32
    (a mixed-dtype `dynamic_slice` failed); float64 interpolation is as close as float32's."""
    import jax

    with jax.enable_x64(True):
        exact = shapes.ellipsoid(1.0, 2.0, 3.0, domain="sphere")
        grid = SphereGridSurface.from_surface(exact, 24)
        P = jnp.asarray(random_directions(500, seed=3), jnp.float64)
        p, J = grid.point_and_jacobian(P)
        pe, Je = exact.point_and_jacobian(P)
        assert p.dtype == jnp.float64 and J.dtype == jnp.float64
        assert np.abs(np.asarray(p - pe)).max() < 2e-4
        assert np.abs(np.asarray(J - Je)).max() < 5e-3


def test_is_nearly_continuous_across_cube_edges(ellipsoid):
    _, grid = ellipsoid
    # points just either side of the edge between the +x and +z faces
    t = np.linspace(-0.9, 0.9, 50)
    a = np.stack([np.ones_like(t), t, np.full_like(t, 1 - 1e-4)], 1)
    b = np.stack([np.ones_like(t), t, np.full_like(t, 1 + 1e-4)], 1)
    a, b = (jnp.asarray(x / np.linalg.norm(x, axis=1, keepdims=True), jnp.float32) for x in (a, b))
    assert np.abs(np.asarray(grid(a) - grid(b))).max() < 1e-3  # measured 2.3e-4


def test_bad_input():
    with pytest.raises(ValueError, match=r"\(6, m, m, 3\)"):
        SphereGridSurface(np.zeros((6, 2 * GHOST + 2, 2 * GHOST + 2, 3)))
    with pytest.raises(ValueError, match="sphere domain"):
        SphereGridSurface.from_surface(shapes.sphere(), 16)
