"""Running the levels of a relaxation, once for every domain: the eager loop (a compiled program
per level, the last one fused with the before/after measurement, or a progress bar over a jitted
iteration), and `relax_levels`, every level as one pure function (inside a caller's `jit`/`vmap`,
the batched similarity and `relaxed_energy`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._util.arrays import device_array
from .._util.compile import fast_jit
from ._core import (
    SUCCESS,
    Constraints,
    feature_points,
    geometry,
    init_state,
    iterate,
    local_step,
    run_level,
)
from ._results import combine_codes
from ._steps import grid_strain_field


def before_after(reference, deformed, phi, grid, geo=None):
    """Grid strain (8-neighbour least-squares `F`) of the identity map and of `phi` (one vmapped
    evaluation), the reference grid points and the deformed points at `phi`."""
    geo = geometry(reference, grid) if geo is None else geo
    fields = jax.vmap(lambda x: grid_strain_field(geo, local_step(geo, deformed, x)))(
        jnp.stack([grid.identity(phi.dtype), phi])
    )
    before, after = (jax.tree.map(lambda y, i=i: y[i], fields) for i in range(2))
    return before, after, geo.P, grid.points(deformed, phi)


before_after_jit = fast_jit(before_after)
run_level_jit = fast_jit(run_level)


@fast_jit
def relax_and_measure(reference, deformed, phi0, cons, grid, config):
    """The last level and `before_after` as one program on one reference geometry: one compile
    instead of two (measured cold start at 24x20, 2 cores: median 4.05 s fused, 4.25 s as two
    programs)."""
    geo = geometry(reference, grid)
    phi, stats = run_level(reference, deformed, phi0, cons, grid, config, geo)
    return phi, stats, before_after(reference, deformed, phi, grid, geo)


@fast_jit
def _setup(reference, deformed, cons, grid, config):
    geo = geometry(reference, grid)
    floor = grid.floor(config.min_area_fraction, geo.P.dtype)
    return geo, feature_points(grid, deformed, cons.feat_st), floor


@fast_jit
def _step(state, geo, deformed, cons, feat_points, floor, config):
    return iterate(state, geo, deformed, cons, feat_points, floor, config)


def run_level_with_progress(reference, deformed, phi0, cons, grid, config, bar):
    """One level as a Python loop of the jitted iteration, updating the tqdm `bar`."""
    geo, feat_points, floor = _setup(reference, deformed, cons, grid, config)
    state = init_state(phi0, config)
    size = "x".join(str(n) for n in grid.shape) if grid.domain != "sphere" else f"n={grid.n}"
    while int(state.k) < config.max_iterations and not bool(state.done):
        state = _step(state, geo, deformed, cons, feat_points, floor, config)
        bar.update(1)
        bar.set_postfix(energy=f"{float(state.energy_prev):.4g}", level=size)
    stats = dict(
        iterations=state.k,
        result=state.code,
        energy=state.hist_energy,
        variation=state.hist_variation,
    )
    return state.phi, stats


def pinned_points(cons: Constraints):
    """(..., 1) True where both unknowns are held (pins, fixed boundary)."""
    return jnp.all(cons.mask == 0, axis=-1, keepdims=True)


def level_start(grids, lev, phi, cons, start=None):
    """The start of level `lev`: `start` (or the identity) on the first, else the previous
    level's `phi` prolongated to this grid, points with both unknowns held at the identity."""
    grid = grids[lev]
    if lev == 0:
        return grid.identity() if start is None else start
    return jnp.where(pinned_points(cons), grid.identity(phi.dtype), grids[lev - 1].prolongate(phi, grid))


class LevelRecord:
    """What the eager loop keeps of each level: histories cut to the iterations run, the
    iteration counts and result codes (host values), and the last level's measurement."""

    def __init__(self):
        self.energies, self.variations, self.levels, self.iterations, self.codes = [], [], [], [], []
        self.measured = None

    def add(self, lev, stats, traced: bool = False):
        if traced:  # the full max_iterations entries (NaN after the level stopped)
            k = None
            self.iterations.append(stats["iterations"])
            self.codes.append(stats["result"])
            self.levels.append(jnp.full(stats["energy"].shape, lev))
        else:
            k = int(stats["iterations"])
            self.iterations.append(k)
            self.codes.append(int(stats["result"]))
            self.levels.append(np.full(k, lev))
        self.energies.append(stats["energy"] if traced else np.asarray(stats["energy"])[:k])
        self.variations.append(stats["variation"] if traced else np.asarray(stats["variation"])[:k])

    def code(self, xp=np):
        out = SUCCESS if xp is np else device_array(SUCCESS)
        for c in self.codes:
            out = combine_codes(out, c, xp)
        return int(out) if xp is np else out


def run_levels(reference, deformed, grids, cons_levels, config, start=None, bar=None):
    """Every level, coarse to fine, from Python (one compiled program a level; with a progress
    `bar` the jitted iteration in a loop). **Returns:** `(phi, record)`, `record` a
    `LevelRecord` whose `measured` is the last level's `before_after`."""
    record = LevelRecord()
    phi = None
    for lev, (grid, cons) in enumerate(zip(grids, cons_levels, strict=True)):
        phi0 = level_start(grids, lev, phi, cons, start)
        if bar is not None:
            phi, stats = run_level_with_progress(reference, deformed, phi0, cons, grid, config, bar)
        elif lev == len(grids) - 1:
            phi, stats, record.measured = relax_and_measure(reference, deformed, phi0, cons, grid, config)
        else:
            phi, stats = run_level_jit(reference, deformed, phi0, cons, grid, config)
        record.add(lev, stats)
    if record.measured is None:  # progress bar: the last level ran on its own
        record.measured = before_after_jit(reference, deformed, phi, grids[-1])
    return phi, record


def relax_levels(reference, deformed, grids, cons_levels, config, start=None):
    """Every level, coarse to fine, as one pure function (jit/vmap/grad friendly): each level
    starts from the previous one's map prolongated (pins kept). Used by `relax` under a trace,
    by the batched similarity and by `relaxed_energy`.

    **Returns:** `(phi, record)` on the finest level: the refined unknowns and a `LevelRecord`
    of arrays (`record.code(jnp)` the combined result code, the full histories).
    """
    record = LevelRecord()
    phi = None
    for lev, (grid, cons) in enumerate(zip(grids, cons_levels, strict=True)):
        phi0 = level_start(grids, lev, phi, cons, start)
        phi, stats = run_level(reference, deformed, phi0, cons, grid, config)
        record.add(lev, stats, traced=True)
    return phi, record
