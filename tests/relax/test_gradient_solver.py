"""relax(..., solver="gradient"): optimistix Gauss–Newton on the frozen-target least squares,
checked against the linear solver (one step: equal to the sparse solve; converged: same map)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain import parameter_grid, shapes
from jaxstrain._relax._core import RelaxConfig, geometry, global_step, local_step
from jaxstrain._relax._gradient import GradientOptions, gradient_global_step
from jaxstrain._relax._grid import SquareGrid
from jaxstrain._relax._setup import make_constraints
from jaxstrain._relax._steps import _row_coefficients, dense_global_step, tikhonov_mu

REFERENCE = shapes.cylinder(1.0, 2.0)
# stretched 1.2 radially, 0.9 axially, seen through a skew that vanishes on both rings
DEFORMED = shapes.skewed(shapes.cylinder(1.2, 1.8))
TIGHT = GradientOptions(gauss_newton_steps=1, lsmr_rtol=1e-12, lsmr_atol=1e-12, lsmr_max_steps=10000)



@pytest.mark.slow  # 25-80 s on 2 shared cores (durations of a full run)
@pytest.mark.parametrize(
    ("boundary", "pins"), [("fixed", None), ("slide", None), ("slide-free", [[0.0, 0.5]])]
)
def test_one_gauss_newton_step_is_the_linear_global_step(boundary, pins):
    with jax.enable_x64(True):
        ns, nt = 12, 9
        config = RelaxConfig(
            cg_rtol=1e-13, cg_max_steps=5000, tikhonov=1e-3, hold_rotation=boundary == "slide"
        )
        st = parameter_grid(ns, nt, True)
        cons = make_constraints(ns, nt, True, boundary, None if pins is None else np.array(pins))
        geo = geometry(REFERENCE, SquareGrid(ns, nt, True))
        feat_points = DEFORMED(DEFORMED.wrap(cons.feat_st))
        loc = local_step(geo, DEFORMED, st)
        d_linear, _ = global_step(geo, loc, st, cons, feat_points, config)
        d_gn, _ = gradient_global_step(geo, DEFORMED, loc, cons, feat_points, st, config, TIGHT)
        scale = float(jnp.max(jnp.abs(d_linear)))
        assert scale > 1e-3  # a real step (the skew is being undone)
        np.testing.assert_allclose(d_gn, d_linear, atol=1e-9 * scale)
        if boundary != "slide":  # the dense reference has no ring projector
            a, b = _row_coefficients(geo, loc.Jg, loc.Bdef)
            mu = tikhonov_mu(a, b, loc.Jg, config.tikhonov)
            d_dense = dense_global_step(geo, loc, cons, feat_points, mu)
            np.testing.assert_allclose(d_gn, d_dense, atol=1e-9 * scale)
        # held unknowns do not move
        assert np.all(np.asarray(d_gn)[np.asarray(cons.mask) == 0] == 0)


def _agree(boundary, pins):
    with jax.enable_x64(True):
        kw = dict(grid=(16, 11), boundary=boundary, pins=pins, tol=(1e-7, 1e-12))
        lin = js.relax(REFERENCE, DEFORMED, solver="linear", **kw)
        grad = js.relax(REFERENCE, DEFORMED, solver="gradient", **kw)
        assert lin.converged and grad.converged
        err = np.max(np.linalg.norm(np.asarray(lin.def_points - grad.def_points), axis=-1))
        assert err < 1e-3  # radius-1 cylinder
        # and both relaxed: strain uniform near the analytic values (1.2 around, 0.9 along) --
        # without pins only: a pin holds phi = st where the skewed parameterisation is off the
        # uniform correspondence, so the strain around it cannot be uniform (mean E1 0.33 there)
        for res in (lin, grad) if pins is None else ():
            E1 = np.asarray(res.strain_after.E1)[:, 2:-2]
            np.testing.assert_allclose(E1, 0.5 * (1.2**2 - 1), atol=5e-3)
        return grad


def test_converged_map_agrees_with_linear_solver_rings_fixed():
    res = _agree("fixed", None)
    np.testing.assert_allclose(res.phi[:, [0, -1]], res.st[:, [0, -1]], atol=1e-12)


@pytest.mark.slow
def test_converged_map_agrees_with_linear_solver_rings_sliding_and_pin():
    """Since the 3-iteration convergence window the gradient solver with a pin stops by patience
    (result 4) where the linear one converges; it returned its least-variation map, an early
    iterate 8.9e-3 from the linear map. The patience stop at a settled energy returns the
    relaxed map (`_core._stops`)."""
    pin = np.array([[0.25, 0.5]])
    res = _agree("slide", pin)
    np.testing.assert_allclose(res.map(pin), pin, atol=1e-9)
    np.testing.assert_allclose(res.phi[:, [0, -1], 1], res.st[:, [0, -1], 1], atol=1e-12)
