"""Running the levels of a relaxation: one level with a progress bar, the last level fused with
the before/after measurement, every level inside a caller's trace (`jit`/`vmap`), and
`relax_levels` (one pure function, for the batched similarity and `relaxed_energy`)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from .._surfaces._domain import parameter_grid
from .._util.arrays import device_array
from .._util.compile import fast_jit
from ._core import (
    SUCCESS,
    Constraints,
    _relax_level,
    geometry,
    init_state,
    iterate,
    local_step,
    min_cell_area,
)
from ._grid import prolongate
from ._outcome import assemble
from ._results import ACCEPTED, combine_codes
from ._setup import (
    level_config,
    make_constraints,
)
from ._steps import grid_strain_field


def _before_after(reference, deformed, phi, periodic_s: bool):
    """Grid strain of the identity map and of `phi` (one vmapped evaluation), the reference
    grid points and the deformed points `deformed(phi)`."""
    st = parameter_grid(phi.shape[0], phi.shape[1], periodic_s, dtype=phi.dtype)
    geo = geometry(reference, st, periodic_s)
    fields = jax.vmap(lambda x: grid_strain_field(geo, local_step(geo, deformed, x)))(
        jnp.stack([st, phi])
    )
    before, after = (jax.tree.map(lambda y, i=i: y[i], fields) for i in range(2))
    return before, after, geo.P, deformed(deformed.wrap(phi))


_before_after_jit = fast_jit(_before_after)
_relax_level_jit = fast_jit(_relax_level)


@fast_jit
def _relax_and_measure(reference, deformed, phi0, cons, config):
    """The last level and `_before_after` as one program: one compile instead of two
    (measured cold start at 24x20, 2 cores: median 4.05 s fused, 4.25 s as two programs)."""
    phi, stats = _relax_level(reference, deformed, phi0, cons, config)
    return phi, stats, _before_after(reference, deformed, phi, config.periodic_s)


@fast_jit
def _setup(reference, deformed, cons, config):
    st = parameter_grid(config.ns, config.nt, config.periodic_s)
    geo = geometry(reference, st, config.periodic_s)
    return geo, deformed(deformed.wrap(cons.feat_st)), min_cell_area(geo, config)


@fast_jit
def _step(state, geo, deformed, cons, feat_points, min_area, config):
    return iterate(state, geo, deformed, cons, feat_points, min_area, config)


def _run_level_with_progress(reference, deformed, phi0, cons, config, bar):
    geo, feat_points, min_area = _setup(reference, deformed, cons, config)
    state = init_state(phi0, config)
    while int(state.k) < config.max_iterations and not bool(state.done):
        state = _step(state, geo, deformed, cons, feat_points, min_area, config)
        bar.update(1)
        bar.set_postfix(energy=f"{float(state.energy_prev):.4g}", level=f"{config.ns}x{config.nt}")
    stats = dict(
        iterations=state.k,
        result=state.code,
        energy=state.hist_energy,
        variation=state.hist_variation,
    )
    return state.phi, stats


def _relax_traced(
    reference, deformed, sizes, periodic, boundary, pins, feats, solver, throw, options, aligned
):
    """`relax` under a trace (`jax.jit`, `jax.vmap`): every level inside the caller's program.

    Iterations, result code and `converged` are arrays; the history holds every level's full
    `max_iterations` entries (NaN after the level stopped); no warning about an uneven grid
    (it needs values); `throw` becomes an `equinox.error_if`. `aligned`: `(alignment, the
    deformed surface phi maps onto)` for the result.
    """
    dtype = jnp.result_type(float)
    phi = st_prev = None
    code = device_array(SUCCESS)
    energies, variations, levels, iterations = [], [], [], []
    for lev, (ls, lt) in enumerate(sizes):
        st = parameter_grid(ls, lt, periodic, dtype=dtype)
        cons = make_constraints(ls, lt, periodic, boundary, pins, feats, dtype)
        phi0 = (
            st
            if phi is None
            else jnp.where(_pinned_points(cons), st, prolongate(phi, st_prev, st, periodic))
        )
        config = level_config(ls, lt, periodic, boundary, **options)
        if solver == "gradient":
            from ._gradient import _relax_gradient_jit

            phi, stats = _relax_gradient_jit(reference, deformed, phi0, cons, config)
        else:
            phi, stats = _relax_level(reference, deformed, phi0, cons, config)
        code = combine_codes(code, stats["result"])
        iterations.append(stats["iterations"])
        energies.append(stats["energy"])
        variations.append(stats["variation"])
        levels.append(jnp.full(stats["energy"].shape, lev))
        st_prev = st
    measured = _before_after(reference, deformed, phi, periodic)
    converged = jnp.any(jnp.stack([code == c for c in ACCEPTED]))
    result = assemble(
        deformed,
        st,
        phi,
        periodic,
        measured,
        energies,
        variations,
        levels,
        iterations,
        converged,
        code,
        *aligned,
    )
    if throw:
        result = eqx.error_if(
            result, ~converged, "relax did not converge (pass throw=False to get the result anyway)"
        )
    return result


def _pinned_points(cons: Constraints):
    """(ns, nt, 1) True where both unknowns are held (pins, fixed boundary)."""
    return jnp.all(cons.mask == 0, axis=-1, keepdims=True)


def relax_levels(reference, deformed, cons_levels, configs, dtype):
    """Every level, coarse to fine, as one pure function (jit/vmap/grad friendly): each level
    starts from the previous one's `phi - id` prolongated (pins kept). Used by the batched
    similarity and by `relaxed_energy`; `relax` runs the same levels from Python (progress,
    per-level histories).

    **Returns:** `(phi, st, code, iterations)` on the finest level: refined parameters and grid
    (ns, nt, 2), the combined result code (`combine_codes`) and the total iterations.
    """
    phi = st_prev = None
    code = device_array(SUCCESS)
    iterations = device_array(0)
    for cons, config in zip(cons_levels, configs, strict=True):
        st = parameter_grid(config.ns, config.nt, config.periodic_s, dtype=dtype)
        if phi is None:
            phi0 = st
        else:
            phi0 = jnp.where(
                _pinned_points(cons), st, prolongate(phi, st_prev, st, config.periodic_s)
            )
        phi, stats = _relax_level(reference, deformed, phi0, cons, config)
        code = combine_codes(code, stats["result"])
        iterations = iterations + stats["iterations"]
        st_prev = st
    return phi, st, code, iterations
