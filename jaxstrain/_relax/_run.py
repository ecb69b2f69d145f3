"""The run of `relax` once its domain is set up, the same on every domain: the levels (eagerly,
with a progress bar, or inside a caller's trace), the convergence check, and the result."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp

from .._util.mode import in_trace
from .._util.precision import with_origin
from ._levels import before_after, relax_levels, run_levels
from ._outcome import assemble
from ._results import ACCEPTED, RESULT_MESSAGES


@dataclasses.dataclass
class Setup:
    """A relaxation ready to run: the surfaces it relaxes (smoothed, aligned), the level grids
    coarse to fine with their constraints, the static config and the first level's start
    (`None`: the identity). `finish(phi)`: the finest unknowns as the deformed surface's own
    parameters (default `grid.parameters`); `originals`: the surfaces as given (their `origin`
    is added to the points); `rotation`, `alignment`, `surface`: for the result."""

    reference: object
    deformed: object
    grids: tuple
    constraints: tuple
    config: object
    start: object = None
    finish: object = None
    originals: tuple = (None, None)
    rotation: object = None
    alignment: object = None
    surface: object = None
    check: object = None  # check(measured): e.g. a warning


def run_relax(setup: Setup, *, progress: bool = False, throw: bool = True, tol=None):
    """Run the levels of `setup` and assemble the `RelaxResult`.

    Eagerly: a compiled program per level (with `progress`, a tqdm bar over a jitted iteration),
    host iteration counts and codes, a `RuntimeError` when `throw` and not converged. Under a
    trace (`jax.jit`, `jax.vmap`): every level inside the caller's program, arrays for the
    counts and codes, full histories (NaN after a level stopped) and `throw` an
    `equinox.error_if`; `progress` is refused.
    """
    s, config = setup, setup.config
    traced = in_trace()
    if traced and progress:
        raise ValueError("progress=True needs concrete inputs (not under jax.jit/jax.vmap)")
    if traced:
        phi, record = relax_levels(s.reference, s.deformed, s.grids, s.constraints, config, s.start)
        measured = before_after(s.reference, s.deformed, phi, s.grids[-1])
        code = record.code(jnp)
        converged = jnp.any(jnp.stack([code == c for c in ACCEPTED]))
    else:
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=config.max_iterations * len(s.grids), desc="relax", unit="it")
        try:
            phi, record = run_levels(s.reference, s.deformed, s.grids, s.constraints, config, s.start, bar)
        finally:
            if bar is not None:
                bar.close()
        measured = record.measured
        code = record.code()
        converged = code in ACCEPTED
        if s.check is not None:
            s.check(measured)
        if throw and not converged:
            raise RuntimeError(
                f"relax did not converge: {RESULT_MESSAGES[code]} (iterations per level "
                f"{record.iterations}, max_iterations={config.max_iterations}, tol={tol}); pass "
                "throw=False to get the result anyway"
            )
    before, after, P, Q = measured
    measured = (before, after, with_origin(P, s.originals[0]), with_origin(Q, s.originals[1]))
    grid = s.grids[-1]
    out = grid.parameters(phi) if s.finish is None else s.finish(phi)
    result = assemble(
        grid, out, measured, record, converged, code, rotation=s.rotation, alignment=s.alignment, surface=s.surface
    )
    if traced and throw:
        result = eqx.error_if(
            result, ~converged, "relax did not converge (pass throw=False to get the result anyway)"
        )
    return result
