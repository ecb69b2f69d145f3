"""Batch shape similarity: pairs per second, locally and on a Dask LocalCluster (2 workers).

1000 pairs (25 reference shapes x 40 targets) of tubes at the default 16 x 11
grid: cylinders of varied radius, length and twist, each through a skewed
parameterisation. Shapes are sampled to `GridSurface`s before timing, so the
figure is the relaxation of the pairs. Warm-up: a smaller call of the same chunk
size (one compile locally; on Dask, enough chunks that both workers compile), then
one timed call of all pairs (minutes on 2 cores: no repeats).
Distributed and local results are compared (`max_abs_diff_vs_local`).
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks._timing import block, row

NAME = "similarity"
PAIRS = {"full": (25, 40), "quick": (10, 20), "tiny": (2, 3)}
TARGET_S_PER_1000 = 30.0  # issue 8: 1000 pairs <= 30 s on 2 cores


def unavailable():
    import jaxstrain

    return None if hasattr(jaxstrain, "similarity_matrix") else "jaxstrain.similarity_matrix has not landed"


def tube_family(n: int, seed: int):
    """`n` tubes: radius 0.8..1.2, length 1.6..2.4, twist 0..0.6 rad, skewed parameterisations."""
    from jaxstrain import shapes

    rng = np.random.default_rng(seed)
    out = []
    for r, L, tw, a, b in rng.uniform([0.8, 1.6, 0.0, 0.0, 0.0], [1.2, 2.4, 0.6, 0.06, 0.04], (n, 5)):
        out.append(shapes.skewed(shapes.twisted_cylinder(float(r), float(L), float(tw)), float(a), float(b)))
    return out


def run(mode: str = "full", repeats: int = 3) -> list[dict]:
    import jaxstrain
    from jaxstrain._similarity._pairs import DEFAULT_GRID, as_grid_surfaces

    n_ref, n_tgt = PAIRS[mode]
    A = as_grid_surfaces(tube_family(n_ref, 0), DEFAULT_GRID)
    B = as_grid_surfaces(tube_family(n_tgt, 1), DEFAULT_GRID)
    pairs = n_ref * n_tgt
    sub = as_grid_surfaces(tube_family(2, 2), DEFAULT_GRID)

    def local(a, b):
        return jaxstrain.similarity_matrix(a, b, throw=False)

    local(sub, sub)  # compile the chunk program (every chunk has the same shape)
    t_local = _once(local, A, B)
    D_local = t_local.pop("value")
    extra = {"grid": list(DEFAULT_GRID), "pairs": pairs}
    rows = [row(NAME, "similarity_matrix local (one process, chunks of pairs)", pairs, t_local, unit="pairs/s",
                target=TARGET_S_PER_1000 * pairs / 1000, target_kind="max_s", baseline=True,
                finite=bool(np.all(np.isfinite(D_local))), **extra)]
    if mode == "tiny":
        return rows
    rows.append(_dask_row(A, B, sub, D_local, pairs, extra))
    rows[-1]["speedup"] = {"local": t_local["median_s"] / rows[-1]["median_s"]}
    return rows


def _once(fn, *args) -> dict:
    """One timed call (the program is already compiled by a smaller call of the same chunk shape)."""
    t0 = time.perf_counter()
    value = block(fn(*args))
    dt = time.perf_counter() - t0
    return {"median_s": dt, "min_s": dt, "times_s": [dt], "warmup_s": 0.0, "value": value}


def _dask_row(A, B, warm, D_local, pairs, extra):
    from distributed import Client, LocalCluster

    import jaxstrain

    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            startup = time.perf_counter() - t0

            def dist(a, b):
                return jaxstrain.similarity_matrix(a, b, client=client, throw=False)

            dist(warm, B)  # 2 x n_targets pairs: several chunks, so both workers compile
            # one timed call: a second call with the same arrays hit "lost dependencies" in
            # jaxstrain 0.1.0's Dask path (content-keyed scatter released by the previous call)
            t = _once(dist, A, B)
            D = t.pop("value")
    return row(NAME, "similarity_matrix on Dask LocalCluster (2 workers x 1 thread)", pairs, t,
               unit="pairs/s", target=TARGET_S_PER_1000 * pairs / 1000, target_kind="max_s",
               cluster_startup_s=startup,
               max_abs_diff_vs_local=float(np.max(np.abs(np.asarray(D) - np.asarray(D_local)))), **extra)
