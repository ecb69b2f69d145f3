"""`relaxed_energy`: the similarity (strain left after relaxation), differentiable through the relaxation.

**What is differentiated.** The relaxation does not minimise an energy: it
iterates to a fixed point `phi*` of "local step + filter + global step", where
the global step's displacement vanishes. With the targets of `phi*` frozen that
is the stationarity condition of the global step's least squares,

    G(phi*, theta) = P(mask * A(phi*)^T r(phi*; T(phi*), B~(phi*))) = 0,

`r` the edge and feature rows, `A` their Jacobian in `phi`, `P`/`mask` the
constraints (held unknowns; with `boundary="slide"` also the mean rotation of
each boundary ring, added back as the rows `(I - P)(phi - st) = 0`) and `theta`
whatever the surfaces depend on (vertices, shape parameters). Because the
relaxation minimises strain *variation* and not the energy, the envelope
argument (`dE/dtheta = dE/dtheta|_phi`) does **not** apply: the map moves with
`theta` and that motion changes the energy at first order. So the derivative
here is the **implicit function theorem** on `G = 0`:
`dphi*/dtheta = -(dG/dphi)^{-1} dG/dtheta`, applied in reverse mode by
`optimistix.ImplicitAdjoint` with a matrix-free `lineax.GMRES` solve of the
transposed system (`dG/dphi` is applied by `jax.linearize`, never formed; it
contains the derivative of the targets `T(phi)` — the local step and filter —
not only of the last solve). Exact at an exact fixed point; with the relaxation
stopped at tolerance `tol` the error in the gradient is of the order of the
residual `|G(phi*)|` (checked against finite differences in
`tests/test_differentiability.py`).

The forward pass runs the ordinary (linear-solver) relaxation on one grid level,
under `stop_gradient`; optimistix closure-converts the surfaces, so shape
parameters closed over by a `ParametricSurface` function are differentiated too.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import optimistix as optx
from jax import lax
from jaxtyping import Array, Float

from ._grid import parameter_grid
from ._relax_core import (
    RelaxConfig,
    _relax_level,
    _rows_from_points,
    geometry,
    local_step,
    ring_projector,
)
from ._surface import AbstractSurface


class _AtSolution(optx.AbstractRootFinder):
    """A root finder that returns its starting point: the root is found beforehand (by `relax`);
    optimistix supplies the implicit-function-theorem adjoint."""

    rtol: float = 0.0
    atol: float = 0.0
    norm: object = optx.max_norm

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        return None

    def step(self, fn, y, args, options, state, tags):
        return y, state, None

    def terminate(self, fn, y, args, options, state, tags):
        return jnp.array(True), optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        return y, aux, {}


def fixed_point_residual(phi, reference, deformed, cons, config: RelaxConfig):
    """`G(phi)` (ns, nt, 2): zero exactly at a fixed point of the relaxation (see the module docstring)."""
    st = parameter_grid(config.ns, config.nt, config.periodic_s, dtype=phi.dtype)
    geo = geometry(reference, st, config.periodic_s)
    feat_points = deformed(deformed.wrap(cons.feat_st))
    loc = local_step(geo, deformed, phi)

    def rows(p):
        Q = deformed(deformed.wrap(p))
        return _rows_from_points(Q, geo, loc.Bdef, loc.T, cons, feat_points)

    r, vjp = jax.vjp(rows, phi)
    (grad,) = vjp(r)
    if config.keep_ring_rotation:
        project = ring_projector(cons.mask)
    else:
        project = lambda d: cons.mask * d  # noqa: E731
    held = (phi - st) - project(phi - st)
    return project(grad) + held


def _grid_energy(reference, deformed, phi, config: RelaxConfig):
    """Area-weighted mean strain energy on the grid (the similarity's value) at `phi`."""
    from ._similarity import area_weights

    st = parameter_grid(config.ns, config.nt, config.periodic_s, dtype=phi.dtype)
    geo = geometry(reference, st, config.periodic_s)
    F = local_step(geo, deformed, phi).F
    E = 0.5 * (jnp.einsum("...ki,...kj->...ij", F, F) - jnp.eye(2, dtype=F.dtype))
    energy = jnp.sum(E * E, axis=(-2, -1))
    w = area_weights(reference, st)
    return jnp.sum(w * energy) / jnp.sum(w)


def _relaxed_phi(reference, deformed, cons, config: RelaxConfig, gmres_rtol, gmres_max_steps):
    st = parameter_grid(config.ns, config.nt, config.periodic_s, dtype=cons.mask.dtype)
    phi_star, stats = _relax_level(reference, deformed, st, cons, config)
    phi_star = lax.stop_gradient(phi_star)

    def G(phi, surfaces):
        return fixed_point_residual(phi, surfaces[0], surfaces[1], cons, config)

    adjoint = optx.ImplicitAdjoint(
        linear_solver=lx.GMRES(
            rtol=gmres_rtol, atol=gmres_rtol, max_steps=gmres_max_steps, restart=40
        )
    )
    sol = optx.root_find(
        G, _AtSolution(), phi_star, args=(reference, deformed), adjoint=adjoint, throw=False
    )
    return sol.value, stats


@eqx.filter_jit
def _relaxed_energy(reference, deformed, cons, config, gmres_rtol, gmres_max_steps):
    phi, stats = _relaxed_phi(reference, deformed, cons, config, gmres_rtol, gmres_max_steps)
    return _grid_energy(reference, deformed, phi, config), stats["result"]


def relaxed_energy(
    reference: AbstractSurface,
    deformed: AbstractSurface,
    grid: tuple[int, int] = (16, 11),
    boundary: str = "slide",
    pins: Float[Array, "k 2"] | None = None,
    tol: float | tuple[float, float] = (1e-7, 1e-12),
    max_iterations: int = 200,
    *,
    memory: int = 5,
    tikhonov: float = 1e-3,
    gmres_rtol: float = 1e-8,
    gmres_max_steps: int = 400,
) -> Float[Array, ""]:
    """The strain-based distance after relaxation, differentiable through the relaxation.

    Value: the area-weighted mean strain energy `sum_u A_u W_u / sum_u A_u`
    (`W = E1^2 + E2^2`, `A_u` the reference area of grid point `u`) on the relaxed
    grid, as `similarity(reference, deformed, grid, levels=1)` computes it.
    Gradients (`jax.grad`, `jax.vjp`) with respect to any array the surfaces hold
    or close over (mesh or grid vertices, shape parameters of a
    `ParametricSurface` built inside the differentiated function) come from the
    implicit function theorem at the relaxation's fixed point (not the envelope
    theorem: the relaxation minimises strain variation, not this energy) — see
    `jaxstrain/_implicit.py`. Jittable; one grid level.

    **Arguments:** as `relax` (`grid`, `boundary`, `pins`, `tol`, `max_iterations`,
    `memory`, `tikhonov`); `gmres_rtol`, `gmres_max_steps` for the adjoint solve.
    A tight `tol` (default `1e-7`) matters: the gradient is exact at the exact fixed point.

    **Returns:** a scalar (dimensionless, >= 0). Non-convergence is not raised
    (it cannot be inside `jit`/`grad`); check with `relax` when in doubt.
    """
    from ._relax import _as_points, _check_grid, _check_tol, make_constraints

    periodic = bool(reference.periodic_s)
    if periodic != bool(deformed.periodic_s):
        raise ValueError(
            "reference and deformed must share the parameter domain: periodic_s is "
            f"{reference.periodic_s} for reference and {deformed.periodic_s} for deformed"
        )
    ns, nt = _check_grid(grid)
    rtol, atol = _check_tol(tol)
    dtype = jnp.result_type(float)
    cons = make_constraints(ns, nt, periodic, boundary, None if pins is None else _as_points(pins, "pins", periodic), None, dtype)
    config = RelaxConfig(
        ns,
        nt,
        periodic,
        max_iterations=int(max_iterations),
        rtol=rtol,
        atol=atol,
        memory=int(memory),
        tikhonov=float(tikhonov),
        keep_ring_rotation=periodic and boundary == "slide",
    )
    value, _ = _relaxed_energy(reference, deformed, cons, config, float(gmres_rtol), int(gmres_max_steps))
    return value
