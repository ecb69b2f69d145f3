"""Timing and machine description shared by all benchmarks."""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import jax


def block(out):
    """Wait for every JAX array in a pytree (NumPy leaves are already done)."""
    for leaf in jax.tree_util.tree_leaves(out):
        if hasattr(leaf, "block_until_ready"):
            leaf.block_until_ready()
    return out


def measure(fn, *args, repeats: int = 7, min_time: float = 0.2, budget: float = 20.0,
            min_calls: int = 3) -> dict:
    """Median wall time of `fn(*args)` after one warm-up call.

    Runs at least `repeats` timed calls (and more, up to 5x, while their total
    is under `min_time` s, so tiny sizes are not one-sample noise), but stops
    after `min_calls` calls once `budget` s are spent (huge sizes).

    **Returns:** `{"median_s", "min_s", "times_s", "warmup_s"}`.
    """
    t0 = time.perf_counter()
    block(fn(*args))
    warm = time.perf_counter() - t0
    times: list[float] = []
    total = 0.0
    while True:
        t0 = time.perf_counter()
        block(fn(*args))
        dt = time.perf_counter() - t0
        times.append(dt)
        total += dt
        n = len(times)
        if n >= min_calls and total + warm > budget:
            break
        if n >= repeats and (total >= min_time or n >= 5 * repeats):
            break
    return {
        "median_s": statistics.median(times),
        "min_s": min(times),
        "times_s": times,
        "warmup_s": warm,
    }


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _git_commit() -> str | None:
    try:
        root = Path(__file__).resolve().parents[1]
        out = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, timeout=5,
        )
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def machine_info() -> dict:
    """Cores, CPU model, load, library versions and float mode of this run."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return {
        "cpu_model": _cpu_model(),
        "cores_logical": os.cpu_count(),
        "cores_usable": usable,
        "loadavg_start": list(os.getloadavg()),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "jax": _version("jax"),
        "jaxlib": _version("jaxlib"),
        "numpy": _version("numpy"),
        "scipy": _version("scipy"),
        "libigl": _version("libigl"),
        "matplotlib": _version("matplotlib"),
        "equinox": _version("equinox"),
        "lineax": _version("lineax"),
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "jax_enable_x64_default": bool(jax.config.jax_enable_x64),
        "float_modes": "float32 by default; float64 rows run inside jax.enable_x64(True)",
        "git_commit": _git_commit(),
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def row(bench: str, case: str, size: int, timing: dict, *, unit: str, precision: str = "float32",
        baseline: bool = False, **extra) -> dict:
    """One result row: `throughput = size / median_s` in `unit` (items per second)."""
    return {
        "benchmark": bench,
        "case": case,
        "precision": precision,
        "size": int(size),
        "median_s": timing["median_s"],
        "min_s": timing["min_s"],
        "repeats": len(timing["times_s"]),
        "warmup_s": timing["warmup_s"],
        "throughput": size / timing["median_s"],
        "unit": unit,
        "baseline": baseline,
        **extra,
    }


def attach_speedups(rows: list[dict], baseline_case: str, label: str, *, any_precision=False):
    """Add `speedup[label] = baseline time / row time` to rows matching the baseline's size (and precision)."""
    base = {}
    for r in rows:
        if r["case"] == baseline_case:
            base[(r["size"], None if any_precision else r["precision"])] = r["median_s"]
    for r in rows:
        t = base.get((r["size"], None if any_precision else r["precision"]))
        if t is not None and r["case"] != baseline_case:
            r.setdefault("speedup", {})[label] = t / r["median_s"]
    return rows
