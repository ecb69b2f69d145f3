"""`jaxstrain demo`: the paper's experiments and the real heart, on embedded defaults.

Every part writes one PNG figure and adds its numbers to `summary.json` in
the output folder. Nothing is downloaded: the shapes are analytic
(`jaxstrain.shapes`) and the heart meshes ship with the package
(`jaxstrain/data/heart-bivme`, Apache-2.0).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp

from .._util.atomic import reserve, write_json
from ._demo_sphere import part_fig1_sphere
from ._demo_track import part_track
from ._parts import FIGURES, part_fig1, part_fig8, part_fig9, part_fig10, part_fig12, part_heart

PARTS = ("fig1", "fig1_sphere", "fig8", "fig9", "fig10", "fig12", "heart", "track")
SUMMARY = "summary.json"
DESCRIPTIONS = {
    "fig1": "paper Fig. 1: sphere deformed into a star shape, principal strains E1, E2",
    "fig1_sphere": "paper Fig. 1 on the sphere domain: the star's correspondence through a twist, "
    "relaxed on the cubed sphere back to the exact map",
    "fig8": "paper Fig. 8: cylinder mapped to itself through a skewed grid, relaxed with rings fixed",
    "fig9": "paper Fig. 9: bent and twisted cylinder, relaxed with the end rings sliding",
    "fig10": "paper Fig. 10: as Fig. 9 with the middle ring pinned; a row of differences from "
    "the same relaxation without the pins",
    "fig12": "paper Fig. 12 analogue: tube meshes from contours, open -> closing, uneven sampling",
    "heart": "real LV endocardium, frame 000 -> 008, exact per-face strain (mesh_strain)",
    "track": "real LV endocardium, one heart beat tracked from end-diastole (jaxstrain.track): "
    "strain-time curves, globally and apical / mid / basal, and the cycle closure",
}


def relax_available() -> bool:
    """Whether the relaxation engine (`jaxstrain.relax`) is present in this build."""
    import jaxstrain

    return hasattr(jaxstrain, "relax")


# --------------------------------------------------------------------------- parts


RUNNERS: dict[str, Callable[[Path, bool, bool], dict]] = {
    "fig1": part_fig1,
    "fig1_sphere": part_fig1_sphere,
    "fig8": part_fig8,
    "fig9": part_fig9,
    "fig10": part_fig10,
    "fig12": part_fig12,
    "heart": part_heart,
    "track": part_track,
}
NEEDS_RELAX = {"fig1_sphere", "fig8", "fig9", "fig10", "fig12", "track"}


def outputs(out, parts=PARTS) -> list[Path]:
    """The files a demo run over `parts` writes into `out`."""
    out = Path(out)
    return [out / FIGURES[p] for p in parts] + [out / SUMMARY]


def run_demo(
    out="jaxstrain-demo",
    *,
    overwrite: bool = False,
    quick: bool = False,
    parts=PARTS,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Run the demo parts, write their figures and `summary.json` into `out`; return the summary.

    **Arguments:**

    - `out`: output folder (created if missing).
    - `overwrite`: replace existing demo outputs; otherwise an existing one
      raises `FileExistsError` before anything runs.
    - `quick`: smaller grids and six frames of the heart beat (for tests; same code paths).
    - `parts`: a subset of `PARTS`.
    - `progress`: progress bars (parts and relaxation iterations) on stderr.
    - `log`: called with one line per finished part.

    **Returns:** the summary dict (also written to `out/summary.json`): per part
    its numbers, figure paths and seconds; parts that need an engine piece this
    build lacks are listed under `"skipped"` with the reason.
    """
    parts = list(parts)
    unknown = [p for p in parts if p not in PARTS]
    if unknown:
        raise ValueError(f"unknown demo part(s) {unknown}; choose from {list(PARTS)}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: --out must be a folder, but a file of that name exists")
    out.mkdir(parents=True, exist_ok=True)  # the one output folder that is created
    for path in outputs(out, parts):  # checked before anything runs; all or none in the CLI
        reserve(path, overwrite)
    has_relax = relax_available()
    summary: dict = {
        "out": str(out.resolve()),
        "quick": quick,
        "dtype": str(jnp.result_type(float)),
        "backend": jax.default_backend(),
        "conventions": {
            "map": "reference -> deformed",
            "principal_strains": "Green-Lagrange, E1 >= E2, dimensionless, positive = stretch",
            "energy": "E1^2 + E2^2",
        },
        "parts": {},
        "skipped": {},
    }
    from tqdm.auto import tqdm

    bar = tqdm(parts, desc="jaxstrain demo", disable=not progress, unit="part")
    t_all, c_all = time.perf_counter(), time.process_time()
    for key in bar:
        bar.set_postfix_str(key)
        if key in NEEDS_RELAX and not has_relax:
            summary["skipped"][key] = "needs jaxstrain.relax, which this build does not have yet"
            if log:
                log(f"{key}: skipped (jaxstrain.relax not available)")
            continue
        t0, c0 = time.perf_counter(), time.process_time()
        numbers = RUNNERS[key](out, quick, progress and key in NEEDS_RELAX)
        numbers["seconds"] = time.perf_counter() - t0
        numbers["cpu_seconds"] = time.process_time() - c0  # all threads of this process
        numbers["description"] = DESCRIPTIONS[key]
        summary["parts"][key] = numbers
        if log:
            log(
                f"{key}: {DESCRIPTIONS[key]} -> {numbers['figures'][0]} ({numbers['seconds']:.1f} s)"
            )
    summary["seconds"] = time.perf_counter() - t_all
    summary["cpu_seconds"] = time.process_time() - c_all
    summary["summary_json"] = str(out / SUMMARY)
    write_json(out / SUMMARY, summary, overwrite=True)
    return summary
