"""GridSurface: bicubic spline surfaces from samples on a parameter grid."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain
from jaxstrain import GridSurface, shapes
from jaxstrain._surfaces._gridsurface import grid_st
from tests.conftest import tol


def _random_st(n, seed=0):
    return jnp.asarray(np.random.default_rng(seed).uniform(0.0, 1.0, (n, 2)))


def _orders(errors):
    return [float(np.log2(a / b)) for a, b in zip(errors[:-1], errors[1:], strict=True)]


# --- analytic references -------------------------------------------------------------


def test_grid_convention():
    st = grid_st((4, 3), periodic_s=True)
    np.testing.assert_allclose(st[:, 0, 0], [0.0, 0.25, 0.5, 0.75])
    np.testing.assert_allclose(st[0, :, 1], [0.0, 0.5, 1.0])
    st = grid_st((5, 3), periodic_s=False)
    np.testing.assert_allclose(st[:, 0, 0], [0.0, 0.25, 0.5, 0.75, 1.0])


@pytest.mark.parametrize("periodic", [True, False])
def test_interpolates_samples(precision, periodic):
    pts = np.random.default_rng(1).normal(size=(7, 5, 3))
    g = GridSurface(pts, periodic_s=periodic)
    np.testing.assert_allclose(g(jnp.asarray(g.grid())), pts, atol=tol(precision, 1e-5, 1e-12))


def test_reproduces_cubic_exactly():
    # not-a-knot splines reproduce cubics: a cubic patch is recovered to rounding error
    def fn(st):
        s, t = st[0], st[1]
        return jnp.stack([s**3 - s * t, t**3 + 2 * s**2 * t, s * t**2 - t])

    with jax.enable_x64(True):
        surf = jaxstrain.ParametricSurface(fn)
        g = GridSurface.from_surface(surf, (6, 5))
        st = _random_st(200)
        np.testing.assert_allclose(g(st), surf(st), atol=1e-12)
        np.testing.assert_allclose(g.jacobian(st), surf.jacobian(st), atol=1e-11)


# --- convergence orders ----------------------------------------------------------------


@pytest.mark.parametrize(
    "surface",
    [shapes.cylinder(1.0, 2.0), shapes.sphere_patch(1.0, 0.5)],
    ids=["cylinder", "sphere_patch"],
)
def test_convergence_order(surface):
    with jax.enable_x64(True):
        st = _random_st(400)
        ep, ej = [], []
        for m in (8, 16, 32):
            p, j = GridSurface.from_surface(surface, (m, m)).point_and_jacobian(st)
            ep.append(float(jnp.max(jnp.abs(p - surface(st)))))
            ej.append(float(jnp.max(jnp.abs(j - surface.jacobian(st)))))
    # measured: positions ~4.0-4.6, Jacobians ~3.0-3.7
    assert min(_orders(ep)) > 3.7, ep
    assert min(_orders(ej)) > 2.8, ej
    assert ep[-1] < 1e-4 and ej[-1] < 3e-3


def test_strain_matches_analytic_of_original():
    ref, deformed = shapes.cylinder(1.0, 2.0), shapes.bent_twisted_cylinder(1.0, 2.0)
    with jax.enable_x64(True):
        st = _random_st(300, seed=3)
        exact = jaxstrain.strain(ref, deformed, st, method="analytic")
        errors = []
        for m in (8, 16, 32):
            a, b = GridSurface.from_surface(ref, (m, m)), GridSurface.from_surface(deformed, (m, m))
            s = jaxstrain.strain(a, b, st, method="analytic")
            errors.append(float(jnp.max(jnp.abs(jnp.stack([s.E1 - exact.E1, s.E2 - exact.E2])))))
        largest = float(jnp.max(jnp.abs(exact.E1)))
    assert min(_orders(errors)) > 2.7, errors
    assert errors[-1] < 1e-3
    assert largest > 0.05  # the test has something to measure


# --- invariants ------------------------------------------------------------------------


def test_periodic_seam_continuity():
    g = GridSurface.from_surface(shapes.twisted_cylinder(1.0, 2.0, 0.7), (12, 9))
    t = jnp.linspace(0.0, 1.0, 7)
    with jax.enable_x64(True):
        g = GridSurface(np.asarray(g.points, dtype=np.float64), periodic_s=True)
        jumps_p, jumps_j = [], []
        for eps in (1e-2, 1e-3, 1e-4):
            left = jnp.stack([jnp.full_like(t, 1.0 - eps), t], -1)
            right = jnp.stack([jnp.full_like(t, eps), t], -1)
            jumps_p.append(float(jnp.max(jnp.abs(g(left) - g(right)))))
            jumps_j.append(float(jnp.max(jnp.abs(g.jacobian(left) - g.jacobian(right)))))
        one = jnp.stack([jnp.ones_like(t), t], -1)
        zero = jnp.stack([jnp.zeros_like(t), t], -1)
        np.testing.assert_allclose(g(one), g(zero), atol=1e-12)
        np.testing.assert_allclose(g.jacobian(one), g.jacobian(zero), atol=1e-10)
    # continuity: jumps across the seam shrink like eps (a kink would leave a floor)
    assert min(_orders(jumps_p)) / np.log2(10) > 0.95, jumps_p
    assert min(_orders(jumps_j)) / np.log2(10) > 0.95, jumps_j


def test_jacobian_is_derivative_of_point():
    g = GridSurface(np.random.default_rng(2).normal(size=(6, 7, 3)), periodic_s=True)
    st = _random_st(20, seed=4)
    auto = jax.vmap(jax.jacfwd(g._point))(st)
    np.testing.assert_allclose(g.jacobian(st), auto, rtol=1e-5, atol=1e-5)


def test_linear_in_points_and_differentiable():
    rng = np.random.default_rng(5)
    p, q = rng.normal(size=(2, 8, 6, 3))
    st = _random_st(30, seed=6)

    def f(points):
        return GridSurface(points, periodic_s=True)(st)

    np.testing.assert_allclose(f(2.0 * p - 3.0 * q), 2.0 * f(p) - 3.0 * f(q), atol=1e-4)
    _, tangent = jax.jvp(f, (jnp.asarray(p),), (jnp.asarray(q),))
    np.testing.assert_allclose(tangent, f(q), atol=1e-5)
    grad = jax.grad(lambda pts: jnp.sum(f(pts) ** 2))(jnp.asarray(p))
    assert grad.shape == p.shape and bool(jnp.all(jnp.isfinite(grad)))


def test_vmap_over_stack():
    radii = (1.0, 1.5, 2.0)
    surfaces = [GridSurface.from_surface(shapes.cylinder(r, 2.0), (12, 9)) for r in radii]
    stack = jax.tree.map(lambda *p: jnp.stack(p), *surfaces)
    assert stack.points.shape == (3, 12, 9, 3)
    st = jnp.asarray(grid_st((16, 11), True))
    points = jax.jit(jax.vmap(lambda g: g(st)))(stack)
    jac = jax.vmap(lambda g: g.jacobian(st))(stack)
    for k, g in enumerate(surfaces):
        np.testing.assert_allclose(points[k], g(st), atol=1e-6)
        np.testing.assert_allclose(jac[k], g.jacobian(st), atol=1e-5)


def test_from_surface_keeps_periodicity_and_shape():
    g = GridSurface.from_surface(shapes.sphere_patch(), (5, 4))
    assert not g.periodic_s and g.shape == (5, 4)
    g = GridSurface.from_surface(shapes.cylinder(), (6, 4))
    assert g.periodic_s and g.shape == (6, 4)
    np.testing.assert_allclose(
        g.points, shapes.cylinder()(jnp.asarray(grid_st((6, 4), True))), atol=1e-6
    )


# --- bad input -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "points, periodic, match",
    [
        (np.zeros((4, 4)), False, "shape"),
        (np.zeros((4, 4, 2)), False, "shape"),
        (np.zeros((2, 4, 3)), True, "at least"),
        (np.zeros((4, 1, 3)), False, "at least"),
        (np.full((4, 4, 3), np.nan), False, "NaN"),
        (np.full((4, 4, 3), "a"), False, "numeric"),
    ],
)
@pytest.mark.bad_shapes
def test_bad_points(points, periodic, match):
    with pytest.raises(ValueError, match=match):
        GridSurface(points, periodic_s=periodic)


@pytest.mark.bad_shapes
def test_bad_from_surface():
    with pytest.raises(ValueError, match="surface"):
        GridSurface.from_surface(np.zeros((3, 3, 3)), (4, 4))
    with pytest.raises(ValueError, match="shape"):
        GridSurface.from_surface(shapes.cylinder(), (4,))
    with pytest.raises(ValueError, match="at least"):
        GridSurface.from_surface(shapes.cylinder(), (2, 5))
