"""`relax(..., solver="gradient")` on the sphere: the global step as an optimistix
least-squares solve, as on the square (`_gradient`).

At an outer iterate `y_k` (chart coordinates, `phi = normalize(x + B y)`) the local step and
filter freeze the targets `T_u` and the deformed frames; the solver minimises over the chart
displacement `d`

    L_k(d) = 1/2 sum_{u,k} w_uk |B~_u^T (g(phi_v) - g(phi_u)) - T_u x_uk|^2   (edge rows)
           + 1/2 sum_feat weight |g(phi_u) - g(target)|^2                   (feature rows)
           + 1/2 mu |g(phi) - g(phi_k)|^2                                     (step damping)

nonlinear in `d` through the deformed surface and the chart's normalisation (the linear solver
uses their linearisation). `d = P(S z)`: `P` the projector that holds the fixed unknowns and,
with `keep_rotation`, the 3 rotations of the sphere (`rotation_projector`), `S` a Jacobi column
scaling for LSMR. One Gauss–Newton step from `d = 0` solves the linear solver's normal equations
(the same `mu`, rows and held directions), so the two solvers share their fixed points; the
outer iteration (Anderson, fold check on the dual cells, stopping rules) is the same.
"""

from __future__ import annotations

import jax.numpy as jnp
import lineax as lx
import optimistix as optx
from jax import lax

from ._gradient import GradientOptions
from ._sphere_grid import rotation_projector, to_sphere
from ._sphere_steps import normal_stencil, row_coefficients, rows_from_points
from ._steps import tikhonov_mu


def sphere_gradient_step(geo, deformed, loc, y_k, cons, feat_points, config, options: GradientOptions | None = None):
    """Minimise the frozen-target problem at `y_k` (N, 2) with optimistix Gauss–Newton + LSMR.

    **Returns:** `(d, steps)`: the chart displacement `d` (N, 2) and the Gauss–Newton steps taken.
    """
    options = GradientOptions() if options is None else options
    g = geo.grid
    a, b = row_coefficients(geo, loc.Jg, loc.Bdef)
    mu = tikhonov_mu(a, b, loc.Jg, config.tikhonov)
    N = normal_stencil(a, b, loc.Jg, cons, mu, g)
    diag = jnp.stack([N[:, 0, 0, 0], N[:, 0, 1, 1]], axis=-1)
    S = jnp.where(diag > 0, lax.rsqrt(jnp.where(diag > 0, diag, 1.0)), 1.0)
    project = rotation_projector(y_k, cons.mask, g) if config.keep_rotation else (lambda d: cons.mask * d)

    def to_d(z):
        return project(S * z)

    def residual(z, args):
        del args
        Q = deformed(to_sphere(y_k + to_d(z), g))
        rows, feat = rows_from_points(Q, geo, loc.Bdef, loc.T, cons, feat_points)
        return rows, feat, jnp.sqrt(mu) * (Q - loc.Q)

    solver = optx.GaussNewton(
        rtol=options.rtol,
        atol=options.atol,
        linear_solver=lx.LSMR(rtol=options.lsmr_rtol, atol=options.lsmr_atol, max_steps=options.lsmr_max_steps),
    )
    # optimistix accepts the step of iteration k at iteration k + 1: n steps need max_steps n + 1
    sol = optx.least_squares(
        residual, solver, jnp.zeros_like(y_k), max_steps=options.gauss_newton_steps + 1, throw=False
    )
    d = to_d(sol.value)
    return jnp.where(jnp.isfinite(d), d, 0.0), sol.stats["num_steps"]
