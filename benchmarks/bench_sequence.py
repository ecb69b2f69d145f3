"""The shipped LV cycle tracked (issue 28): `jaxstrain.track` of the 22 bundled frames of one
template, periodic, every method. Each row: per-frame result codes and iterations, the per-frame
median distance from the template's correspondence (vertex i <-> vertex i), the cycle closure,
the temporal smoothness of the trajectories (`Track.smoothness`, with the template's own for
comparison), the warm total time, and the warm time of one pair
(`relax(ref, ref.with_input_vertices(V_k))`, 000 -> 008) for the ratio total / pair.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from benchmarks._timing import measure, row

NAME = "sequence"
FRAMES = (0, 1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 13, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24)
METHODS = {"full": ("direct", "direct-warm", "frame-to-frame", "blend"), "quick": ("direct",), "tiny": ("direct",)}


def _meshes():
    from importlib.resources import files

    import jaxstrain

    heart = files("jaxstrain") / "data" / "heart-bivme"
    return [jaxstrain.read_mesh(str(heart / f"patient1_LV_ENDOCARDIAL_{k:03d}.obj")) for k in FRAMES]


def _pair_seconds(meshes, repeats):
    import jaxstrain

    ref = jaxstrain.MeshSurface(*meshes[0])
    dfm = ref.with_input_vertices(meshes[FRAMES.index(8)][0])
    # at least 7 timed calls: the first ones after the compilation run slower (0.46 and 0.24 s
    # against 0.11 s, measured), and a median of 3 took the second
    return measure(lambda: jaxstrain.relax(ref, dfm, throw=False), repeats=max(repeats, 7), budget=30.0)["median_s"]


def _case(meshes, method, pair_s):
    import jaxstrain

    def run():
        return jaxstrain.track(meshes, times=FRAMES, periodic=True, period=25, method=method)

    t0 = time.perf_counter()
    run()  # warm-up: every program compiled
    warm = time.perf_counter() - t0
    t0 = time.perf_counter()
    tr = run()
    total = time.perf_counter() - t0
    truth = np.stack([V for V, _ in meshes])
    err = np.median(np.linalg.norm(tr.vertex_xyz - truth, axis=-1), axis=1)
    timing = {"median_s": total, "min_s": total, "times_s": [total], "warmup_s": warm}
    extra = dict(
        method=method, frames=len(FRAMES), result=tr.result.tolist(), iterations=tr.iterations.tolist(),
        all_converged=tr.all_converged, median_error_mm=err.round(3).tolist(), max_frame_error_mm=float(err.max()),
        closure_mm=tr.closure, closure_max_mm=tr.closure_max, smoothness_mm=tr.smoothness,
        template_smoothness_mm=_template_smoothness(truth, tr),
        error_smoothness_mm=_template_smoothness(tr.vertex_xyz - truth, tr), pair_s=pair_s, ratio_to_pair=total / pair_s,
    )
    return row(NAME, f"LV cycle {method}", len(FRAMES), timing, unit="frames/s", **extra), tr


def _template_smoothness(truth, tr):
    """`Track.smoothness` of other trajectories (the template's own, or the tracked minus the
    template's: the jitter the tracking adds) at the track's times."""
    from jaxstrain._sequence._smooth import rms_second_difference

    return float(np.nanmedian(rms_second_difference(truth, tr.times, tr.periodic, tr.period)))


def _remeshed(meshes):
    """The cycle with every frame but the reference meshed anew (loop subdivision + edge collapse),
    its vertices permuted and moved rigidly: `(frames, truth_home, homes, closest_mm)`, the
    closest-point baseline per frame (each reference vertex's closest point on frame k, placed
    by the true motion, against the template's position)."""
    from benchmarks.bench_cycle import closest_point_error
    from tests.align_cases import remesh, scramble

    rng = np.random.default_rng(0)
    frames, homes, closest = [meshes[0]], [lambda X: X], [0.0]
    V0 = np.asarray(meshes[0][0], float)
    for V, F in meshes[1:]:
        Vd, Fd = remesh(V, F)
        Vm, Fm, Vh, home = scramble(Vd, Fd, rng)
        frames.append((Vm, Fm))
        homes.append(home)
        closest.append(closest_point_error(V0, Vh, Fm, V))
    return frames, homes, np.asarray(closest)


def _remeshed_case(meshes, pair_s):
    """`track` (default method) of the re-meshed cycle against the template's correspondence:
    per-frame median distance, its ratio to the closest-point baseline, the closure, and the
    per-frame area-weighted mean E1, E2 against the template's (issue 28's second target)."""
    import dataclasses

    import jaxstrain
    from jaxstrain._sequence._track import _strain

    frames, homes, closest = _remeshed(meshes)
    t0 = time.perf_counter()
    tr = jaxstrain.track(frames, times=FRAMES, periodic=True, period=25)
    total = time.perf_counter() - t0
    truth = np.stack([np.asarray(V, float) for V, _ in meshes])
    home_xyz = np.stack([h(X) for h, X in zip(homes, tr.vertex_xyz, strict=True)])
    err = np.median(np.linalg.norm(home_xyz - truth, axis=-1), axis=1)
    template = dataclasses.replace(tr, vertex_xyz=truth, strain=_strain(tr.reference_V, truth, tr.reference_F))
    got, want = tr.curves(), template.curves()
    mean_gap = {k: float(np.max(np.abs(np.asarray(got[k]) - np.asarray(want[k])))) for k in ("E1", "E2")}
    ratio = np.divide(err[1:], closest[1:])
    # one cold run (alignment searches and compilation included): no separate warm-up
    timing = {"median_s": total, "min_s": total, "times_s": [total], "warmup_s": 0.0}
    extra = dict(
        method="direct", frames=len(FRAMES), result=tr.result.tolist(), iterations=tr.iterations.tolist(),
        all_converged=tr.all_converged, median_error_mm=err.round(3).tolist(), max_frame_error_mm=float(err.max()),
        closest_point_mm=closest.round(3).tolist(), max_error_ratio=float(ratio.max()), closure_mm=tr.closure,
        closure_max_mm=tr.closure_max, max_mean_E1_gap=mean_gap["E1"], max_mean_E2_gap=mean_gap["E2"],
        smoothness_mm=tr.smoothness, pair_s=pair_s, ratio_to_pair=total / pair_s,
    )
    return row(NAME, "LV cycle re-meshed, direct", len(FRAMES), timing, unit="frames/s", **extra)


def run(mode: str = "full", repeats: int = 3) -> list[dict]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the caps' line and float32 rounding notes
        meshes = _meshes()
        pair_s = _pair_seconds(meshes, min(repeats, 3))
        rows, tracks = [], {}
        for method in METHODS[mode]:
            r, tracks[method] = _case(meshes, method, pair_s)
            rows.append(r)
            print(f"  {r['case']}: {r['median_s']:.1f} s ({r['ratio_to_pair']:.1f} pairs), closure "
                  f"{r['closure_mm']:.3f} mm, worst frame median error {r['max_frame_error_mm']:.2f} mm, smoothness "
                  f"{r['smoothness_mm']:.3f} mm (template {r['template_smoothness_mm']:.3f} mm)", flush=True)
        if mode == "full":  # every frame but the reference meshed anew (one cold run: alignment searches)
            r = _remeshed_case(meshes, pair_s)
            rows.append(r)
            print(f"  {r['case']}: {r['median_s']:.1f} s, worst frame median error {r['max_frame_error_mm']:.2f} mm "
                  f"({r['max_error_ratio']:.2f}x closest point at worst), closure {r['closure_mm']:.3f} mm, mean E1/E2 "
                  f"within {r['max_mean_E1_gap']:.3f}/{r['max_mean_E2_gap']:.3f} of the template's", flush=True)
        if {"direct", "frame-to-frame"} <= set(tracks):  # drift: composed frame-to-frame against direct, per frame
            d = np.median(np.linalg.norm(tracks["frame-to-frame"].vertex_xyz - tracks["direct"].vertex_xyz, axis=-1), axis=1)
            rows[METHODS[mode].index("frame-to-frame")]["drift_mm"] = d.round(3).tolist()
            print(f"  drift (frame-to-frame vs direct): max over frames {d.max():.2f} mm", flush=True)
    return rows
