"""One relaxation run in a fresh process (cold time, warm median, peak RSS): `python -m benchmarks._relax_worker SPEC`.

`SPEC` is JSON: `impl` ("jax" or "numpy"), `ns`, `nt`, and for jax `levels`,
`max_iterations`, `repeats`, `budget`; for numpy `iterations` (fixed count) and
`tikhonov`. Prints one line `RESULT {json}`.
"""

from __future__ import annotations

import json
import resource
import sys
import time

from benchmarks.problems import AXIAL, RADIAL

E1_EXACT = (RADIAL**2 - 1) / 2  # the stretched cylinder's principal strains
E2_EXACT = (AXIAL**2 - 1) / 2


def _uniformity(E1, E2) -> float:
    import numpy as np

    return float(max(np.abs(np.asarray(E1) - E1_EXACT).max(), np.abs(np.asarray(E2) - E2_EXACT).max()))


def run_jax(spec: dict) -> dict:
    t0 = time.perf_counter()
    import jaxstrain
    from benchmarks._timing import block, measure
    from benchmarks.problems import grid_surfaces

    t_import = time.perf_counter() - t0
    (ref, dfm), _ = grid_surfaces()

    def call():
        return jaxstrain.relax(ref, dfm, grid=(spec["ns"], spec["nt"]), levels=spec.get("levels", 1),
                               max_iterations=spec.get("max_iterations", 200), throw=False)

    t1 = time.perf_counter()
    res = block(call())
    first = time.perf_counter() - t1
    if first > spec.get("skip_warm_after", float("inf")):  # huge sizes: report the first call only
        timing = {"median_s": first, "min_s": first, "times_s": [first], "warmup_s": 0.0}
    else:
        timing = measure(call, repeats=spec.get("repeats", 5), budget=spec.get("budget", 20.0),
                         min_calls=spec.get("min_calls", 3))
    return {"import_s": t_import, "first_call_s": first, "timing": timing,
            "warm": first <= spec.get("skip_warm_after", float("inf")),
            "iterations": list(res.iterations), "converged": bool(res.converged),
            "uniformity": _uniformity(res.strain_after.E1, res.strain_after.E2),
            "energy_before": float(res.history.energy[0]), "energy_after": float(res.history.energy[-1])}


def run_numpy(spec: dict) -> dict:
    from benchmarks.problems import AXIAL, RADIAL, np_cylinder, np_skewed
    from benchmarks.scipy_relax import NumpyRelax

    R = NumpyRelax(np_cylinder(1.0, 2.0), np_skewed(np_cylinder(RADIAL, 2.0 * AXIAL)), spec["ns"], spec["nt"],
                   tikhonov=spec.get("tikhonov", 1e-3))
    t0 = time.perf_counter()
    _, info = R.run(fixed_iterations=spec.get("iterations"), max_iterations=spec.get("max_iterations", 200))
    dt = time.perf_counter() - t0
    return {"time_s": dt, "iterations": info["iterations"], "uniformity": _uniformity(info["E1"], info["E2"])}


def peak_rss_mb() -> float:
    """This process's peak resident memory. `/proc/self/status` VmHWM where there is one: on
    Linux `ru_maxrss` survives `exec`, so a worker started by a big parent reported the
    parent's peak (measured: 3468 MB for a 24x20 relaxation)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv=None) -> int:
    spec = json.loads((argv or sys.argv[1:])[0])
    out = run_jax(spec) if spec["impl"] == "jax" else run_numpy(spec)
    out["maxrss_mb"] = peak_rss_mb()
    print("RESULT " + json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
