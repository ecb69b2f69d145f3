"""Compiler options for the relaxation programs: compile faster, run as fast.

XLA CPU's newer (MLIR) fusion emitters took about twice as long to compile the
relaxation level program as the classic ones, for the same run time (measured on
one core: 24x20 grid 5.8 s -> 3.1 s to compile, 40.9 vs 42.0 ms to run; 200x160
7.0 s -> 3.6 s, 771 vs 743 ms). They were not faster for the strain evaluators
either way (paper 10% faster, neighbors 20% slower), so only the relaxation
programs use these options. The option is a field of XLA's DebugOptions: other
backends ignore it, and a jaxlib without it gets no options (checked once).
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax

FAST_COMPILE = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def fast_compile_options() -> dict:
    """`FAST_COMPILE` if this jaxlib accepts it (a tiny test compile), else `{}`."""
    try:
        jax.jit(lambda x: x + 1, compiler_options=FAST_COMPILE).lower(1.0).compile()
    except Exception:  # an unknown option is an INVALID_ARGUMENT XlaRuntimeError
        return {}
    return dict(FAST_COMPILE)


def fast_jit(fn):
    """`equinox.filter_jit(fn)` with `fast_compile_options()`, built on the first call (so
    that importing jaxstrain compiles nothing)."""
    jitted = None

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        nonlocal jitted
        if jitted is None:
            jitted = eqx.filter_jit(fn, compiler_options=fast_compile_options())
        return jitted(*args, **kwargs)

    return wrapper
