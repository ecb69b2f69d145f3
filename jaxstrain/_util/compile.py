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

import jax

from .mode import in_trace, one_shot, set_one_shot  # noqa: F401 - set_one_shot re-exported
from .programs import stored_jit

FAST_COMPILE = {"xla_cpu_use_fusion_emitters": False}
# A one-shot process (the command line) compiles most of what it runs once: there the relaxation
# programs compile at LLVM level 1 (measured, 2 cores, 24x20 level program: 6.9 -> 4.5 s of
# compile, 8.2 -> 9.5-10.2 ms a run) and the small glue programs (mesh sampling, transfer, maps)
# at level 0 with the classic emitters (0.6 -> 0.12 s of compile each, ~10 ms slower a run on
# the 1572-vertex heart frames).
ONE_SHOT_RELAX = {"xla_backend_optimization_level": 1}
ONE_SHOT_GLUE = {"xla_cpu_use_fusion_emitters": False, "xla_backend_optimization_level": 0}
@functools.cache
def _accepted(options: tuple) -> bool:
    """Whether this jaxlib accepts the options (a tiny test compile; unknown options fail)."""
    try:
        jax.jit(lambda x: x + 1, compiler_options=dict(options)).lower(1.0).compile()
    except Exception:  # an unknown option is an INVALID_ARGUMENT XlaRuntimeError
        return False
    return True


def _if_accepted(options: dict) -> dict:
    every = {**FAST_COMPILE, **ONE_SHOT_RELAX, **ONE_SHOT_GLUE}
    if _accepted(tuple(sorted(every.items()))):  # one test compile a process when all are known
        return dict(options)
    return dict(options) if _accepted(tuple(sorted(options.items()))) else {}


def fast_compile_options() -> dict:
    """`FAST_COMPILE` if this jaxlib accepts it, plus `ONE_SHOT_RELAX` in a one-shot process."""
    opts = _if_accepted(FAST_COMPILE)
    if one_shot():
        opts.update(_if_accepted(ONE_SHOT_RELAX))
    return opts


def glue_compile_options() -> dict:
    """No options, or `ONE_SHOT_GLUE` in a one-shot process (see `set_one_shot`)."""
    return _if_accepted(ONE_SHOT_GLUE) if one_shot() else {}


def fast_jit(fn):
    """`equinox.filter_jit(fn)` with `fast_compile_options()` (built on the first call, so that
    importing jaxstrain compiles nothing), whose lowered programs are kept on disk next to the
    compilation cache (`programs.stored_jit`: a new process skips tracing and lowering too).
    Under a trace it is inlined (compiler options apply to top-level programs only)."""
    return stored_jit(fn, compiler_options=fast_compile_options)


def glue_jit(fn):
    """`jax.jit(fn)`, compiled with `glue_compile_options()` in a one-shot process (outside a
    trace: compiler options apply to top-level programs only)."""
    plain = jax.jit(fn)
    quick = {}

    @functools.wraps(fn)
    def wrapper(*args):
        if not one_shot() or in_trace() or any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(args)):
            return plain(*args)
        if "jit" not in quick:
            quick["jit"] = jax.jit(fn, compiler_options=glue_compile_options() or None)
        return quick["jit"](*args)

    return wrapper
