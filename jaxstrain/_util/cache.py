"""A persistent XLA compilation cache, so that a new process does not recompile the solvers.

Compiling one relaxation level takes seconds on a CPU (most of a cold `relax`
call); JAX can keep compiled programs on disk and reuse them in later
processes. `import jaxstrain` turns this on by default, unless the user has
configured a cache already or sets `JAXSTRAIN_COMPILATION_CACHE=0`.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

from . import programs

ENV = "JAXSTRAIN_COMPILATION_CACHE"
_OFF = ("0", "off", "false", "no", "none")


def default_cache_dir() -> Path:
    """`$XDG_CACHE_HOME/jaxstrain/xla` (`~/.cache/jaxstrain/xla` when unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "jaxstrain" / "xla"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Keep compiled XLA programs on disk, so later processes skip the compile.

    It also keeps the lowered programs of the relaxation and the mesh sampling in
    the sibling folder `<path>-programs` (`jax.export`, keyed by the source of
    jaxstrain, the library versions and the call's shapes and settings), so a new
    process skips tracing and lowering them as well (most of a warm start).

    This sets JAX's own persistent cache (`jax_compilation_cache_dir`), which
    applies to every `jax.jit` in the process, jaxstrain's or not; entries are
    keyed by the program (its operations, shapes and dtypes: float32 and float64
    programs are separate entries), the compile options, the jax version and the
    device, so a stale entry is never used. Every program is stored, however fast
    it compiles (`jax_persistent_cache_min_compile_time_secs = 0`; JAX's default
    of 1 s would leave the dozens of small programs of a command-line run to
    compile again in every process): a few kB each.

    **Arguments:**

    - `path`: cache directory; default `$XDG_CACHE_HOME/jaxstrain/xla`
      (`~/.cache/jaxstrain/xla` when unset).

    **Returns:** the directory in use, or `None` if it cannot be created (a
    read-only home, for instance: jaxstrain then works without a cache).
    """
    target = Path(path) if path is not None else default_cache_dir()
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(target))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    programs.set_directory(programs_dir(target))
    return target


def programs_dir(target: Path) -> Path:
    """Where the lowered programs (`programs.stored_jit`) of a cache in `target` are kept: a
    sibling folder (JAX's cache folder holds only its own entries)."""
    return target.with_name(target.name + "-programs")


def _enable_default() -> Path | None:
    """At import: honour `JAXSTRAIN_COMPILATION_CACHE` (`0` = off, else a directory) and never
    override a cache directory the user configured for JAX (nor, then, its thresholds)."""
    setting = os.environ.get(ENV, "").strip()
    if setting.lower() in _OFF:
        return None
    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    return enable_compilation_cache(setting or None)
