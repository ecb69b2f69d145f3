"""Result codes of a relaxation level, with their messages (`RESULTS`)."""

from __future__ import annotations

import enum

import jax.numpy as jnp


class RESULTS(enum.IntEnum):
    """Result code of `relax` (`RelaxResult.result`) and of each similarity pair.

    `SUCCESS` (0) and `STAGNATED` (4) are accepted results (`RelaxResult.converged`);
    the others are failures. `RESULTS(code).message` says what happened.
    """

    SUCCESS = 0
    MAX_ITERATIONS = 1
    STALLED = 2
    NONFINITE = 3
    STAGNATED = 4
    DIVERGED = 5

    @property
    def message(self) -> str:
        """What the code means, one sentence."""
        return _MESSAGES[self]

    @property
    def accepted(self) -> bool:
        """Whether the code counts as converged."""
        return self in ACCEPTED


SUCCESS = RESULTS.SUCCESS
MAX_ITERATIONS = RESULTS.MAX_ITERATIONS
STALLED = RESULTS.STALLED  # no step without a fold could be found
NONFINITE = RESULTS.NONFINITE
STAGNATED = RESULTS.STAGNATED  # accepted: the strain variation stopped improving
DIVERGED = RESULTS.DIVERGED  # the strain variation grew far above its best: not a descent
ACCEPTED = (SUCCESS, STAGNATED)

_MESSAGES = {
    SUCCESS: "converged",
    MAX_ITERATIONS: "the maximum number of iterations was reached before the energy settled",
    STALLED: "no step without a fold-over could be found (step halved to nothing); the map "
    "with the least strain variation is returned",
    NONFINITE: "the strain energy became NaN or inf; the map with the least strain variation "
    "is returned",
    STAGNATED: "converged: the strain variation stopped improving (no 0.1% gain in 60 "
    "iterations, or it grew back to 3x its best); the map with the least variation is returned, "
    "or the last one where the energy had settled to 100x rtol (not an exact fixed point)",
    DIVERGED: "diverged: the strain variation grew to 3x its start without improving on it "
    "(the iteration is not a descent; typically the grid does not resolve the surfaces: check "
    "that no few cells of the parameter domain hold most of the area); the start map is returned",
}
RESULT_MESSAGES = {int(k): v for k, v in _MESSAGES.items()}


def combine_codes(first, second, xp=jnp):
    """Result of two stages (levels, directions): the first failure, else STAGNATED if either
    stagnated, else SUCCESS. `xp` is `jnp` (traced) or `numpy`."""
    ok1 = (first == SUCCESS) | (first == STAGNATED)
    ok2 = (second == SUCCESS) | (second == STAGNATED)
    return xp.where(ok1, xp.where(ok2, xp.maximum(first, second), second), first)
