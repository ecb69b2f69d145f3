"""The demo's part on a sequence: the shipped LV cycle tracked (`jaxstrain.track`), its curves."""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

from .._mesh._io import read_mesh
from ._parts import FIGURES, heart_frame

# the 22 shipped frames of one beat of 25 (005, 010 and 014 are missing); frame 000 is end-diastole
CYCLE = (0, 1, 2, 3, 4, 6, 7, 8, 9, 11, 12, 13, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24)
QUICK = (0, 4, 8, 12, 16, 20)
PERIOD = 25
REGIONS = ("apical", "mid", "basal")


def long_axis(V, F) -> tuple[np.ndarray, np.ndarray]:
    """The LV's apex and base centre: the base is the centre of the mitral annulus (the larger of
    the tube's two boundary loops), the apex the vertex farthest from it."""
    F = np.asarray(F)
    edges = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, count = np.unique(edges, axis=0, return_counts=True)
    rim = unique[count == 1]
    label = np.arange(len(V))  # union-find over the boundary edges: one label per loop
    changed = True
    while changed:
        lo = np.minimum(label[rim[:, 0]], label[rim[:, 1]])
        changed = bool(np.any(label[rim[:, 0]] != lo) or np.any(label[rim[:, 1]] != lo))
        np.minimum.at(label, rim[:, 0], lo)
        np.minimum.at(label, rim[:, 1], lo)
    on_rim = np.unique(rim)
    loops = [on_rim[label[on_rim] == c] for c in np.unique(label[on_rim])]
    mitral = max(loops, key=lambda loop: np.ptp(V[loop], axis=0).max())
    base = V[mitral].mean(axis=0)
    apex = V[int(np.argmax(np.linalg.norm(V - base, axis=1)))]
    return apex, base


def height_regions(V, apex, base) -> np.ndarray:
    """Per vertex 0 (apical), 1 (mid), 2 (basal): thirds of the height from the apex to the base
    centre along the long axis."""
    axis = base - apex
    height = (V - apex) @ axis / (axis @ axis)
    return np.digitize(height, [1 / 3, 2 / 3])


def part_track(out: Path, quick: bool, progress: bool) -> dict:
    """The shipped LV cycle (`--quick`: six frames of it) tracked from end-diastole, periodic:
    strain-time curves (global and by region), closure, smoothness, distance from the template."""
    import jaxstrain

    from ..plot import save_figure, track_curves_figure

    frames = QUICK if quick else CYCLE
    meshes = [read_mesh(heart_frame(k)) for k in frames]
    V0, F = meshes[0]
    apex, base = long_axis(V0, F)
    axis = base - apex
    regions = height_regions(V0, apex, base)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*float32 rounding.*")  # noted in the docs
        tr = jaxstrain.track(meshes, times=list(frames), periodic=True, period=PERIOD, progress=progress)
    seconds = time.perf_counter() - t0
    curves = {k: np.asarray(v, np.float64) for k, v in tr.curves(axis=axis, labels=regions, num_regions=3).items()}
    template = np.stack([V for V, _ in meshes])
    distance = np.median(np.linalg.norm(tr.vertex_xyz - template, axis=-1), axis=1)
    peaks = {}
    for name, kind in (("E2", "min"), ("J", "min"), ("E_ll", "min"), ("E_cc", "min")):
        value, when = tr.peak(curves[name], kind=kind)
        peaks[name] = {"value": float(value), "time_to_peak": float(when), "kind": kind}
    regional = {}
    for j, name in enumerate(REGIONS):
        value, when = tr.peak(curves["E_ll_regions"][:, j], kind="min")
        regional[name] = {"value": float(value), "time_to_peak": float(when), "kind": "min"}
    fig = track_curves_figure(
        tr, axis=axis, labels=regions, region_names=list(REGIONS),
        title=f"LV endocardium, {tr.n_frames} frames of one beat tracked from end-diastole (frame 000, "
        f"method {tr.method}); cycle closure {tr.closure:.2f} mm (median)",
    )
    path = out / FIGURES["track"]
    save_figure(fig, path)
    return {
        "frames": list(frames),
        "period": PERIOD,
        "method": tr.method,
        "all_converged": tr.all_converged,
        "result": tr.result.tolist(),
        "track_seconds": seconds,
        "closure_mm": tr.closure,
        "closure_max_mm": tr.closure_max,
        "smoothness_mm": tr.smoothness,
        "median_distance_from_template_mm": distance.tolist(),
        "axis": {"apex": apex.tolist(), "base": base.tolist(), "length_mm": float(np.linalg.norm(axis))},
        "regions": {"names": list(REGIONS), "vertices": np.bincount(regions, minlength=3).tolist()},
        "curves": {k: v.tolist() for k, v in curves.items() if not k.endswith("_regions")},
        "regional_E_ll": curves["E_ll_regions"].tolist(),
        "peaks": peaks,
        "regional_peaks_E_ll": regional,
        "units": "Green strain (dimensionless) relative to frame 000; distances in mm; times in frames",
        "figures": [str(path)],
    }
