"""`solver="gradient"` on the sphere: one Gauss–Newton step is the linear solver's global step,
the exact map is a fixed point, and the reparameterised star relaxes back to the truth as with
the linear solver."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

import jaxstrain as js
from jaxstrain._pairing._sphere_api import _constraints
from jaxstrain._relax._gradient import GradientOptions, gradient_global_step
from jaxstrain._relax._sphere_grid import sphere_grid
from jaxstrain._relax._steps import RelaxConfig, geometry, global_step, local_step
from jaxstrain._surfaces._surface import reparameterize
from tests.relax.test_sphere_relax import STAR, _twist, _twist_inverse


def test_one_gauss_newton_step_is_the_linear_global_step():
    """Both solve `(A^T A + mu Jg^T Jg) d = -A^T r0` with the rotations held: equal to the
    solvers' tolerances (measured: 8e-6 of the step's size at n = 8, float32)."""
    dfm = reparameterize(STAR, _twist)
    dtype = jnp.result_type(float)
    g = sphere_grid(8, dtype)
    geo = geometry(STAR, g)
    cons = _constraints(g.size, np.asarray(g.x), None, None, dtype)
    y = jnp.zeros((g.size, 2), dtype)
    loc = local_step(geo, dfm, y)
    config = RelaxConfig(cg_rtol=1e-7, cg_max_steps=2000, hold_rotation=True)
    d_lin, _ = global_step(geo, loc, y, cons, jnp.zeros((0, 3), dtype), config)
    opts = dataclasses.replace(GradientOptions(), gauss_newton_steps=1, lsmr_rtol=1e-7, lsmr_atol=1e-7)
    d_gn, _ = gradient_global_step(geo, dfm, loc, cons, jnp.zeros((0, 3), dtype), y, config, opts)
    scale = float(jnp.abs(d_lin).max())
    assert scale > 1e-3  # a real step
    assert float(jnp.abs(d_gn - d_lin).max()) < 2e-3 * scale


def test_gradient_solver_on_the_sphere():
    """Measured (float32, n = 12): the twisted star back to the truth within 3.3e-5 in 53
    iterations, 2.6 s warm (the linear solver: 6.7e-6, 68 iterations, 0.47 s)."""
    # the exact map: a fixed point
    res = js.relax(STAR, STAR, grid=8, solver="gradient")
    assert res.converged and np.abs(np.asarray(res.phi - res.st)).max() < 1e-6
    # the star through a twist and a tilt: back to the truth, as the linear solver does
    dfm = reparameterize(STAR, _twist)
    res = js.relax(STAR, dfm, grid=12, solver="gradient")
    truth = jax.vmap(_twist_inverse)(res.st)
    err = np.linalg.norm(np.asarray(STAR(res.phi) - STAR(truth)), axis=1)
    assert res.converged and err.max() < 1e-3
