"""The shipped LV cycle through the library with default calls (issue 26): every pair 000 -> k and
k -> 000 of the six bundled frames, `relax(MeshSurface(V0, F0), MeshSurface(Vk, Fk))` (the raw
two-valve tubes are capped and relaxed on the sphere, `MeshSurface(holes="auto")`). Each row
gives the result code, iterations and the warm time of the relaxation (parameterisation
excluded). The `remeshed` rows re-mesh the deformed frame (loop subdivision + edge collapse),
permute its vertices and move it rigidly, and report the median distance of the relaxed
correspondence from the template's (vertex i <-> vertex i) against the closest-point baseline.
"""

from __future__ import annotations

import warnings

import numpy as np

from benchmarks._timing import measure, row

NAME = "cycle"
FRAMES = {"full": (4, 8, 12, 16, 20), "quick": (8,), "tiny": (8,)}


def _frame(k):
    from importlib.resources import files

    import jaxstrain

    return jaxstrain.read_mesh(str(files("jaxstrain") / "data" / "heart-bivme" / f"patient1_LV_ENDOCARDIAL_{k:03d}.obj"))


def _surface(V, F):
    import jaxstrain

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the capping's one line
        return jaxstrain.MeshSurface(V, F)


def _template_error(ref, dfm, result, V_true, home):
    import jaxstrain

    corr = jaxstrain.transfer_correspondence(ref, dfm, result)
    return float(np.median(np.linalg.norm(home(np.asarray(corr.xyz, np.float64)) - V_true, axis=1)))


def closest_point_error(V0, V_home, F, V_true):
    """The closest-point baseline (mm): the median distance from the template's position of each
    reference vertex's closest point on the deformed mesh placed by the true motion."""
    import igl

    _, _, cp = igl.point_mesh_squared_distance(np.asarray(V0, float), np.asarray(V_home, float), np.asarray(F, np.int64))
    return float(np.median(np.linalg.norm(cp - np.asarray(V_true, float), axis=1)))


def _case(a, b, remeshed, repeats):
    import jaxstrain

    V0, F0 = _frame(a)
    V1, F1 = _frame(b)
    if remeshed:
        from tests.align_cases import remesh, scramble

        Vd, Fd = remesh(V1, F1)
        Vm, Fm, Vh, home = scramble(Vd, Fd, np.random.default_rng(0))
    else:
        Vm, Fm, Vh, home = V1, F1, V1, (lambda X: X)
    ref, dfm = _surface(V0, F0), _surface(Vm, Fm)
    result = jaxstrain.relax(ref, dfm, throw=False)
    # at least 7 timed calls: the first ones after the compilation can run several times slower
    # (bench_sequence's pair), and a median of 3 took one
    timing = measure(lambda: jaxstrain.relax(ref, dfm, throw=False), repeats=max(repeats, 7), budget=30.0)
    extra = dict(result=int(result.result), converged=bool(result.converged), iterations=list(result.iterations),
                 domain=ref.domain, faces=int(len(F0)))
    if remeshed:
        extra.update(median_error_mm=_template_error(ref, dfm, result, V1, home), closest_point_mm=closest_point_error(V0, Vh, Fm, V1))
        extra["error_ratio"] = extra["median_error_mm"] / extra["closest_point_mm"]
    name = f"LV {a:03d}->{b:03d}" + (" remeshed" if remeshed else "")
    return row(NAME, name, len(F0), timing, unit="faces/s", **extra)


def run(mode: str = "full", repeats: int = 3) -> list[dict]:
    rows = []
    for k in FRAMES[mode]:
        for a, b in ((0, k), (k, 0)):
            for remeshed in (False, True):
                rows.append(_case(a, b, remeshed, min(repeats, 3)))
                r = rows[-1]
                print(f"  {r['case']}: result {r['result']} iterations {r['iterations']} "
                      f"{r['median_s']:.2f} s" + (f", error {r['median_error_mm']:.2f} mm vs closest "
                      f"{r['closest_point_mm']:.2f} mm" if remeshed else ""), flush=True)
    return rows
