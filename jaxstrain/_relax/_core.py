"""The pure, jittable pieces of strain relaxation (paper §5; the algorithm notes in the docs, Sec. 3).

Everything here works on fixed-shape arrays and takes the surfaces as pytree
arguments, so one relaxation level is a single `lax.while_loop` that `jax.jit`
compiles once per static configuration and that `jax.vmap` can batch over
surface pairs of identical structure.

Written once for every domain against the grid interface (`_domain.AbstractGrid`: the square and
the strip, `phi` (ns, nt, 2) in D; the cubed sphere, chart coordinates `y` (N, 2)). Per iteration,
at the current parameters `phi` on the deformed surface:

1. local step: `F_u` = least-squares 2x2 map of the 8 neighbour edges, projected
   onto the reference frame at `u` and onto the deformed frame at `u`
   (`x_uk = B_u^T (f_v - f_u)`, `y_uk = B~_u^T (g_v - g_u)`); `R_u` its polar rotation;
2. filter: `<E_i>_u` = mean over the neighbours; `<a_1>_u` = PCA of the neighbours'
   3D first principal directions projected into `u`'s reference frame;
   `<U>_u = sum_i sqrt(1 + 2 <E_i>) a_i a_i^T`; target map `T_u = R_u <U>_u`;
3. global step: least squares in parameter displacements `d` of the residual
   `r_uk = y_uk(phi + d) - T_u x_uk`, linearised `g(phi + d) ~ g(phi) + Jg d`,
   with hard constraints (masked unknowns), feature rows and a small Tikhonov term
   `mu |Jg d|^2`, solved by block-Jacobi PCG on the normal equations;
4. step `phi + alpha d`, alpha halved at the points of cells that would fold (`grid.folded`)
   until no cell of the grid is inverted.

The same edge measure in steps 1 and 3 makes the identity map an exact fixed point.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .._util.arrays import device_array
from . import _anderson as anderson
from ._results import DIVERGED, MAX_ITERATIONS, NONFINITE, STAGNATED, STALLED, SUCCESS
from ._steps import (
    Constraints,
    Geometry,
    RelaxConfig,
    geometry,
    global_step,
    local_step,
)

STAGNATION_PATIENCE = 60  # iterations without ...
STAGNATION_GAIN = 1e-3  # ... a 0.1% improvement of the best strain variation: converged
# Divergence: the strain variation above DIVERGENCE_FACTOR times its best and above its start.
# Converging runs stay below 1.4x their best (measured: paper cylinder 1.19, Fig. 8 1.11, bent
# and twisted tube 1.38, outflow tract 1.05); a grid that does not resolve the surface (the heart
# frames' two-valve strip: 3 of 160 cells hold half the area) passes 3x within ~8 iterations and
# then folds, and large real deformations on a sound grid (heart end-diastole -> end-systole)
# halve the variation in 2-3 iterations and then drift up. No step length helps (the fixed-point
# direction raises the variation for every alpha), so stop and return the least-variation map:
# STAGNATED (accepted, as the stagnation stop would) when the variation had improved on its
# start by STAGNATION_GAIN, else DIVERGED.
DIVERGENCE_FACTOR = 3.0
# ... and above this absolute level (an RMS deviation of 1e-3 in E1, E2 from the neighbour means):
# below it the variation is rounding noise of an already uniform strain (measured: a uniformly
# stretched mesh tube, float64, starts at 7.5e-10 and reads 9.7e-9 one iteration later)
DIVERGENCE_FLOOR = 1e-6
# ... and above this fraction of the strain energy (an RMS deviation of 10% of the RMS strain):
# a start that is already uniform becomes less uniform wherever a landmark or feature asks for
# another map, which is no divergence. Measured: a uniformly stretched sheet (E = 0.22, energy
# 0.097) with one landmark pairing a vertex with its neighbour went from 2e-13 to 2.9e-4 in one
# iteration and was stopped as diverged, the landmark thrown away; diverging grids reach a
# large part of the energy (the raw two-valve LV strip: 0.017 -> 0.053).
DIVERGENCE_RELATIVE = 1e-2
# Converged: the energy change within atol + rtol * E in each of the last CONVERGENCE_WINDOW
# iterations, not in one. Where the iteration does not contract (|f| levels off at ~1e-3 and the
# energy wanders by 1e-4 .. 1e-2 relative per iteration, far above float32 rounding, ~1e-6), one
# iteration's change falls below rtol by chance as the energy turns: measured on the 462 heart
# pairs of examples/similarity_heart.py (24x16, rtol 1e-5), 280 of 331 one-iteration stops were
# such chance hits (the energy then moved by a median 7e-4, 70 rtol, within 20 iterations); with
# the window 209 of the pairs converge and the others stop by stagnation.
CONVERGENCE_WINDOW = 3


class State(eqx.Module):
    phi: jax.Array
    mem: anderson.AndersonMemory
    x_prev: jax.Array
    f_prev: jax.Array
    fnorm_prev: jax.Array
    energy_prev: jax.Array
    k: jax.Array
    done: jax.Array
    code: jax.Array
    hist_energy: jax.Array
    hist_variation: jax.Array
    cg_steps: jax.Array
    halvings: jax.Array
    best_variation: jax.Array
    since_best: jax.Array
    best_phi: jax.Array


def init_state(phi0, config: RelaxConfig) -> State:
    dtype = phi0.dtype
    nanv = jnp.full((config.max_iterations,), jnp.nan, dtype)
    return State(
        phi=phi0,
        mem=anderson.empty(config.memory, phi0),
        x_prev=phi0,
        f_prev=jnp.zeros_like(phi0),
        fnorm_prev=device_array(jnp.inf, dtype),
        energy_prev=device_array(jnp.inf, dtype),
        k=device_array(0),
        done=device_array(False),
        code=device_array(MAX_ITERATIONS),
        hist_energy=nanv,
        hist_variation=nanv,
        cg_steps=device_array(0),
        halvings=device_array(0),
        best_variation=device_array(jnp.inf, dtype),
        since_best=device_array(0),
        best_phi=phi0,
    )


def _safe_step(phi, d, max_halvings, folded):
    """`phi + alpha_u d_u`, the step halved *at the points of folded cells* until no cell folds
    and every point stays in D (the paper's halving, done locally). Returns
    `(phi_new, n_halvings, ok)`.

    `folded(phi) -> (points,) bool` marks the corners of cells at or below the floor (and points
    that left the domain). Halving only there keeps the rest of the grid moving: on the raw
    two-valve LV's strip grid one point near a valve ring, in cells 24 mm by 0.3 mm, asked for a
    step of 2.5 cells (0.8 mm in 3D, the median 3D step); halving the whole grid's step until
    that point was safe stopped every other point too, and the relaxation ended "no step without a
    fold-over" after 9 iterations (000 -> 004). After `max_halvings` rounds the points still in a
    folded cell keep their place, round by round until no cell folds (at the latest when every
    point keeps its place: the current grid is fold-free, the floor being at most half its smallest
    cell); `ok` is False only where the current grid itself folds (NaN).
    """
    def cond(c):
        _, n, bad = c
        return jnp.any(bad) & (n < max_halvings)

    def body(c):
        alpha, n, bad = c
        alpha = jnp.where(bad, 0.5 * alpha, alpha)
        return alpha, n + 1, folded(phi + alpha[..., None] * d)

    def hold(c):  # the points of cells still folded keep their place; spreads until none folds
        alpha, n, bad = c
        alpha = jnp.where(bad, 0.0, alpha)
        return alpha, n + 1, folded(phi + alpha[..., None] * d)

    def cond_hold(c):
        alpha, n, bad = c
        return jnp.any(bad & (alpha > 0)) & (n < max_halvings + bad.size)

    alpha0 = jnp.ones(phi.shape[:-1], phi.dtype)
    c = lax.while_loop(cond, body, (alpha0, device_array(0), folded(phi + d)))
    alpha, n, bad = lax.while_loop(cond_hold, hold, c)
    ok = ~jnp.any(bad)
    alpha = jnp.where(ok, alpha, 0.0)
    return phi + alpha[..., None] * d, n, ok


def iterate(state: State, geo: Geometry, deformed, cons: Constraints, feat_points, floor, config: RelaxConfig):
    """One relaxation iteration (local step, filter, global step, accelerated and fold-checked update)."""
    phi, floor, loc, converged, finite = measure(state, geo, deformed, floor, config)
    if config.solver == "gradient":  # optimistix Gauss–Newton on the frozen-target problem
        from ._gradient import gradient_global_step  # imports optimistix (0.2-0.4 s)

        d, cg_steps = gradient_global_step(geo, deformed, loc, cons, feat_points, phi, config)
    else:
        d, cg_steps = global_step(geo, loc, phi, cons, feat_points, config)
    return advance(state, phi, d, loc, converged, finite, floor, cg_steps, config, geo.grid.folded)


def measure(state: State, geo: Geometry, deformed, floor, config: RelaxConfig):
    """Local step at the current map and the stopping test: `(phi, floor, loc, converged, finite)`."""
    phi = state.phi
    # a step may not shrink any cell below half the current smallest one (nor below the floor)
    floor = jnp.minimum(floor, 0.5 * geo.grid.smallest_cell(phi))
    loc = local_step(geo, deformed, phi)
    E = loc.energy
    dE = jnp.abs(E - state.energy_prev)
    converged = (state.k > 0) & (dE <= config.atol + config.rtol * jnp.abs(E))
    return phi, floor, loc, converged, jnp.isfinite(E)


def advance(state: State, phi, f, loc, converged, finite, min_area, cg_steps, config: RelaxConfig, folded):
    """Take the fixed-point step `f` (the global step's displacement): Anderson-accelerated,
    fold-checked with halving, and record history. Shared by every global-step solver and domain
    (`folded(phi, floor) -> (points,) bool`, the grid's: the corners of cells at or below the
    floor, see `_safe_step`). The stopping rules are `_stops`'."""
    fold = lambda p: folded(p, min_area)  # noqa: E731
    fnorm = jnp.sqrt(jnp.sum(f * f))
    new_phi, mem, n_half, step_ok = _accelerated_step(state, phi, f, fnorm, config, fold)
    stop, code, keep_best, best = _stops(state, phi, loc, f, fnorm, converged, finite, step_ok, config)
    best_variation, since_best, best_phi = best
    new_phi = jnp.where(stop, jnp.where(keep_best, best_phi, phi), new_phi)
    idx = jnp.minimum(state.k, config.max_iterations - 1)
    return State(
        phi=new_phi,
        mem=mem,
        x_prev=phi,
        f_prev=f,
        fnorm_prev=fnorm,
        energy_prev=loc.energy,
        k=state.k + 1,
        done=stop,
        code=code,
        hist_energy=state.hist_energy.at[idx].set(loc.energy),
        hist_variation=state.hist_variation.at[idx].set(loc.variation),
        cg_steps=state.cg_steps + cg_steps,
        halvings=state.halvings + n_half,
        best_variation=best_variation,
        since_best=since_best,
        best_phi=best_phi,
    )


def _accelerated_step(state: State, phi, f, fnorm, config: RelaxConfig, fold):
    """The Anderson candidate where it folds no cell, else the halved plain step (`_safe_step`):
    `(new_phi, memory, halvings, ok)`."""
    if config.memory <= 0:
        new_phi, n_half, step_ok = _safe_step(phi, f, config.max_halvings, fold)
        return new_phi, state.mem, n_half, step_ok
    where = lambda c, a, b: jax.tree_util.tree_map(lambda x, y: jnp.where(c, x, y), a, b)  # noqa: E731
    mem = where(state.k > 0, anderson.push(state.mem, phi - state.x_prev, f - state.f_prev), state.mem)
    mem = where(fnorm > config.restart_growth * state.fnorm_prev, anderson.restart(mem), mem)
    cand = anderson.step(mem, phi, f)
    cand_ok = ~jnp.any(fold(cand))
    plain, n_half, plain_ok = _safe_step(phi, f, config.max_halvings, fold)
    mem = where(cand_ok, mem, anderson.restart(mem))
    return jnp.where(cand_ok, cand, plain), mem, jnp.where(cand_ok, 0, n_half), cand_ok | plain_ok


def _stops(state: State, phi, loc, f, fnorm, converged, finite, step_ok, config: RelaxConfig):
    """The stopping rules after a step at the map `phi`: `(stop, code, keep_best, (best_variation, since_best,
    best_phi))`, `keep_best` where the map with the least variation seen is the result.

    Stops on: the energy settled in each of the last CONVERGENCE_WINDOW iterations (SUCCESS); no
    0.1% gain of the best strain variation in STAGNATION_PATIENCE iterations, or the variation
    back above DIVERGENCE_FACTOR times its best after a gain (STAGNATED); NaN (NONFINITE); the
    variation above DIVERGENCE_FACTOR times its start without any gain (DIVERGED); no fold-free
    step (STALLED). SUCCESS and MAX_ITERATIONS return the current map, and so does the patience
    stop at a settled energy; the others the map with the least variation seen."""
    E, k = loc.energy, state.k
    # Also converged: the fixed-point step at rounding level (RMS below 4 eps in parameter
    # units) while the energy has settled to 100 rtol. In float32 the energy can keep
    # drifting by ~5e-5 relative per iteration there, so the energy test alone may never
    # fire, and the extra iterations only accumulate rounding (measured: a solve then broke
    # down and threw the map away). A small step alone is no test: slow contraction.
    small = fnorm <= 4 * jnp.finfo(f.dtype).eps * np.sqrt(f.size)
    settled = jnp.abs(E - state.energy_prev) <= config.atol + 100 * config.rtol * jnp.abs(E)
    converged = (converged & _settled_before(state.hist_energy, k, config)) | (small & settled)
    # Stagnation: the strain variation (what the relaxation reduces) has not improved by
    # STAGNATION_GAIN on its best in STAGNATION_PATIENCE iterations. Hard cases (tapering or
    # bent tubes) otherwise drift for hundreds of iterations along near-neutral directions
    # with the energy wandering by a few percent and no further gain in uniformity.
    improved = loc.variation < (1.0 - STAGNATION_GAIN) * state.best_variation
    best = (
        jnp.where(improved, loc.variation, state.best_variation),
        jnp.where(improved, 0, state.since_best + 1),
        jnp.where(improved, phi, state.best_phi),
    )
    # (NaN at k = 0: the comparisons are False)
    start = state.hist_variation[0]
    blown = (
        (loc.variation > DIVERGENCE_FACTOR * state.best_variation)
        & (loc.variation > start)
        & (loc.variation > DIVERGENCE_FLOOR)
        & (loc.variation > DIVERGENCE_RELATIVE * loc.energy)
        & ~converged
    )
    gained = state.best_variation < (1.0 - STAGNATION_GAIN) * start
    patience = (best[1] >= STAGNATION_PATIENCE) & ~converged
    stagnated = patience | (blown & gained)
    diverged = blown & ~gained
    stop = converged | stagnated | ~finite | ~step_ok | diverged
    code = jnp.select(
        [converged, stagnated, ~finite, diverged, ~step_ok],
        [SUCCESS, STAGNATED, NONFINITE, DIVERGED, STALLED],
        MAX_ITERATIONS,
    )
    # On stagnation, divergence, a fold or NaN the map with the least variation seen is the
    # result, except on a patience stop at a settled energy (within 100 rtol in each of the last
    # CONVERGENCE_WINDOW iterations: a fixed point within float32 rounding, which the rtol window
    # missed): the current map. The least variation can be a transient of the first iterations,
    # no relaxed state. Measured (sphere -> ellipsoid (1, 1.4, 2), n = 8, the sphere renumbered
    # and moved): the variation was least at iteration 1 and settled 16% higher while the energy
    # fell from 0.857 to 0.829 and then moved by at most 2e-6 relative per iteration; the patience
    # stop at 62 returned iteration 1's map, a similarity of 0.910, where the same pair in the
    # file's numbering converged at 52 to 0.831 (issue 30, item 7).
    at_rest = patience & ~blown & settled & _settled_before(state.hist_energy, k, config, 100.0)
    keep_best = (stagnated & ~at_rest) | diverged | ~finite | ~step_ok
    return stop, code, keep_best, best


def _settled_before(hist_energy, k, config: RelaxConfig, scale: float = 1.0):
    """Whether the energy change was within the tolerance (`rtol` times `scale`) in each of the
    CONVERGENCE_WINDOW - 1 iterations before iteration `k` as well (False until they exist)."""
    ok = device_array(True)
    for i in range(1, CONVERGENCE_WINDOW):
        a = hist_energy[jnp.maximum(k - i, 0)]
        b = hist_energy[jnp.maximum(k - i - 1, 0)]
        ok = ok & (k > i) & (jnp.abs(a - b) <= config.atol + scale * config.rtol * jnp.abs(a))
    return ok


def run_level(reference, deformed, phi0, cons: Constraints, grid, config: RelaxConfig, geo=None):
    """One relaxation level as a pure function: a `lax.while_loop` with fixed shapes.

    **Arguments:** surfaces (pytrees), `phi0` (the grid's unknowns) start, `cons` from the
    domain's `make_constraints`, `grid` the level's grid, `config` a static `RelaxConfig`,
    `geo` the reference's `geometry` on `grid` if the caller has it.

    **Returns:** `(phi, stats)`, `stats` a dict of arrays: `iterations`, `result`
    (code), `energy`/`variation` histories (NaN-padded to `max_iterations`),
    `cg_steps`, `halvings`.
    """
    geo = geometry(reference, grid) if geo is None else geo
    feat_points = feature_points(grid, deformed, cons.feat_st)
    floor = grid.floor(config.min_area_fraction, geo.P.dtype)
    return iterate_until_stop(
        lambda s: iterate(s, geo, deformed, cons, feat_points, floor, config), phi0, config
    )


def feature_points(grid, deformed, feat_st):
    """The deformed surface at the features' targets (k, 3); without features no evaluation (a
    surface evaluation is ~200 operations in every program that holds it)."""
    if feat_st.shape[0] == 0:
        return jnp.zeros((0, 3), feat_st.dtype)
    return deformed(deformed.wrap(feat_st))


def iterate_until_stop(body, phi0, config: RelaxConfig):
    """`body(state) -> state` from `init_state(phi0)` until it stops or reaches
    `config.max_iterations` (one `while_loop`): `(phi, stats)`, `stats` the iteration count,
    result code, energy and variation histories, CG steps and step halvings."""

    def cond(s):
        return (~s.done) & (s.k < config.max_iterations)

    final = lax.while_loop(cond, body, init_state(phi0, config))
    stats = dict(
        iterations=final.k,
        result=final.code,
        energy=final.hist_energy,
        variation=final.hist_variation,
        cg_steps=final.cg_steps,
        halvings=final.halvings,
    )
    return final.phi, stats


safe_step = _safe_step  # for the sphere's closest-point start (`_pairing`)
