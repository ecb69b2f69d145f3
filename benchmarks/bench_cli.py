"""Wall time of the command line on two real 3072-face LV frames, as a user runs it.

Each row is `python -m jaxstrain ...` in a fresh process, timed from outside
(interpreter start to exit), with jaxstrain's caches (compiled XLA programs and
stored lowered programs) in a temporary `XDG_CACHE_HOME`: "empty cache" starts
from an empty folder every run, "warm cache" reuses one that a first, untimed
run filled, and the "another pair" row times pairs of other frames on a cache
that 000 -> 004 filled (a batch over frames: every compiled program must be
keyed by the meshes' shapes, not by their data or the run). The floor row is `python -c "import jax.numpy"` on the same machine:
every command pays it.

The pair is frames 000 -> 004 of the bundled left-ventricle endocardium, as
the files come (two valve loops). `relax` runs with its defaults, as a user
calls it: `--holes auto` sees that the strip parameterisation's cells are too
uneven for the strip grid (the strip relaxation stops on a fold there) and
relaxes with both loops capped, on the sphere.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks._timing import row

NAME = "cli"
ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "jaxstrain" / "data" / "heart-bivme"
PAIR = ("patient1_LV_ENDOCARDIAL_000.obj", "patient1_LV_ENDOCARDIAL_004.obj")
# "other pairs": the cache filled by PAIR, each timed run a pair not run before (a batch over
# frames): programs keyed by a run's data rather than its shapes would compile again here
OTHER_PAIRS = tuple(
    (f"patient1_LV_ENDOCARDIAL_{a}.obj", f"patient1_LV_ENDOCARDIAL_{b}.obj")
    for a, b in (("004", "008"), ("012", "016"), ("020", "000"))
)
# the shipped cycle's 22 frames (005, 010 and 014 are not shipped), for `track`
CYCLE = (0, 1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 13, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24)
TARGET_S = {("relax", "warm"): 3.0, ("relax", "other"): 3.0, ("relax", "empty"): 8.0, ("strain", "warm"): 2.0,  # issue 18
            ("track", "empty"): 60.0}  # issue 28


def _env(cache: str) -> dict:
    dropped = ("JAX_COMPILATION_CACHE_DIR", "JAXSTRAIN_COMPILATION_CACHE", "PYTHONDONTWRITEBYTECODE")
    env = {k: v for k, v in os.environ.items() if k not in dropped}
    env["XDG_CACHE_HOME"] = cache
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env["MPLBACKEND"] = "Agg"
    return env


def _command(cmd: str, out_dir: str, pair=PAIR) -> list[str]:
    a, b = (str(DATA / name) for name in pair)
    if cmd == "relax":
        return [sys.executable, "-m", "jaxstrain", "relax", a, b, "-o", f"{out_dir}/r.npz", "--no-figure", "--overwrite"]
    if cmd == "track":  # the whole beat, as the user runs it: curves, CSV and figure
        frames = [str(DATA / f"patient1_LV_ENDOCARDIAL_{k:03d}.obj") for k in CYCLE]
        return [sys.executable, "-m", "jaxstrain", "track", *frames, "-o", f"{out_dir}/t.npz", "--csv",
                f"{out_dir}/t.csv", "--figure", f"{out_dir}/t.png", "--periodic", "--times", *map(str, CYCLE),
                "--period", "25", "--overwrite", "--no-progress"]
    if cmd == "strain":
        return [sys.executable, "-m", "jaxstrain", "strain", a, b, "-o", f"{out_dir}/s.vtk", "--overwrite"]
    return [sys.executable, "-c", "import jax.numpy"]


def _once(args: list[str], env: dict) -> tuple[float, float]:
    """(wall, user + system CPU of the child) seconds of one run."""
    before = os.times()
    t0 = time.perf_counter()
    out = subprocess.run(args, env=env, capture_output=True, text=True, cwd=ROOT, timeout=600)
    wall = time.perf_counter() - t0
    after = os.times()
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(args[2:4])} failed ({out.returncode}):\n{out.stderr[-2000:]}")
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    return wall, cpu


def _timed(cmd: str, cache_mode: str, repeats: int) -> tuple[list[float], list[float]]:
    walls, cpus = [], []
    with tempfile.TemporaryDirectory(prefix="jaxstrain-bench-cli-") as tmp:
        warm_cache = os.path.join(tmp, "warm")
        if cache_mode != "empty":
            _once(_command(cmd, tmp), _env(warm_cache))  # fills the cache, untimed
        for k in range(repeats):
            cache = os.path.join(tmp, f"empty{k}") if cache_mode == "empty" else warm_cache
            pair = OTHER_PAIRS[k % len(OTHER_PAIRS)] if cache_mode == "other" else PAIR
            wall, cpu = _once(_command(cmd, tmp, pair), _env(cache))
            walls.append(wall)
            cpus.append(cpu)
    return walls, cpus


def run(mode: str = "full", repeats: int = 7) -> list[dict]:
    """Rows: the import floor, `strain` (warm, empty cache), `relax` (warm, another pair on the
    warm cache, empty cache), and in full mode `track` of the shipped cycle (empty cache, once)."""
    n = 1 if mode == "tiny" else (2 if mode == "quick" else 3)
    cases = [("import", "warm"), ("strain", "warm"), ("relax", "warm")]
    if mode != "tiny":
        cases += [("relax", "other"), ("strain", "empty"), ("relax", "empty")]
    if mode == "full":
        cases += [("track", "empty")]
    rows = []
    for cmd, cache_mode in cases:
        walls, cpus = _timed(cmd, cache_mode, 1 if cmd == "track" else n)  # track: ~1 min a run
        timing = {"median_s": statistics.median(walls), "min_s": min(walls), "times_s": walls, "warmup_s": 0.0}
        label = ("python -c 'import jax.numpy' (the floor of every command)" if cmd == "import" else
                 "jaxstrain track, the shipped LV cycle (22 frames, --periodic, CSV and figure; empty cache)"
                 if cmd == "track" else
                 f"jaxstrain {cmd} LV 000 -> 004, 3072 faces{', --no-figure' if cmd == 'relax' else ''} "
                 f"({cache_mode} cache)" if cache_mode != "other" else
                 "jaxstrain relax, another LV pair each run (004 -> 008, 012 -> 016, 020 -> 000), "
                 "--no-figure (cache warmed by 000 -> 004)")
        rows.append(row(NAME, label, 3072, timing, unit="faces/s", baseline=cmd == "import",
                        target=TARGET_S.get((cmd, cache_mode)), target_kind="max_s", plot=False,
                        cpu_s=statistics.median(cpus)))
    floor = rows[0]["median_s"]
    for r in rows[1:]:
        r["speedup"] = {"import floor (time ratio)": floor / r["median_s"]}
    return rows
