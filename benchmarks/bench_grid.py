"""Grid-point strain: the three jaxstrain evaluators vs a vectorised NumPy `neighbors` evaluator."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._timing import attach_speedups, measure, row
from benchmarks.numpy_strain import numpy_grid_strain
from benchmarks.problems import grid_points, grid_surfaces

NAME = "grid_strain"
TARGET = {("paper", "float32"): 5e6}  # points/s, issue 2: the evaluator on given sample points
FULL = (1_000, 10_000, 100_000, 200_000, 1_000_000)
PAPER_TARGET_SIZES = (200_000, 1_000_000)  # issue 18: >= 5 M points/s at both, device or NumPy arrays
QUICK = (1_000, 10_000)
TINY = (100,)
METHODS = ("analytic", "neighbors", "paper")


def _one_precision(sizes, precision, repeats, methods=METHODS):
    import jaxstrain
    from jaxstrain._strain import _paper_kernel as _paper_kernel
    from jaxstrain._strain._evaluate import _sample_jit, _strain, _strain_from_points

    dtype = np.float32 if precision == "float32" else np.float64
    (ref, dfm), (f, g) = grid_surfaces()
    rows = []
    for n in sizes:
        st = grid_points(n, dtype)
        st_dev = jnp.asarray(st)
        kw = {"unit": "points/s", "precision": precision}
        for method in methods:  # one jitted program each; `paper` here is its JAX formulation
            case = f"jaxstrain {method} (jit)" if method != "paper" else "jaxstrain paper, JAX formulation (jit, as under a trace)"
            rows.append(row(NAME, case, len(st), measure(_strain, ref, dfm, st_dev, method, None, 8, repeats=repeats), **kw))
        # the sampling alone: 2 x 9 surface points (and 2 Jacobians) per grid point
        t = measure(_sample_jit, ref, dfm, st_dev, None, 8, repeats=repeats)
        rows.append(row(NAME, "sampling alone (sample_circle's program, 2 x 9 surface points)", len(st), t, **kw))
        # the evaluators alone, on precomputed sample points; `neighbors` here is the cost of
        # reading the points and writing the field
        pts = jax.block_until_ready(_sample_jit(ref, dfm, st_dev, None, 8))
        for method in [m for m in methods if m != "analytic"]:
            case = f"jaxstrain {method} on sample points (strain_from_points)" if method != "paper" else (
                "jaxstrain paper, JAX formulation, on sample points (jit)")
            rows.append(row(NAME, case, len(st), measure(_strain_from_points, *pts, method, repeats=repeats), **kw))
        if "paper" in methods and _paper_kernel.available():  # the public functions: the compiled loop
            # what a user calls: the points from the public sample_circle, as device arrays and
            # as NumPy arrays (np.array copies: not views of the device arrays)
            user = jax.block_until_ready(jaxstrain.sample_circle(ref, dfm, st_dev))
            host = [np.array(x) for x in user]
            t = measure(_paper_kernel.host_paper_F, *host, repeats=repeats)
            rows.append(row(NAME, "paper compiled loop alone, F only (NumPy in and out)", len(st), t, **kw))
            goal = TARGET.get(("paper", precision)) if n in PAPER_TARGET_SIZES else None
            t = measure(jaxstrain.strain_from_points, *user, "paper", repeats=repeats)
            rows.append(row(NAME, "jaxstrain.strain_from_points(..., 'paper') (public, device arrays from sample_circle)",
                            len(st), t, target=goal, **kw))
            t = measure(jaxstrain.strain_from_points, *host, "paper", repeats=repeats)
            rows.append(row(NAME, "jaxstrain.strain_from_points(..., 'paper') (public, NumPy arrays)",
                            len(st), t, target=goal, **kw))
            t = measure(jaxstrain.strain, ref, dfm, st_dev, "paper", repeats=repeats)
            rows.append(row(NAME, "jaxstrain.strain(..., 'paper') (public: checks, sampling, compiled loop)",
                            len(st), t, **kw))
        t = measure(numpy_grid_strain, f, g, st, repeats=repeats)
        err = np.abs(numpy_grid_strain(f, g, st)["E1"]
                     - np.asarray(_strain(ref, dfm, st_dev, "neighbors", None, 8).E1)).max()
        rows.append(row(NAME, "numpy neighbors (vectorised)", len(st), t, baseline=True,
                        max_abs_diff_E=float(err), **kw))
    return rows


def run(mode: str = "full", repeats: int = 7) -> list[dict]:
    """Rows for float32 and float64 at the sizes of `mode` ("full", "quick"; "tiny": float32 only)."""
    sizes = {"full": FULL, "quick": QUICK, "tiny": TINY}[mode]
    # the smoke test ("tiny") skips the slow compiles: paper evaluator, float64
    rows = _one_precision(sizes, "float32", repeats, METHODS if mode != "tiny" else METHODS[:2])
    if mode != "tiny":
        with jax.enable_x64(True):
            rows += _one_precision(sizes, "float64", repeats)
    return attach_speedups(rows, "numpy neighbors (vectorised)", "numpy")
