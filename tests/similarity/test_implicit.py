"""relaxed_energy: the similarity differentiated through the relaxation (implicit function theorem).

Analytic references first (uniform stretch of a tube seen through a skewed
parameterisation: the relaxation removes the skew, the energy and its gradient
are closed-form), then agreement with `similarity`, then finite differences for
a shape parameter and for surface samples / mesh vertices (float64), then the
comparison that justifies the implicit derivative over the envelope one, then
bad input. Each jitted function is built once per module (one compilation).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain import shapes
from tests.mesh_fixtures import regular_cylinder, stretch

GRID = (10, 7)
REF = shapes.cylinder(1.0, 2.0)
SKEWED = shapes.skewed(REF)


@pytest.fixture
def x64():
    with jax.enable_x64(True):
        yield


def _uniform(radius, length):
    """Energy and (d/d radius, d/d length) of cylinder(radius, length) against cylinder(1, 2)."""
    a, b = radius, length / 2.0
    e1, e2 = (a * a - 1) / 2, (b * b - 1) / 2
    return e1 * e1 + e2 * e2, np.array([2 * e1 * a, 2 * e2 * b / 2.0])


@functools.cache
def _tube_loss():
    def loss(p):
        return js.relaxed_energy(SKEWED, shapes.cylinder(p[0], p[1]), grid=GRID)

    return jax.jit(jax.value_and_grad(loss))


@functools.cache
def _bent_loss():
    def loss(b):
        return js.relaxed_energy(REF, shapes.bent_cylinder(1.0, 2.0, b), grid=GRID)

    return jax.jit(jax.value_and_grad(loss))


@functools.cache
def _samples_loss():
    def loss(P):
        return js.relaxed_energy(REF, js.GridSurface(P, periodic_s=True), grid=GRID)

    return jax.jit(jax.value_and_grad(loss))


# --- analytic references -------------------------------------------------------------


@pytest.mark.parametrize(
    "radius, length", [(1.0, 2.0), (1.2, 1.8)], ids=["identity", "anisotropic"]
)
def test_uniform_stretch_value_and_gradient_are_analytic(x64, radius, length):
    value, grad = _tube_loss()(jnp.array([radius, length]))
    e, g = _uniform(radius, length)
    # the relaxation stops at tolerance 1e-7 of the energy change
    np.testing.assert_allclose(float(value), e, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(np.asarray(grad), g, rtol=1e-5, atol=1e-6)


def test_tube_gradient_matches_finite_differences(x64):
    """radius and length of `shapes.cylinder(radius, length)` built inside the loss."""
    f = _tube_loss()
    p, h = jnp.array([1.2, 1.8]), 1e-4
    _, grad = f(p)
    fd = [(f(p + h * e)[0] - f(p - h * e)[0]) / (2 * h) for e in jnp.eye(2)]
    np.testing.assert_allclose(np.asarray(grad), np.asarray(fd), rtol=1e-5)


def test_isotropic_strain_gradient_is_finite_and_close(x64):
    """Known limit: at isotropic strain (E1 == E2) the filter's principal values and directions,
    hence the fixed-point map, are not differentiable; with a non-trivial map (the skew) the
    implicit gradient is finite but about 1 % off (measured 0.9 %)."""
    value, grad = _tube_loss()(jnp.array([1.2, 2.4]))
    e, g = _uniform(1.2, 2.4)
    np.testing.assert_allclose(float(value), e, rtol=1e-5)
    assert np.isfinite(np.asarray(grad)).all()
    np.testing.assert_allclose(np.asarray(grad), g, rtol=0.03)


@pytest.mark.slow
def test_float32_gradient_close_to_analytic():
    f = jax.jit(jax.grad(lambda r: js.relaxed_energy(REF, shapes.cylinder(r, 2.0), grid=(8, 6))))
    g = f(jnp.float32(1.2))
    assert g.dtype == jnp.float32
    np.testing.assert_allclose(float(g), _uniform(1.2, 2.0)[1][0], rtol=1e-4)


# --- the value is the similarity -------------------------------------------------------


def test_value_equals_similarity(x64):
    bent = shapes.bent_cylinder(1.0, 2.0, 3.0)
    expected = js.similarity(REF, bent, grid=GRID, tol=(1e-7, 1e-12), max_iterations=200)
    value, _ = _bent_loss()(3.0)  # the same settings (relaxed_energy's defaults)
    assert float(value) > 1e-3
    np.testing.assert_allclose(float(value), float(expected), rtol=1e-12)


# --- finite differences -----------------------------------------------------------------


def test_shape_parameter_gradient_matches_finite_differences(x64):
    """Bend radius of a bent tube: the map moves with the parameter (not a uniform strain)."""
    f = _bent_loss()
    b, h = 3.0, 1e-3
    fd = (f(b + h)[0] - f(b - h)[0]) / (2 * h)
    g = f(b)[1]
    assert abs(float(g)) > 1e-2
    np.testing.assert_allclose(float(g), float(fd), rtol=1e-5)


@pytest.mark.slow
def test_reference_shape_parameter_gradient_matches_finite_differences(x64):
    """The reference side (its frames, edges and area weights) is differentiated too."""
    deformed = shapes.cylinder(1.1, 2.0)
    f = jax.jit(
        jax.value_and_grad(lambda b: js.relaxed_energy(shapes.bent_cylinder(1.0, 2.0, b), deformed, grid=GRID))
    )
    b, h = 3.0, 1e-3
    fd = (f(b + h)[0] - f(b - h)[0]) / (2 * h)
    # measured -0.03953054 vs -0.03953055
    np.testing.assert_allclose(float(f(b)[1]), float(fd), rtol=1e-5)


@pytest.mark.slow
def test_two_levels_value_is_similarity_and_gradient_matches_finite_differences(x64):
    bent = shapes.bent_cylinder(1.0, 2.0, 3.0)
    expected = js.similarity(REF, bent, grid=GRID, levels=2, tol=(1e-7, 1e-12), max_iterations=200)
    f = jax.jit(
        jax.value_and_grad(
            lambda b: js.relaxed_energy(REF, shapes.bent_cylinder(1.0, 2.0, b), grid=GRID, levels=2)
        )
    )
    value, grad = f(3.0)
    np.testing.assert_allclose(float(value), float(expected), rtol=1e-12)
    h = 1e-3
    fd = (f(3.0 + h)[0] - f(3.0 - h)[0]) / (2 * h)
    np.testing.assert_allclose(float(grad), float(fd), rtol=1e-5)


def test_envelope_gradient_is_not_enough(x64):
    """Holding the relaxed map (envelope theorem) misses the map's motion: measurably off,
    while the implicit gradient matches finite differences (previous test)."""
    from jaxstrain import parameter_grid
    from jaxstrain._relax._core import RelaxConfig, run_level
    from jaxstrain._relax._grid import SquareGrid
    from jaxstrain._relax._setup import make_constraints
    from jaxstrain._similarity._implicit import _grid_energy

    config = RelaxConfig(rtol=1e-7, atol=1e-12, tikhonov=1e-3, hold_rotation=True)
    grid = SquareGrid(*GRID, True)
    cons = make_constraints(*GRID, True, "slide")

    def envelope(b):
        deformed = shapes.bent_cylinder(1.0, 2.0, b)
        st = parameter_grid(*GRID, True, dtype=jnp.float64)
        phi, _ = run_level(REF, deformed, st, cons, grid, config)
        return _grid_energy(REF, deformed, jax.lax.stop_gradient(phi), grid)

    g_env = float(jax.jit(jax.grad(envelope))(3.0))
    g_imp = float(_bent_loss()(3.0)[1])
    assert abs(g_env - g_imp) > 0.01 * abs(g_imp), (g_env, g_imp)


@pytest.mark.slow
def test_last_solve_gradient_is_not_enough(x64):
    """Differentiating only the last global step from the relaxed map (targets, frames and the
    Gauss-Newton matrix frozen; what unrolling one iteration gives) is also measurably off."""
    import lineax as lx

    from jaxstrain import parameter_grid
    from jaxstrain._relax._core import RelaxConfig, geometry, local_step, run_level
    from jaxstrain._relax._grid import SquareGrid, ring_projector
    from jaxstrain._relax._setup import make_constraints
    from jaxstrain._relax._steps import _row_coefficients, normal_stencil, tikhonov_mu
    from jaxstrain._similarity._implicit import _grid_energy, fixed_point_residual

    config = RelaxConfig(rtol=1e-7, atol=1e-12, tikhonov=1e-3, hold_rotation=True)
    grid = SquareGrid(*GRID, True)
    cons = make_constraints(*GRID, True, "slide")
    st = parameter_grid(*GRID, True, dtype=jnp.float64)
    project = ring_projector(cons.mask)

    def last_solve(b):
        deformed = shapes.bent_cylinder(1.0, 2.0, b)
        phi = jax.lax.stop_gradient(run_level(REF, deformed, st, cons, grid, config)[0])
        loc = jax.lax.stop_gradient(local_step(geometry(REF, grid), deformed, phi))
        a, c = _row_coefficients(geometry(REF, grid), loc.Jg, loc.Bdef)
        N = normal_stencil(grid, a, c, loc.Jg, cons, tikhonov_mu(a, c, loc.Jg, config.tikhonov))
        op = lx.FunctionLinearOperator(
            lambda x: project(grid.stencil_apply(N, project(x))) + x - project(x),
            jax.ShapeDtypeStruct(st.shape, st.dtype),
            tags=lx.positive_semidefinite_tag,
        )
        rhs = -fixed_point_residual(phi, REF, deformed, cons, grid, config)
        step = lx.linear_solve(op, rhs, lx.CG(rtol=1e-12, atol=1e-12, max_steps=2000)).value
        return _grid_energy(REF, deformed, phi + project(step), grid)

    g_last = float(jax.jit(jax.grad(last_solve))(3.0))
    g_imp = float(_bent_loss()(3.0)[1])
    # measured: -0.02861 vs -0.02947 (2.9 %)
    assert abs(g_last - g_imp) > 0.01 * abs(g_imp), (g_last, g_imp)


def _directional_check(value_and_grad, x, seed, h=1e-4, rtol=2e-4):
    _, grad = value_and_grad(x)
    d = jnp.asarray(np.random.default_rng(seed).normal(size=x.shape))
    fd = (value_and_grad(x + h * d)[0] - value_and_grad(x - h * d)[0]) / (2 * h)
    dg = jnp.sum(grad * d)
    assert np.isfinite(np.asarray(grad)).all()
    assert abs(float(dg)) > 1e-3
    np.testing.assert_allclose(float(dg), float(fd), rtol=rtol)


@pytest.mark.slow  # 25-80 s on 2 shared cores (durations of a full run)
def test_grid_surface_points_gradient_matches_finite_differences(x64):
    points = js.GridSurface.from_surface(shapes.bent_cylinder(1.0, 2.0, 3.0), (12, 8)).points
    _directional_check(_samples_loss(), points, seed=0)


@pytest.mark.slow
def test_mesh_vertices_gradient_matches_finite_differences(x64):
    V, F, uv = regular_cylinder(16, 7)
    mesh = js.MeshSurface(stretch(V, 1.2, 0.9), F, uv=uv, periodic_s=True)

    def fn(V):
        return js.relaxed_energy(REF, mesh.with_vertices(V), grid=GRID, mesh_grid=(16, 7))

    _directional_check(jax.jit(jax.value_and_grad(fn)), mesh.V, seed=1)


def test_gradient_at_identity_is_small_for_samples(x64):
    """Samples of the reference itself: zero strain up to the spline's interpolation error."""
    points = js.GridSurface.from_surface(REF, (12, 8)).points
    value, grad = _samples_loss()(points)
    # measured 4e-8 and 9e-6
    assert float(value) < 1e-6
    assert np.isfinite(np.asarray(grad)).all()
    assert float(jnp.abs(grad).max()) < 1e-3


# --- outcomes and bad input ---------------------------------------------------------------


def test_non_convergence_raises():
    with pytest.raises(Exception, match="did not converge"):
        js.relaxed_energy(REF, shapes.bent_cylinder(1.0, 2.0, 3.0), grid=(8, 6), max_iterations=1)


@pytest.mark.slow
def test_non_convergence_with_throw_false_returns_the_value():
    bent = shapes.bent_cylinder(1.0, 2.0, 3.0)
    value = js.relaxed_energy(REF, bent, grid=(8, 6), max_iterations=1, throw=False)
    assert np.isfinite(float(value)) and float(value) > 0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(reference=np.zeros((4, 3))), "reference must be an AbstractSurface"),
        (dict(deformed=shapes.plane_patch()), "periodic_s"),
        (dict(grid=(2, 5)), "grid"),
        (dict(grid=(3, 5)), "ns must be >= 4"),
        (dict(boundary="free"), "boundary"),
        (dict(tol=-1.0), "tol"),
        (dict(max_iterations=0), "max_iterations"),
        (dict(levels=0), "levels"),
        (dict(levels=4), "levels"),
        (dict(memory=-1), "memory"),
        (dict(tikhonov=float("nan")), "tikhonov"),
        (dict(gmres_rtol=0.0), "gmres_rtol"),
        (dict(gmres_max_steps=0), "gmres_max_steps"),
        (dict(pins=[[0.5, 2.0]]), "pins"),
        (dict(mesh_grid=(1, 1)), "mesh_grid"),
    ],
)
@pytest.mark.bad_shapes
def test_bad_input(kwargs, match):
    args = dict(reference=REF, deformed=shapes.cylinder(1.1, 2.0), grid=GRID)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        js.relaxed_energy(**args)


def test_traced_mesh_needs_mesh_grid():
    V, F, uv = regular_cylinder(12, 5)
    mesh = js.MeshSurface(V, F, uv=uv, periodic_s=True)
    with pytest.raises(ValueError, match="mesh_grid"):
        jax.grad(lambda V: js.relaxed_energy(REF, mesh.with_vertices(V), grid=GRID))(mesh.V)
