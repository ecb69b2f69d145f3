"""The even parameterisation (`parameterize(balance=True)`, `MeshSurface`'s default) vs the harmonic map.

Meshes: the shipped LV endocardium (two valve loops, 3072 faces) and the same surface
subdivided once (igl.upsample) and decimated back (igl.decimate) to about 10k faces, repaired
(`repair_mesh`: decimation leaves boundary ears) before timing. Target (issue 16): at most 2 s
for 10k faces. Rows also give the CPU seconds of one call (`cpu_s`): on a shared machine the
wall time is longer by the other processes' share of the cores.
"""

from __future__ import annotations

import functools
import time

import numpy as np

from benchmarks._timing import attach_speedups, measure, row

NAME = "parameterisation"
TARGET_S = {10_000: 2.0}  # seconds at ~10k faces
SIZES = {"full": (3_072, 10_000), "quick": (3_072, 10_000), "tiny": (500,)}
GRID = (24, 20)


def lv_mesh(n_faces: int):
    """The shipped LV frame 000 at about `n_faces` faces (repaired after decimation)."""
    import igl

    import jaxstrain
    from jaxstrain._cli._parts import heart_frame

    V, F = jaxstrain.read_mesh(heart_frame(0))
    V, F = np.asarray(V, float), np.asarray(F)
    if n_faces > len(F):
        V, F = igl.upsample(V, F)
        V, F = np.asarray(V), np.asarray(F)
    if n_faces < len(F):
        V, F, _, _ = igl.decimate(V, F, n_faces)
        V, F = np.asarray(V), np.asarray(F)
    V, F, _ = jaxstrain.repair_mesh(V, F)
    return V, F


def run(mode: str = "full", repeats: int = 3) -> list[dict]:
    from jaxstrain._mesh._distortion import cell_area_shares
    from jaxstrain._mesh._param import parameterize

    rows = []
    for n in SIZES[mode]:
        V, F = lv_mesh(n)
        nf = len(F)
        kw = {"unit": "faces/s", "precision": "float64", "x": nf, "x_label": "faces"}
        shares = {}
        for balance in (False, True):
            fn = functools.partial(parameterize, balance=balance)
            t = measure(fn, V, F, repeats=repeats, min_calls=2)
            cpu = time.process_time()
            uv, periodic = parameterize(V, F, balance=balance)
            cpu = time.process_time() - cpu  # CPU seconds of one call: comparable on a shared machine
            sh = cell_area_shares(V, F, uv, periodic, GRID)
            shares[balance] = float(sh.max() * sh.size)
            case = "even map: harmonic + balance_uv" if balance else "harmonic map (balance=False)"
            target = TARGET_S.get(n)
            extra = {"cell_share_max_24x20": shares[balance], "cpu_s": cpu}
            if balance and target:
                extra["target"] = nf / target
                extra["target_s"] = target
            rows.append(row(NAME, case, nf, t, baseline=not balance, **extra, **kw))
    return attach_speedups(rows, "harmonic map (balance=False)", "harmonic")
