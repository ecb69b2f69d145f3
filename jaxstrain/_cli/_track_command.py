"""The command `track`: a sequence of mesh files tracked from a reference frame (`jaxstrain.track`)."""

from __future__ import annotations

import sys
import warnings

CSV_FIELDS = ("E1", "E2", "J", "E_ll", "E_cc", "E_lc")


def add_track_parser(sub, common) -> None:
    """Register `track` on the subcommand parsers (called by `build_parser`)."""
    p = sub.add_parser(
        "track",
        parents=[common],
        help="track a sequence of surfaces (a heart beat) from a reference frame",
        description="Put every frame in correspondence with the reference frame (jaxstrain.track) "
        "and report per-frame area-weighted mean strain (Green, dimensionless) of the reference's "
        "faces, relative to the reference frame; with --periodic the cycle closure (median, in "
        "the files' length unit).",
    )
    p.add_argument("frames", nargs="+", metavar="FRAME", help="two or more mesh files, in time order")
    p.add_argument("-o", "--out", required=True, metavar="FILE", help="the track as .npz (positions, strain, curves)")
    p.add_argument("--csv", metavar="FILE", help="per-frame curves as CSV (one row per frame)")
    p.add_argument("--figure", metavar="FILE", help="strain-time curves as PNG")
    p.add_argument("--periodic", action="store_true", help="the frames are one cycle (frame 0 follows the last)")
    p.add_argument("--times", nargs="+", type=float, metavar="T", help="frame times (default 0, 1, ...)")
    p.add_argument("--period", type=float, help="the cycle's length in the unit of --times (periodic)")
    p.add_argument("--reference", type=int, default=0, help="index of the reference frame (default 0)")
    p.add_argument("--method", choices=["direct", "direct-warm", "frame-to-frame", "blend"], default="direct",
                   help="direct (default): relax reference -> k; direct-warm: the same, each started from its "
                   "neighbour's map; frame-to-frame: relax k -> k+1 and compose; "
                   "blend (--periodic): the compositions forward and backward around the cycle, blended by "
                   "the phase after the reference")
    p.add_argument("--axis", nargs=6, type=float, metavar=("X", "Y", "Z", "X", "Y", "Z"),
                   help="two points (e.g. apex, then the base's centre): adds E_ll, E_cc, E_lc along "
                   "the axis from the first to the second")
    p.set_defaults(func=cmd_track)


def cmd_track(args) -> int:
    import numpy as np

    from .._sequence import UNCONVERGED, track
    from ._common import (
        InputError,
        commit,
        emit,
        outcome,
        progress_enabled,
        strict_suffix,
        unconverged_status,
    )
    from ._guards import reserve_output

    if len(args.frames) < 2:
        raise InputError("track needs at least two mesh files")
    if args.times is not None and len(args.times) != len(args.frames):
        raise InputError(f"--times needs one time per frame ({len(args.frames)}), got {len(args.times)}")
    if not 0 <= args.reference < len(args.frames):
        raise InputError(f"--reference must be a frame index in [0, {len(args.frames)}), got {args.reference}")
    axis = None if args.axis is None else np.subtract(args.axis[3:], args.axis[:3])
    if axis is not None and not np.linalg.norm(axis) > 0:
        raise InputError("--axis: the two points are the same")
    reserve_output(args, args.out, (".npz",), "track")
    for path, what in ((args.csv, "CSV table"), (args.figure, "figure")):
        if path:
            reserve_output(args, path, (".csv",) if what == "CSV table" else (".png",), what)
    meshes = _read_frames(args.frames)
    try:
        with warnings.catch_warnings():  # the frames that did not converge: named below, by file
            warnings.filterwarnings("ignore", message=UNCONVERGED)
            tr = track(meshes, args.times, reference=args.reference, periodic=args.periodic, method=args.method,
                       period=args.period, progress=progress_enabled(args))
    except ValueError as err:
        raise InputError(str(err)) from err
    curves = {k: np.asarray(v, np.float64) for k, v in tr.curves(axis=axis).items()}
    _write_npz(args.out, tr, curves, args.frames)
    if args.csv:
        _write_csv(args, tr, curves)
    if args.figure:
        from .._figures.base import save_figure
        from .._figures.sequence import track_curves_figure

        save_figure(track_curves_figure(tr, axis=axis), args.figure)
    commit(args)
    failed = [k for k in range(tr.n_frames) if not tr.converged[k]]
    result = _summary(args, tr, curves, failed)
    lines = [f"[{k}] {args.frames[k]}: t={tr.times[k]:g} mean E1 {curves['E1'][k]:.4f} E2 {curves['E2'][k]:.4f} "
             f"J {curves['J'][k]:.4f}" + ("" if tr.converged[k] else f" ({outcome(tr.result[k])})")
             for k in range(tr.n_frames)]
    if tr.closure is not None:
        lines.append(f"cycle closure: median {tr.closure:.3g}, max {tr.closure_max:.3g} (length unit of the files)")
    lines.append(f"temporal smoothness (median RMS second difference of the trajectories): {tr.smoothness:.3g}")
    lines.append(f"tracked {tr.n_frames} frames in {tr.seconds:.1f} s ({tr.method}); wrote "
                 + ", ".join(str(p) for p in (args.out, args.csv, args.figure) if p))
    emit(args, result, lines)
    if failed:
        print(f"jaxstrain: warning: {len(failed)} of {tr.n_frames - 1} frames did not converge: "
              + ", ".join(f"[{k}] {args.frames[k]}" for k in failed)
              + strict_suffix(args), file=sys.stderr)
    return unconverged_status(args, bool(failed))


def _read_frames(paths):
    from ._common import InputError
    from ._inputs import load_mesh

    meshes = []
    for k, path in enumerate(paths):
        try:
            meshes.append(load_mesh(path))
        except InputError as err:
            raise InputError(f"frame {k}: {err}") from err
    return meshes


def _write_npz(path, tr, curves, names) -> None:
    import numpy as np

    from .._util.atomic import atomic_path

    arrays = {
        "vertex_xyz": tr.vertex_xyz, "reference_V": tr.reference_V, "reference_F": tr.reference_F,
        "times": tr.times, "converged": tr.converged, "result": tr.result, "iterations": tr.iterations,
        "closure": np.float64(np.nan if tr.closure is None else tr.closure), "smoothness": np.float64(tr.smoothness),
        "frames": np.asarray(names, dtype=str),
        **{f"face_{k}": np.asarray(getattr(tr.strain, k)) for k in ("E1", "E2", "J")},
        **{f"mean_{k}": v for k, v in curves.items()},
    }
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def _write_csv(args, tr, curves) -> None:
    import csv
    import io

    from .._util.atomic import write_text

    cols = [c for c in CSV_FIELDS if c in curves]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(["frame", "file", "time"] + [f"mean_{c}" for c in cols] + ["converged", "result", "iterations"])
    for k in range(tr.n_frames):
        writer.writerow([k, args.frames[k], f"{tr.times[k]:.9g}"] + [f"{curves[c][k]:.9g}" for c in cols]
                        + [int(tr.converged[k]), int(tr.result[k]), int(tr.iterations[k])])
    write_text(args.csv, buf.getvalue(), overwrite=args.overwrite, newline="")


def _summary(args, tr, curves, failed) -> dict:
    peaks = {}
    for name, kind in (("E1", "max"), ("E2", "min"), ("E_ll", "min"), ("E_cc", "min")):
        if name in curves:
            value, when = tr.peak(curves[name], kind=kind)
            peaks[name] = {"value": float(value), "time_to_peak": float(when), "kind": kind}
    return {
        "frames": list(args.frames), "times": tr.times.tolist(), "method": tr.method, "reference": tr.reference,
        "periodic": tr.periodic, "closure": tr.closure, "closure_max": tr.closure_max, "smoothness": tr.smoothness,
        "curves": {k: v.tolist() for k, v in curves.items()}, "peaks": peaks,
        "converged": tr.converged.tolist(), "result": tr.result.tolist(), "not_converged": len(failed),
        "seconds": tr.seconds, "out": args.out, "csv": args.csv, "figure": args.figure,
        "units": "Green strain (dimensionless), relative to the reference frame; closure and smoothness in the "
                 "files' unit",
    }
