"""Whether this process is one-shot (the command line): each program it compiles runs once,
so compile speed matters more than run speed (see `compile.ONE_SHOT_RELAX`)."""

from __future__ import annotations

_one_shot = False


def set_one_shot(on: bool = True) -> None:
    """Prefer short compiles over fast runs. Programs are cached per option set, so the modes
    do not mix."""
    global _one_shot
    _one_shot = bool(on)


def one_shot() -> bool:
    """Whether `set_one_shot` is on."""
    return _one_shot


def in_trace() -> bool:
    """Whether this runs inside a JAX trace (`jit`, `vmap`, `grad`), even when no argument is a
    tracer (a traced value can hide in a closure, e.g. a `ParametricSurface`'s function)."""
    try:
        from jax._src import core

        return not core.trace_state_clean()
    except (ImportError, AttributeError):  # a JAX without it: look at the arguments instead
        return False
