"""What the relaxation optimises against the template's correspondence, over the shipped LV cycle
(issues 26 and 28: "distance from the template" is the accuracy measure of the heart rows).

For every frame k of the cycle, pair 000 -> k, three maps on the relaxation's own grid and
measure (`RelaxResult.history`: the mean strain energy and the strain variation, the mean
squared deviation of E1, E2 from their neighbours' means, the quantity the relaxation removes):

- the template's correspondence (vertex i of frame 000 <-> vertex i of frame k, the biv-me model
  fit): the start of the relaxation of the shipped frames, `history` entry 0;
- the default relaxation of the shipped frames (one template, started at its correspondence):
  the least variation it reached, and its median distance from the template;
- the default relaxation of frame k meshed anew (`bench_sphere.remeshed_lv_pair`: loop
  subdivision + edge collapse, vertices permuted, moved rigidly; started from the alignment's
  closest points): the same two numbers.

If the template's correspondence were what the method converges to, its variation would be the
least of the three. The row reports how much more it varies than either relaxed map, and in how
many frames the re-meshed relaxation stops at a map that varies more than the one relaxed from
the template's correspondence (a start-dependent stop, which the distance then mirrors).
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from benchmarks._timing import row

NAME = "objective"


def _frame_row(ref, k, nv):
    import jaxstrain as js
    from benchmarks.bench_cycle import _frame, _surface
    from benchmarks.bench_sphere import remeshed_lv_pair

    Vk, Fk = _frame(k)
    dfm = _surface(Vk, Fk)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        start = js.relax(ref, dfm, max_iterations=1, throw=False)  # entry 0: the template's map
        same = js.relax(ref, dfm, throw=False)
        _, (V, F), truth = remeshed_lv_pair(k)
        dm = _surface(V, F)
        anew = js.relax(ref, dm, throw=False)

    def dist(res, surface, target):
        xyz = np.asarray(js.transfer_correspondence(ref, surface, res).xyz, float)[:nv]
        return float(np.median(np.linalg.norm(xyz - target, axis=1)))

    def least(res):
        return float(np.nanmin(np.asarray(res.history.variation)))

    return dict(
        frame=k,
        template_energy=float(np.asarray(start.history.energy)[0]),
        template_variation=float(np.asarray(start.history.variation)[0]),
        same_result=int(same.result), same_variation=least(same),
        same_distance_mm=dist(same, dfm, np.asarray(Vk, float)[:nv]),
        remeshed_result=int(anew.result), remeshed_variation=least(anew),
        remeshed_distance_mm=dist(anew, dm, truth),
    )


def run(mode: str = "full", repeats: int = 3) -> list[dict]:
    from benchmarks.bench_cycle import _frame, _surface
    from benchmarks.bench_sphere import shipped_frames

    if mode == "tiny":
        return []
    frames = shipped_frames() if mode == "full" else [8, 18]
    V0, F0 = _frame(0)
    ref = _surface(V0, F0)
    t0 = time.perf_counter()
    per = [_frame_row(ref, k, len(V0)) for k in frames]
    total = time.perf_counter() - t0
    for p in per:
        print(f"  frame {p['frame']:3d}: variation template {p['template_variation']:.2e}, relaxed "
              f"{p['same_variation']:.2e} ({p['same_distance_mm']:.2f} mm), re-meshed "
              f"{p['remeshed_variation']:.2e} ({p['remeshed_distance_mm']:.2f} mm)")
    over_same = [p["template_variation"] / p["same_variation"] for p in per]
    over_anew = [p["template_variation"] / p["remeshed_variation"] for p in per]
    worse = [p["frame"] for p in per if p["remeshed_variation"] > 1.1 * p["same_variation"]]
    timing = dict(median_s=total, min_s=total, times_s=[total], warmup_s=total)
    return [row(
        NAME, f"strain variation of the template's correspondence against the relaxed maps, LV cycle "
        f"000 -> k ({len(per)} frames; three relaxations per frame, cold)", len(per), timing,
        unit="frames/s", frames=per,
        template_over_relaxed_min=float(min(over_same)), template_over_relaxed_median=float(np.median(over_same)),
        template_over_remeshed_min=float(min(over_anew)), template_over_remeshed_median=float(np.median(over_anew)),
        remeshed_above_relaxed_frames=worse,
    )]
