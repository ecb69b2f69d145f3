"""The per-pair program of the similarity stage: area weights, `PairPlan`, `pair_distance`.

`_pairs` (the public `similarity`/`similarity_matrix`) and `_distributed` (batches on
devices and Dask workers) both build on it, so neither imports the other's internals.
"""

from __future__ import annotations

import dataclasses
import inspect

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .._pairing._api import relax
from .._relax._grid import SquareGrid
from .._relax._levels import relax_levels
from .._relax._setup import (
    RelaxOptions,
    as_points,
    check_grid,
    check_levels,
    level_sizes,
    square_levels,
)
from .._relax._steps import RelaxConfig, geometry, local_step
from .._surfaces._gridsurface import GridSurface
from .._surfaces._surface import AbstractSurface

DEFAULT_GRID = (16, 11)


# relaxation settings for distances (looser than `relax`'s: the energy settles well before phi)
DEFAULT_TOL = (1e-5, 1e-12)


# iterations per level: a pair whose variation still gains 0.1% late stops by stagnation only
# STAGNATION_PATIENCE (60) iterations after its last gain. Measured on the 462 heart pairs of
# examples/similarity_heart.py (24x16): at 100, 31-35 of them reached the limit (their last gain
# at iterations 40-99; energy still moving 1e-4 .. 1e-2 per iteration); without a limit every
# pair stopped by iteration 244, 260 or 285 (three rounding realisations), converged or
# stagnated. relax's default, 500, leaves that margin.
DEFAULT_MAX_ITERATIONS = 500


def area_weights(reference: AbstractSurface, st: Float[ArrayLike, "ns nt 2"]) -> Float[Array, "ns nt"]:
    """Surface area each grid point stands for: `|f_s x f_t|` times its parameter cell (trapezoid rule).

    Periodic in `s`: every column gets `1/ns`; otherwise the end columns get half
    of `1/(ns-1)`; the rows `t = 0, 1` likewise get half of `1/(nt-1)`.
    """
    J = reference.jacobian(st)
    return jacobian_area_weights(J, SquareGrid(J.shape[0], J.shape[1], reference.periodic_s))


def jacobian_area_weights(J, grid):
    """Area weights on a relaxation `grid` of any domain (`|J_1 x J_2|`, the reference Jacobians
    at its points, times each point's `quadrature` share)."""
    dA = jnp.linalg.norm(jnp.cross(J[..., 0], J[..., 1]), axis=-1)
    return dA * grid.quadrature(dA.dtype)


def _weighted_energy(field, weights):
    return jnp.sum(weights * field.energy) / jnp.sum(weights)


@dataclasses.dataclass(frozen=True)
class PairPlan:
    """Static settings of the batched pair distance (hashable; one compilation per value)."""

    grids: tuple[SquareGrid, ...]  # one per level, coarse to fine
    config: RelaxConfig

    @property
    def periodic_s(self) -> bool:
        return self.grids[-1].periodic_s


def pair_distance(reference: GridSurface, deformed: GridSurface, cons: tuple, plan: PairPlan):
    """One direction of `similarity` as a pure function (jit and vmap over pairs).

    **Returns:** `(distance, result, iterations)`: the area-weighted mean strain
    energy on the finest grid, the first non-success level code (0 if all
    converged), and the total iterations over the levels.
    """
    grid = plan.grids[-1]
    phi, record = relax_levels(reference, deformed, plan.grids, cons, plan.config)
    geo = geometry(reference, grid)
    energy = energy_from_F(local_step(geo, deformed, phi).F)
    weights = jacobian_area_weights(reference.jacobian(geo.st), grid)
    return jnp.sum(weights * energy) / jnp.sum(weights), record.code(jnp), sum(record.iterations)


def map_pairs(one, pairs, sequential: bool):
    """`one` over the leading pair axis of the pytree `pairs`: `lax.map` (one pair after
    another inside the program) where `sequential`, else `vmap`. On CPU a vmapped relaxation
    runs every pair for as many iterations (and inner CG steps) as the slowest one and
    evaluates both sides of every branch, which measured 2-7x slower on 2 cores; on
    accelerators the pairs are parallel lanes."""
    import jax

    return jax.lax.map(one, pairs) if sequential else jax.vmap(one)(pairs)


def energy_from_F(F):
    """`E1^2 + E2^2 = ||E||_F^2`, `E = (F^T F - I) / 2`, for (..., 2, 2) deformation gradients."""
    E = 0.5 * (jnp.einsum("...ki,...kj->...ij", F, F) - jnp.eye(2, dtype=F.dtype))
    return jnp.sum(E * E, axis=(-2, -1))


def make_plan(
    grid,
    periodic_s: bool,
    levels: int = 1,
    boundary: str = "slide",
    pins=None,
    tol=DEFAULT_TOL,
    max_iterations: int = DEFAULT_MAX_ITERATIONS,
    memory: int | None = None,
    tikhonov: float | None = None,
    dtype=None,
):
    """Validated `(PairPlan, constraints per level)` for `pair_distance` (the `relax` options).

    `memory` and `tikhonov` default to `relax`'s defaults.
    """
    defaults = inspect.signature(relax).parameters
    memory = defaults["memory"].default if memory is None else memory
    tikhonov = defaults["tikhonov"].default if tikhonov is None else tikhonov
    ns, nt = check_grid(grid, periodic_s)
    levels = check_levels(levels)
    options = RelaxOptions.checked(
        boundary=boundary, tol=tol, max_iterations=max_iterations, memory=memory, tikhonov=tikhonov
    )
    pins = None if pins is None else as_points(pins, "pins", periodic_s)
    dtype = jnp.result_type(float) if dtype is None else dtype
    sizes = level_sizes(ns, nt, periodic_s, levels)
    grids, cons = square_levels(sizes, periodic_s, boundary, pins, None, dtype)
    config = options.config(hold_rotation=periodic_s and boundary == "slide")
    return PairPlan(grids, config), cons
