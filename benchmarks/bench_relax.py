"""Relaxation: paper scale vs the paper's reported times and a NumPy/SciPy version of the same iteration; scaling.

Problem (paper Fig. 8/9 setting): a cylinder (R 1, L 2) mapped to itself
stretched 1.2 radially and 0.9 axially, through a smooth skew of the
parameterisation that vanishes on both rings; rings slide. The relaxed strain
should be uniform at E1 = 0.22, E2 = -0.095 ("uniformity" = max deviation).
Each size runs in a fresh subprocess (`benchmarks._relax_worker`) so that its
peak RSS (`ru_maxrss`) and first-call (compile) time are its own.
"""

from __future__ import annotations

import inspect
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

NAME = "relax"
ROOT = Path(__file__).resolve().parents[1]
PAPER_S = {480: 180.0, 1000: 840.0}  # paper: 480 vertices 3 min, 1000 vertices 14 min (MATLAB)
PAPER_GRID = (24, 20)
TUBE_GRID = (40, 25)
SCALING_FULL = (32, 100, 316, 1000)  # square grids: 10^3 .. 10^6 points
SCALING_QUICK = (32, 100)
NUMPY_MAX_POINTS = {"full": 100_000, "quick": 10_000, "tiny": 1_000}
COLD = """
import time; t0 = time.perf_counter()
import jaxstrain
from jaxstrain import shapes
ref = shapes.cylinder(1.0, 2.0)
dfm = shapes.skewed(shapes.cylinder(1.2, 1.8), 0.08, 0.05)
r = jaxstrain.relax(ref, dfm, grid=(24, 20), throw=False)
r.phi.block_until_ready()
print("INSIDE", time.perf_counter() - t0, sum(r.iterations))
"""


def unavailable():
    import jaxstrain

    return None if hasattr(jaxstrain, "relax") else "jaxstrain.relax has not landed"


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["JAXSTRAIN_COMPILATION_CACHE"] = "0"  # workers' "first call" includes the compile
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    return env


def worker(spec: dict, timeout: float = 900) -> dict:
    """Run one spec in a fresh process; returns its RESULT dict."""
    out = subprocess.run([sys.executable, "-m", "benchmarks._relax_worker", json.dumps(spec)],
                         capture_output=True, text=True, cwd=ROOT, env=_env(), timeout=timeout)
    for line in out.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"relax worker failed ({spec}):\n{out.stderr[-2000:]}")


def _timing(median, times=None, warm=0.0):
    times = times or [median]
    return {"median_s": median, "min_s": min(times), "times_s": times, "warmup_s": warm}


def _row(case, size, timing, unit="grid points/s", **extra):
    from benchmarks._timing import row

    return row(NAME, case, size, timing, unit=unit, plot=False, **extra)


def cold_start(repeats: int, cache_dir: str) -> dict:
    """Wall time of a fresh `python -c "import jaxstrain; relax(...)"` (interpreter start to result),
    with jaxstrain's persistent compilation cache in `cache_dir`."""
    times, inside = [], []
    env = _env()
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env["JAXSTRAIN_COMPILATION_CACHE"] = cache_dir
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", COLD], capture_output=True, text=True, env=env,
                             cwd=ROOT, timeout=300)
        times.append(time.perf_counter() - t0)
        line = [x for x in out.stdout.splitlines() if x.startswith("INSIDE")]
        if not line:
            raise RuntimeError(f"cold run failed:\n{out.stderr[-2000:]}")
        inside.append(float(line[0].split()[1]))
    return {"times": times, "inside": inside}


def _paper_case(label, grid, paper_s, repeats, tik, mode):
    ns, nt = grid
    n = ns * nt
    j = worker({"impl": "jax", "ns": ns, "nt": nt, "repeats": repeats})
    iters = sum(j["iterations"])
    rows = [_row(f"jaxstrain.relax warm, {label} {ns}x{nt}", n, j["timing"],
                 target=0.1 if grid == PAPER_GRID else None, target_kind="max_s",
                 iterations=iters, converged=j["converged"], uniformity=j["uniformity"],
                 first_call_s=j["first_call_s"], maxrss_mb=j["maxrss_mb"],
                 speedup={f"paper reported {paper_s:.0f} s": paper_s / j["timing"]["median_s"]})]
    nrep = 1 if mode == "quick" else 3
    same = [worker({"impl": "numpy", "ns": ns, "nt": nt, "iterations": iters, "tikhonov": tik})
            for _ in range(nrep)]
    t_same = statistics.median(x["time_s"] for x in same)
    rows.append(_row(f"numpy/scipy same {iters} iterations, {label} {ns}x{nt}", n,
                     _timing(t_same, [x["time_s"] for x in same]), baseline=True,
                     iterations=iters, uniformity=same[0]["uniformity"], maxrss_mb=same[0]["maxrss_mb"]))
    rows[0]["speedup"]["numpy/scipy"] = t_same / j["timing"]["median_s"]
    own = worker({"impl": "numpy", "ns": ns, "nt": nt, "tikhonov": tik})
    rows.append(_row(f"numpy/scipy to tolerance, {label} {ns}x{nt}", n, _timing(own["time_s"]),
                     baseline=True, iterations=own["iterations"], uniformity=own["uniformity"],
                     maxrss_mb=own["maxrss_mb"]))
    return rows


def _scaling(sides, mode, tik):
    rows, per_it = [], []
    for side in sides:
        n = side * side
        big = n >= 100_000
        spec = {"impl": "jax", "ns": side, "nt": side, "levels": 1, "max_iterations": 5 if big else 20,
                "repeats": 1 if big else 3, "min_calls": 1, "budget": 5.0}
        j = worker(spec)
        it = sum(j["iterations"])
        t_it = j["timing"]["median_s"] / it
        per_it.append((n, t_it))
        rows.append(_row("jaxstrain.relax per iteration (levels=1)", n, _timing(t_it),
                         iterations=it, total_s=j["timing"]["median_s"], first_call_s=j["first_call_s"],
                         maxrss_mb=j["maxrss_mb"], uniformity=j["uniformity"]))
        if n <= NUMPY_MAX_POINTS[mode]:
            k = 3
            nres = worker({"impl": "numpy", "ns": side, "nt": side, "iterations": k, "tikhonov": tik})
            rows.append(_row("numpy/scipy per iteration", n, _timing(nres["time_s"] / k), baseline=True,
                             iterations=k, maxrss_mb=nres["maxrss_mb"]))
    for r in rows:
        r["benchmark"], r["plot"], r["unit"] = "relax_scaling", True, "point-iterations/s"
    x, y = np.log([p[0] for p in per_it]), np.log([p[1] for p in per_it])
    slope = float(np.polyfit(x, y, 1)[0]) if len(per_it) > 1 else math.nan
    for r in rows:
        if not r["baseline"]:
            r["loglog_slope"] = slope
    return rows


NOTES: list[str] = []  # parts that failed (the suite records them; the other rows are kept)


def _guarded(fn, *args):
    try:
        return fn(*args)
    except Exception as exc:  # a timeout at 10^6 must not lose the other rows
        NOTES.append(f"{fn.__name__}: {type(exc).__name__}: {str(exc)[-300:]}")
        return []


def _million(mode):
    if mode != "full":
        return []
    j = worker({"impl": "jax", "ns": 1000, "nt": 1000, "levels": 5, "max_iterations": 200,
                "repeats": 1, "min_calls": 1, "budget": 1.0, "skip_warm_after": 120.0}, timeout=900)
    warm = "warm" if j["warm"] else "first call incl. compile"
    return [_row(f"jaxstrain.relax 1000x1000, levels=5, to tolerance ({warm})", 10**6, j["timing"],
                 target=60.0,
                 target_kind="max_s", iterations=j["iterations"], converged=j["converged"],
                 uniformity=j["uniformity"], first_call_s=j["first_call_s"], maxrss_mb=j["maxrss_mb"])]


def run(mode: str = "full", repeats: int = 7) -> list[dict]:
    """Paper-scale rows, cold start, scaling (and 10^6 to tolerance in full mode)."""
    import jaxstrain
    from benchmarks._timing import attach_speedups

    tik = inspect.signature(jaxstrain.relax).parameters["tikhonov"].default
    if mode == "tiny":
        return _scaling((8,), "tiny", tik)
    NOTES.clear()
    rows = _guarded(_paper_case, "paper", PAPER_GRID, PAPER_S[480], repeats, tik, mode)
    rows += _guarded(_paper_case, "tube ~1000 points", TUBE_GRID, PAPER_S[1000], repeats, tik, mode)
    rows += _guarded(_cold_row, mode)
    rows += _guarded(_scaling, SCALING_FULL if mode == "full" else SCALING_QUICK, mode, tik)
    attach_speedups(rows, "numpy/scipy per iteration", "numpy/scipy")
    rows += _guarded(_million, mode)
    return rows


def _cold_row(mode):
    """Cold start twice: a first-ever run (empty compilation cache: every solver compiles) and a
    new process after it (the persistent cache that `import jaxstrain` enables is warm)."""
    rows = []
    for label, warm in (("empty compilation cache", False), ("warm compilation cache", True)):
        times, inside = [], []
        for _ in range(1 if mode == "quick" else 3):
            with tempfile.TemporaryDirectory() as tmp:
                if warm:
                    cold_start(1, tmp)
                got = cold_start(1, tmp)
            times += got["times"]
            inside += got["inside"]
        rows.append(_row(f"jaxstrain.relax cold (fresh python -c, {label}), paper 24x20", 480,
                         _timing(statistics.median(times), times), target=5.0,
                         target_kind="max_s", inside_process_s=inside))
    return rows
