"""`relax(..., solver="gradient")`: the relaxation's global step as an optimistix least-squares solve.

**The objective.** At an outer iterate `phi_k` the local step and filter freeze
the targets (`T_u = R_u <U>_u`, the deformed frames `B~_u`, from
`relax._steps.local_step`). The gradient solver then minimises, over the free
parameter displacements `d` (`phi = phi_k + d`),

    L_k(d) = 1/2 sum_{u,k} w_uk |B~_u^T (g(phi_v) - g(phi_u)) - T_u x_uk|^2      (edge rows)
           + 1/2 sum_feat weight |g(phi_u) - g(st_target)|^2                    (feature rows)
           + 1/2 mu |g(phi) - g(phi_k)|^2                                         (step damping)

nonlinear in `phi` through the deformed surface `g` (the linear solver uses its
linearisation `g(phi_k + d) ~ g(phi_k) + Jg d`). The rows are
`relax._steps.rows_from_points`; `mu` is the linear solver's Tikhonov weight
(`relax._steps.tikhonov_mu`). The constraints are a parameterisation, not a
penalty: `d = P(mask * S y)` with `mask` zero on held unknowns (fixed boundary,
sliding boundary normal components, pins), `P` the grid's neutral projector where the rotation is
held (on the strip each boundary ring keeps its mean rotation, on the sphere its 3 rotations),
written once for every domain, and `S` a
Jacobi column scaling `1/sqrt(diag(A^T A))` that only speeds up LSMR (Gauss–Newton
is invariant under it). `optx.least_squares` with `optx.GaussNewton` and a
matrix-free `lx.LSMR` inner solve (the Jacobian is applied by `jax.linearize` /
its transpose, never formed) minimises `L_k`.

**Relation to the linear solver.** One Gauss–Newton step of `L_k` from `d = 0`
solves the normal equations `(A^T A + mu Jg^T Jg) d = -A^T r0` in the free
subspace: exactly the linear solver's global step (`relax._steps.global_step`),
same state, same targets (tested to solver tolerance). More Gauss–Newton steps
minimise `L_k` itself. A fixed point of the linear solver (`d(phi*) = 0`) is a
point where `grad L_k = -A^T r0 = 0` with the targets of `phi*`, i.e. `phi*` is
stationary for its own frozen-target problem, so the outer iteration of this
solver stops at the same points; the damping term vanishes there. The outer
iteration (Anderson acceleration, fold-over step halving, energy tolerance) is
the linear solver's, so converged maps agree to the convergence tolerance.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import lineax as lx
import optimistix as optx
from jax import lax

from ._steps import (
    Constraints,
    Geometry,
    Local,
    RelaxConfig,
    _row_coefficients,
    constraint_projector,
    normal_stencil,
    rows_from_points,
    tikhonov_mu,
)


@dataclasses.dataclass(frozen=True)
class GradientOptions:
    """Static settings of the optimistix inner solve (hashable)."""

    gauss_newton_steps: int = 3  # Gauss–Newton steps per outer iteration (>= 1)
    rtol: float = 1e-8  # Gauss–Newton tolerance on the step / loss
    atol: float = 1e-10
    lsmr_rtol: float = 1e-6
    lsmr_atol: float = 1e-6
    lsmr_max_steps: int = 2000


def _column_scale(geo: Geometry, loc: Local, cons: Constraints, mu):
    """`1/sqrt(diag(A^T A + mu Jg^T Jg))` per unknown (..., 2): Jacobi scaling for LSMR."""
    a, b = _row_coefficients(geo, loc.Jg, loc.Bdef)
    N = normal_stencil(geo.grid, a, b, loc.Jg, cons, mu)
    diag = jnp.stack([N[..., 0, 0, 0], N[..., 0, 1, 1]], axis=-1)
    return jnp.where(diag > 0, lax.rsqrt(jnp.where(diag > 0, diag, 1.0)), 1.0)


def frozen_target_problem(geo: Geometry, deformed, loc: Local, cons: Constraints, feat_points, phi_k, config: RelaxConfig):
    """The frozen-target least-squares problem at `phi_k` as `(residual, to_phi, mu)`.

    `residual(y, None)` is the pytree of rows of `L_k` (see the module docstring)
    for the scaled free unknowns `y` (the grid's unknowns' shape); `to_phi(y)` the parameters
    `phi_k + P(mask * S y)`.
    """
    a, b = _row_coefficients(geo, loc.Jg, loc.Bdef)
    mu = tikhonov_mu(a, b, loc.Jg, config.tikhonov)
    S = _column_scale(geo, loc, cons, mu)
    project = constraint_projector(geo.grid, phi_k, cons, config) or (lambda d: cons.mask * d)
    Q_k = loc.Q

    def to_phi(y):
        return phi_k + project(S * y)

    def residual(y, args):
        del args
        Q = geo.grid.points(deformed, to_phi(y))
        rows, feat = rows_from_points(Q, geo, loc.Bdef, loc.T, cons, feat_points)
        return rows, feat, jnp.sqrt(mu) * (Q - Q_k)

    return residual, to_phi, mu


def gradient_global_step(
    geo, deformed, loc, cons, feat_points, phi_k, config: RelaxConfig, options: GradientOptions | None = None
):
    """Minimise the frozen-target problem at `phi_k` with optimistix Gauss–Newton + LSMR.

    `options.gauss_newton_steps = 1` is exactly one Gauss–Newton step from `phi_k`:
    the linear solver's global step. **Returns:** `(d, steps)`, `d = phi - phi_k` (non-finite
    entries zeroed: the step control then holds those points).
    """
    options = GradientOptions() if options is None else options
    residual, to_phi, _ = frozen_target_problem(geo, deformed, loc, cons, feat_points, phi_k, config)
    solver = optx.GaussNewton(
        rtol=options.rtol,
        atol=options.atol,
        linear_solver=lx.LSMR(
            rtol=options.lsmr_rtol, atol=options.lsmr_atol, max_steps=options.lsmr_max_steps
        ),
    )
    # optimistix accepts the step of iteration k at iteration k + 1: n steps need max_steps n + 1
    sol = optx.least_squares(
        residual,
        solver,
        jnp.zeros_like(phi_k),
        max_steps=options.gauss_newton_steps + 1,
        throw=False,
    )
    d = to_phi(sol.value) - phi_k
    return jnp.where(jnp.isfinite(d), d, 0.0), sol.stats["num_steps"]
