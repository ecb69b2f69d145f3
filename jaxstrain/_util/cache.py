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

ENV = "JAXSTRAIN_COMPILATION_CACHE"
_OFF = ("0", "off", "false", "no", "none")


def default_cache_dir() -> Path:
    """`$XDG_CACHE_HOME/jaxstrain/xla` (`~/.cache/jaxstrain/xla` when unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "jaxstrain" / "xla"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Keep compiled XLA programs on disk, so later processes skip the compile.

    This sets JAX's own persistent cache (`jax_compilation_cache_dir`), which
    applies to every `jax.jit` in the process, jaxstrain's or not; entries are
    keyed by the program, the jax version and the device, so a stale entry is
    never used. Programs that compile in under a second are not stored.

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
    return target


def _enable_default() -> Path | None:
    """At import: honour `JAXSTRAIN_COMPILATION_CACHE` (`0` = off, else a directory) and never
    override a cache directory the user configured for JAX."""
    setting = os.environ.get(ENV, "").strip()
    if setting.lower() in _OFF:
        return None
    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    return enable_compilation_cache(setting or None)
