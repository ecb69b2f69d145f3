"""The `jaxstrain` command line: `demo`, `strain`, `relax`, `similarity`.

Every subcommand has `--help`, `--json` (machine-readable result on stdout)
and `--overwrite`; outputs are written atomically and an existing output is
never replaced without `--overwrite`. Input and usage errors print one line,
`jaxstrain: error: ...`, on stderr and exit with status 2; anything unexpected
prints one line too (status 1) and `--debug` shows the traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import warnings
from pathlib import Path

import numpy as np

PROG = "jaxstrain"
MESH_IN = (".obj", ".ply", ".off", ".stl", ".vtk", ".vtu")
MESH_OUT = (".ply", ".vtk", ".vtu")


class InputError(ValueError):
    """A problem with an input or output file, already phrased for the user."""


# --------------------------------------------------------------------------- inputs


def load_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle (or quad) mesh file; return `(V, F)` or raise `InputError` naming the file.

    Checks: the file exists, is a file, is not empty, parses as a mesh with at
    least one face, has finite vertex coordinates, face indices in range and
    no zero-area faces. Vertex order is kept (no merging), so vertex `i` of
    two frames of one template still correspond.
    """
    from ._mesh_strain import check_mesh

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if p.is_dir():
        raise InputError(f"{p}: is a folder, expected a mesh file")
    if p.stat().st_size == 0:
        raise InputError(f"{p}: file is empty")
    if p.suffix.lower() not in MESH_IN:
        raise InputError(
            f"{p}: unsupported mesh format {p.suffix or '(no extension)'!r}; "
            f"use one of {', '.join(MESH_IN)}"
        )
    if p.suffix.lower() in (".obj", ".off"):
        try:
            with open(p, encoding="utf-8") as fh:
                fh.read()
        except UnicodeDecodeError:
            raise InputError(
                f"{p}: not a text {p.suffix.lower()[1:].upper()} file (binary or corrupt content)"
            ) from None
    try:
        V, F = _read_mesh(p)
    except InputError:
        raise
    except Exception as err:  # noqa: BLE001 - any parser failure is an unreadable file
        msg = _one_line(err)
        raise InputError(msg if str(p) in msg else f"{p}: cannot read mesh ({msg})") from err
    if V.ndim != 2 or V.shape[0] == 0:
        raise InputError(f"{p}: no vertices found (not a mesh file?)")
    if F.ndim != 2 or F.shape[0] == 0:
        raise InputError(f"{p}: no faces found (not a mesh file, or a point cloud?)")
    if not np.all(np.isfinite(V)):
        bad = np.flatnonzero(~np.all(np.isfinite(V), axis=1))
        raise InputError(
            f"{p}: {bad.size} vertices have NaN or inf coordinates (first: {bad[:5].tolist()})"
        )
    if F.shape[1] == 4:
        from ._mesh import triangulate

        F = np.asarray(triangulate(V, F))
    try:
        V, F = check_mesh(V, F, "vertices", "faces")
    except ValueError as err:
        raise InputError(f"{p}: {_one_line(err)}") from err
    return V, F


def _read_mesh(p: Path) -> tuple[np.ndarray, np.ndarray]:
    from ._io import read_mesh

    V, F = read_mesh(p)
    return np.asarray(V, float), np.asarray(F)


def load_pins(path) -> np.ndarray:
    """Reference parameter points `(k, 2)` from a text file: two numbers `s t` per line.

    Separators: whitespace or commas; `#` starts a comment. Raises
    `InputError` naming the file and the line.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{p}: cannot read pins ({_one_line(err)})") from err
    rows = []
    for n, line in enumerate(lines, 1):
        text = line.split("#", 1)[0].replace(",", " ").split()
        if not text:
            continue
        try:
            values = [float(x) for x in text]
        except ValueError:
            raise InputError(
                f"{p}: line {n}: expected two numbers 's t', got {line.strip()!r}"
            ) from None
        if len(values) != 2 or not all(np.isfinite(values)):
            raise InputError(
                f"{p}: line {n}: expected two finite numbers 's t', got {line.strip()!r}"
            )
        if not (0.0 <= values[1] <= 1.0):
            raise InputError(f"{p}: line {n}: t = {values[1]} is outside [0, 1]")
        rows.append(values)
    if not rows:
        raise InputError(f"{p}: no pins found (expected lines 's t')")
    return np.asarray(rows, float)


def _one_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


def _output(path, overwrite: bool, suffixes=None) -> Path:
    from ._atomic import check_output

    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise InputError(
            f"{p}: unsupported output format {p.suffix or '(no extension)'!r}; "
            f"use one of {', '.join(suffixes)}"
        )
    try:
        return check_output(p, overwrite)
    except FileExistsError as err:
        raise FileExistsError(f"{p}: output exists; pass --overwrite to replace it") from err


def _require(name: str, issue: str):
    import jaxstrain

    if not hasattr(jaxstrain, name):
        raise InputError(
            f"this build of jaxstrain has no {name} yet ({issue}); cannot run this command"
        )
    return getattr(jaxstrain, name)


# --------------------------------------------------------------------------- outputs


def write_mesh_fields(path: Path, V, F, point_data: dict, cell_data: dict, overwrite: bool) -> None:
    """Write a triangle mesh with per-vertex and per-face fields (PLY, VTK, VTU), atomically."""
    from ._io import write_mesh

    write_mesh(path, V, F, point_data=point_data, cell_data=cell_data, overwrite=overwrite)


def _field_arrays(field) -> dict:
    return {
        "E1": np.asarray(field.E1),
        "E2": np.asarray(field.E2),
        "energy": np.asarray(field.energy),
        "J": np.asarray(field.J),
        "stretch1": np.asarray(field.stretches[..., 0]),
        "stretch2": np.asarray(field.stretches[..., 1]),
        "dir1": np.asarray(field.dir1),
        "dir2": np.asarray(field.dir2),
    }


def _stats(x) -> dict:
    x = np.asarray(x, float)
    return {
        "min": float(x.min()),
        "median": float(np.median(x)),
        "max": float(x.max()),
        "mean": float(x.mean()),
    }


def _emit(args, result: dict, lines: list[str]) -> None:
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for line in lines:
            print(line)


def _progress(args) -> bool:
    if args.progress is not None:
        return args.progress
    return (not args.json) and sys.stderr.isatty()


# --------------------------------------------------------------------------- commands


def cmd_demo(args) -> int:
    from ._demo import PARTS, run_demo

    parts = args.parts or list(PARTS)
    log = None if args.json else print
    summary = run_demo(
        args.out,
        overwrite=args.overwrite,
        quick=args.quick,
        parts=parts,
        progress=_progress(args),
        log=log,
    )
    figures = [f for p in summary["parts"].values() for f in p["figures"]]
    lines = [
        f"wrote {len(figures)} figures and {summary['summary_json']} in {summary['seconds']:.1f} s",
        f"open them in {summary['out']}",
    ]
    if summary["skipped"]:
        lines.append("skipped: " + ", ".join(f"{k} ({v})" for k, v in summary["skipped"].items()))
    _emit(args, summary, lines)
    return 0


def _face_centroids_uv(uv, F, periodic_s: bool) -> np.ndarray:
    """Parameter points of the face centroids, unwrapping faces that cross a periodic seam."""
    tri = np.asarray(uv, float)[np.asarray(F)]  # (#F, 3, 2)
    if periodic_s:
        s = tri[..., 0]
        cross = np.ptp(s, axis=1) > 0.5
        s = np.where(cross[:, None] & (s < 0.5), s + 1.0, s)
        tri = np.stack([s, tri[..., 1]], axis=-1)
    c = tri.mean(axis=1)
    if periodic_s:
        c[:, 0] = np.mod(c[:, 0], 1.0)
    return np.clip(c, 0.0, 1.0)


def cmd_strain(args) -> int:
    from ._mesh_strain import face_to_vertex, mesh_strain

    V_ref, F_ref = load_mesh(args.reference)
    V_def, F_def = load_mesh(args.deformed)
    out = _output(args.output, args.overwrite, MESH_OUT)
    if args.figure:
        _output(args.figure, args.overwrite, (".png",))
    same = V_ref.shape == V_def.shape and np.array_equal(F_ref, F_def)
    method = args.method
    if method == "faces" and not same:
        raise InputError(
            f"{args.reference} and {args.deformed} do not share connectivity "
            f"({V_ref.shape[0]} vs {V_def.shape[0]} vertices, {F_ref.shape[0]} vs "
            f"{F_def.shape[0]} faces); per-face strain needs vertex i of one to be vertex i of "
            "the other (use --method domain to correspond through the parameter domain)"
        )
    if method == "auto":
        method = "faces" if same else "domain"
    uv = None
    if method == "faces":
        field = mesh_strain(V_ref, V_def, F_ref)
    else:
        MeshSurface = _require("MeshSurface", "issue 4")
        strain = _require("strain", "issue 2")
        try:
            ref = MeshSurface(V_ref, F_ref)
        except ValueError as err:
            raise InputError(f"{args.reference}: {_one_line(err)}") from err
        try:
            if same:  # same connectivity: vertex i <-> vertex i, through the reference UV
                dfm = MeshSurface(V_def, F_def, uv=ref.uv, periodic_s=ref.periodic_s)
            else:
                dfm = MeshSurface(V_def, F_def)
        except ValueError as err:
            raise InputError(f"{args.deformed}: {_one_line(err)}") from err
        if ref.periodic_s != dfm.periodic_s:
            raise InputError(
                f"{args.reference} and {args.deformed} have different topology "
                f"(tube: {ref.periodic_s} vs {dfm.periodic_s}); no common parameter domain"
            )
        uv = np.asarray(ref.uv)
        st = _face_centroids_uv(uv, F_ref, ref.periodic_s)
        field = strain(ref, dfm, st)
    faces = _field_arrays(field)
    vertices = {
        k: np.asarray(face_to_vertex(faces[k], V_ref, F_ref)) for k in ("E1", "E2", "energy", "J")
    }
    on_deformed = args.on == "deformed"
    if on_deformed and method != "faces":
        raise InputError("--on deformed needs two meshes with the same connectivity")
    V_out = V_def if on_deformed else V_ref
    write_mesh_fields(out, V_out, F_ref, vertices, faces, args.overwrite)
    figure = None
    if args.figure:
        from ._plot import mesh_strain_figure, save_figure

        fig = mesh_strain_figure(
            V_def if method == "faces" else V_ref,
            F_ref,
            faces,
            uv=uv,
            surface="deformed" if method == "faces" else "reference",
            title=f"{Path(args.reference).name} -> {Path(args.deformed).name}",
        )
        save_figure(fig, Path(args.figure))
        figure = str(args.figure)
    result = {
        "reference": str(args.reference),
        "deformed": str(args.deformed),
        "method": method,
        "faces": int(F_ref.shape[0]),
        "output": str(out),
        "figure": figure,
        "E1": _stats(faces["E1"]),
        "E2": _stats(faces["E2"]),
        "J": _stats(faces["J"]),
        "fields": {"per_face": sorted(faces), "per_vertex": sorted(vertices)},
    }
    lines = [
        f"strain {args.reference} -> {args.deformed} ({method}, {F_ref.shape[0]} faces)",
        f"  E1 median {result['E1']['median']:.4g} [{result['E1']['min']:.4g}, "
        f"{result['E1']['max']:.4g}]; E2 median {result['E2']['median']:.4g} "
        f"[{result['E2']['min']:.4g}, {result['E2']['max']:.4g}] (Green strain, dimensionless)",
        f"wrote {out}" + (f" and {figure}" if figure else ""),
    ]
    _emit(args, result, lines)
    return 0


def _mesh_surfaces(paths) -> list:
    """`MeshSurface`s of mesh files; meshes sharing the first one's connectivity share its UV.

    Frames of one template (vertex i <-> vertex i) then start from that
    correspondence instead of from independent parameterisations.
    """
    MeshSurface = _require("MeshSurface", "issue 4")
    surfaces, first, first_F = [], None, None
    for path in paths:
        V, F = load_mesh(path)
        try:
            if first is not None and np.array_equal(F, first_F) and V.shape == first.V.shape:
                surfaces.append(first.with_vertices(V))
                continue
            surface = MeshSurface(V, F)
        except ValueError as err:
            raise InputError(f"{path}: {_one_line(err)}") from err
        if first is None:
            first, first_F = surface, F
        surfaces.append(surface)
    return surfaces


def cmd_relax(args) -> int:
    relax = _require("relax", "issue 3")
    ref, dfm = _mesh_surfaces([args.reference, args.deformed])
    pins = load_pins(args.pins) if args.pins else None
    out = _output(args.output, args.overwrite, (".npz",) + MESH_OUT)
    figure = Path(args.figure) if args.figure else out.with_suffix(".png")
    if not args.no_figure:
        _output(figure, args.overwrite, (".png",))
    if ref.periodic_s != dfm.periodic_s:
        raise InputError(
            f"{args.reference} and {args.deformed} have different topology "
            f"(tube: {ref.periodic_s} vs {dfm.periodic_s}); no common parameter domain"
        )
    ref_mesh, dfm_mesh = ref, dfm
    kwargs = {
        "grid": tuple(args.grid),
        "boundary": args.boundary,
        "progress": _progress(args),
        "throw": False,
        "smooth_meshes": not args.raw_mesh,  # relax smooth (bicubic) surfaces through the samples
    }
    if args.levels is not None:
        kwargs["levels"] = args.levels
    if pins is not None:
        kwargs["pins"] = pins
    result = relax(ref, dfm, **kwargs)
    before, after = _field_arrays(result.strain_before), _field_arrays(result.strain_after)
    st, phi = np.asarray(result.st), np.asarray(result.phi)
    arrays = {
        "st": st,
        "phi": phi,
        "ref_points": np.asarray(result.ref_points),
        "def_points": np.asarray(result.def_points),
        **{f"{k}_before": v for k, v in before.items()},
        **{f"{k}_after": v for k, v in after.items()},
    }
    if out.suffix.lower() == ".npz":  # the refined correspondence of every reference vertex
        from ._transfer import transfer_correspondence

        corr = transfer_correspondence(ref_mesh, dfm_mesh, result.map)
        for key in ("st", "face", "bary", "xyz", "inside"):
            arrays[f"vertex_{key}"] = np.asarray(getattr(corr, key))
    _write_relax_output(out, arrays, ref.periodic_s, args.overwrite)
    if not args.no_figure:
        from ._plot import relax_figure, save_figure

        fig = relax_figure(
            st,
            np.asarray(dfm(st)),
            arrays["def_points"],
            before,
            after,
            phi_before=st,
            phi_after=phi,
            periodic_s=ref.periodic_s,
            title=f"{Path(args.reference).name} -> {Path(args.deformed).name}: relaxed",
        )
        save_figure(fig, figure)
    converged = bool(np.asarray(result.converged))
    summary = {
        "reference": str(args.reference),
        "deformed": str(args.deformed),
        "grid": list(args.grid),
        "boundary": args.boundary,
        "converged": converged,
        "iterations": np.asarray(result.iterations).tolist(),
        "energy_before": _stats(before["energy"]),
        "energy_after": _stats(after["energy"]),
        "output": str(out),
        "figure": None if args.no_figure else str(figure),
    }
    lines = [
        f"relax {args.reference} -> {args.deformed}: grid {args.grid[0]}x{args.grid[1]}, "
        f"boundary {args.boundary}, {'converged' if converged else 'NOT converged'} "
        f"after {summary['iterations']} iterations",
        f"  mean strain energy {summary['energy_before']['mean']:.4g} -> "
        f"{summary['energy_after']['mean']:.4g}",
        f"wrote {out}" + ("" if args.no_figure else f" and {figure}"),
    ]
    _emit(args, summary, lines)
    if not converged:
        print(
            f"{PROG}: warning: the relaxation did not converge (result written anyway)",
            file=sys.stderr,
        )
    return 3 if not converged and args.strict else 0


def _grid_triangles(ns: int, nt: int, periodic_s: bool) -> np.ndarray:
    idx = np.arange(ns * nt).reshape(ns, nt)
    if periodic_s:
        idx = np.concatenate([idx, idx[:1]], axis=0)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    return np.concatenate(
        [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
    )


def _write_relax_output(out: Path, arrays: dict, periodic_s: bool, overwrite: bool) -> None:
    if out.suffix.lower() == ".npz":
        from ._atomic import atomic_path

        with atomic_path(out, overwrite) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return
    ns, nt = arrays["st"].shape[:2]
    F = _grid_triangles(ns, nt, periodic_s)
    point = {k: v.reshape((ns * nt,) + v.shape[2:]) for k, v in arrays.items() if k != "def_points"}
    point = {k: v for k, v in point.items() if k not in ("ref_points",)}
    write_mesh_fields(out, arrays["def_points"].reshape(-1, 3), F, point, {}, overwrite)


def cmd_similarity(args) -> int:
    similarity_matrix = _require("similarity_matrix", "issue 8")
    if len(args.shapes) < 2:
        raise InputError("similarity needs at least two mesh files")
    surfaces = _mesh_surfaces(args.shapes)
    if args.csv:
        _output(args.csv, args.overwrite, (".csv",))
    kinds = {s.periodic_s for s in surfaces}
    if len(kinds) > 1:
        tubes = [str(p) for p, s in zip(args.shapes, surfaces, strict=True) if s.periodic_s]
        raise InputError(f"all shapes must have the same topology; tubes: {tubes}, others are not")
    kwargs = {"grid": tuple(args.grid), "symmetric": args.symmetric, "throw": False}
    if _progress(args):
        kwargs["progress"] = True
    D, info = similarity_matrix(surfaces, return_info=True, **kwargs)
    D = np.asarray(D, float)
    codes = np.asarray(info.get("result", np.zeros_like(D)))
    off = ~np.eye(len(surfaces), dtype=bool)
    not_converged = int(np.count_nonzero((codes != 0) & off))
    names = [str(p) for p in args.shapes]
    pairs = [
        {"a": names[i], "b": names[j], "distance": float(D[i, j])}
        for i in range(len(names))
        for j in range(len(names))
        if i != j
    ]
    if args.csv:
        from ._atomic import write_text

        if args.matrix:
            rows = ["," + ",".join(names)] + [
                names[i] + "," + ",".join(f"{v:.9g}" for v in D[i]) for i in range(len(names))
            ]
        else:
            rows = ["a,b,distance"] + [f"{p['a']},{p['b']},{p['distance']:.9g}" for p in pairs]
        write_text(args.csv, "\n".join(rows) + "\n", overwrite=args.overwrite)
    result = {
        "shapes": names,
        "grid": list(args.grid),
        "matrix": D.tolist(),
        "pairs": pairs,
        "csv": args.csv,
        "symmetric": args.symmetric,
        "not_converged": not_converged,
        "units": "area-weighted mean strain energy (dimensionless)",
    }
    if args.matrix:
        lines = [f"[{i}] {n}" for i, n in enumerate(names)]
        lines.append("distance (row: reference, column: deformed; mean strain energy)")
        lines.append("     " + "".join(f"{f'[{j}]':>11}" for j in range(len(names))))
        lines += [f"{f'[{i}]':<5}" + "".join(f"{v:11.4g}" for v in D[i]) for i in range(len(names))]
    else:
        lines = ["a\tb\tdistance (mean strain energy, dimensionless)"]
        lines += [f"{p['a']}\t{p['b']}\t{p['distance']:.6g}" for p in pairs]
    if args.csv:
        lines.append(f"wrote {args.csv}")
    _emit(args, result, lines)
    if not_converged:
        print(
            f"{PROG}: warning: {not_converged} relaxations did not converge (values reported anyway)",
            file=sys.stderr,
        )
    return 3 if not_converged and args.strict else 0


# --------------------------------------------------------------------------- parser


def _version() -> str:
    from . import __version__

    return __version__


def build_parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", help="print a machine-readable JSON result")
    common.add_argument(
        "--overwrite", action="store_true", help="replace existing outputs (default: refuse)"
    )
    bar = common.add_mutually_exclusive_group()
    bar.add_argument(
        "--progress",
        dest="progress",
        action="store_true",
        default=None,
        help="show progress bars on stderr (default: when stderr is a terminal)",
    )
    bar.add_argument(
        "--no-progress", dest="progress", action="store_false", help="no progress bars"
    )
    common.add_argument(
        "--float64",
        action="store_true",
        help="compute in float64 (jax_enable_x64); default float32",
    )
    common.add_argument(
        "--strict",
        action="store_true",
        help="exit with status 3 when a relaxation did not converge (default: warn, exit 0)",
    )
    common.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show the full traceback on errors",
    )

    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Mechanical strain between surfaces in 3D, strain-relaxed correspondence "
        "and strain-based shape similarity. Map direction: reference -> deformed; principal "
        "Green strains E1 >= E2, dimensionless.",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {_version()}")
    parser.add_argument("--debug", action="store_true", help="show the full traceback on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "demo",
        parents=[common],
        help="run the paper's examples and the real heart",
        description="Reproduce paper Figs. 1, 8, 9, 10, a Fig. 12 analogue and "
        "the real LV endocardium (000 -> 008) on embedded data; writes PNG figures "
        "and summary.json.",
    )
    p.add_argument(
        "--out",
        default="jaxstrain-demo",
        metavar="DIR",
        help="output folder (default: ./jaxstrain-demo)",
    )
    p.add_argument("--quick", action="store_true", help="smaller grids (a fast smoke run)")
    p.add_argument(
        "--parts",
        nargs="+",
        metavar="PART",
        choices=["fig1", "fig8", "fig9", "fig10", "fig12", "heart"],
        help="run only these parts (fig1 fig8 fig9 fig10 fig12 heart)",
    )
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "strain",
        parents=[common],
        help="strain between two meshes",
        description="Strain of the map REF -> DEF. Same connectivity: exact "
        "per-face strain (vertex i <-> vertex i). Otherwise both meshes are "
        "parameterised (disk -> square, tube -> periodic strip) and correspond "
        "through the parameter domain. Writes per-face and area-weighted "
        "per-vertex fields E1, E2, energy, J (and per-face stretches, principal "
        "directions) on the reference mesh.",
    )
    p.add_argument("reference", metavar="REF", help="reference mesh (.obj .ply .off .stl)")
    p.add_argument("deformed", metavar="DEF", help="deformed mesh (.obj .ply .off .stl)")
    p.add_argument(
        "-o", "--output", required=True, metavar="OUT", help="output mesh (.ply or .vtk)"
    )
    p.add_argument(
        "--method",
        choices=["auto", "faces", "domain"],
        default="auto",
        help="faces: same connectivity, per face; domain: through the parameter "
        "domain; auto (default): faces when the connectivity matches",
    )
    p.add_argument(
        "--on",
        choices=["reference", "deformed"],
        default="reference",
        help="which vertex positions the output mesh carries (default: reference)",
    )
    p.add_argument("--figure", metavar="PNG", help="also draw E1, E2 into this PNG")
    p.set_defaults(func=cmd_strain)

    p = sub.add_parser(
        "relax",
        parents=[common],
        help="refine the correspondence by strain relaxation",
        description="Relax the correspondence REF -> DEF on an NS x NT grid so "
        "that strain varies smoothly (paper Sec. 5). Writes the refined "
        "correspondence and strain before/after (.npz arrays, including for every "
        "reference vertex its corresponding point on DEF: vertex_xyz, vertex_face, "
        "vertex_bary; or the deformed grid as .ply/.vtk with point fields) and a "
        "before/after figure.",
    )
    p.add_argument("reference", metavar="REF", help="reference mesh")
    p.add_argument("deformed", metavar="DEF", help="deformed mesh")
    p.add_argument(
        "-o", "--output", required=True, metavar="OUT", help="output (.npz, .ply or .vtk)"
    )
    p.add_argument(
        "--grid",
        nargs=2,
        type=int,
        default=[24, 20],
        metavar=("NS", "NT"),
        help="grid size (default 24 20)",
    )
    p.add_argument("--levels", type=int, default=None, metavar="N", help="hierarchy levels")
    p.add_argument(
        "--boundary",
        choices=["slide", "fixed"],
        default="slide",
        help="boundary rows slide along their boundary (default) or stay fixed",
    )
    p.add_argument(
        "--pins",
        metavar="FILE",
        help="text file of reference parameter points 's t' (one per line) to pin",
    )
    p.add_argument(
        "--raw-mesh",
        action="store_true",
        help="relax on the piecewise-flat meshes themselves (default: on smooth bicubic "
        "surfaces through samples of each mesh, which the relaxation's linearisation needs)",
    )
    p.add_argument("--figure", metavar="PNG", help="figure path (default: OUT with .png)")
    p.add_argument("--no-figure", action="store_true", help="do not draw the figure")
    p.set_defaults(func=cmd_relax)

    p = sub.add_parser(
        "similarity",
        parents=[common],
        help="strain-based shape distances",
        description="Area-weighted mean strain energy after relaxation between "
        "each pair of shapes (dimensionless; about 0 for a reparameterised copy).",
    )
    p.add_argument("shapes", nargs="+", metavar="MESH", help="two or more mesh files")
    p.add_argument(
        "--grid",
        nargs=2,
        type=int,
        default=[16, 11],
        metavar=("NS", "NT"),
        help="grid size (default 16 11)",
    )
    p.add_argument("--csv", metavar="FILE", help="also write the table (or matrix) as CSV")
    p.add_argument("--matrix", action="store_true", help="print the distance matrix, not pairs")
    p.add_argument(
        "--symmetric", action="store_true", help="average both directions (a symmetric matrix)"
    )
    p.set_defaults(func=cmd_similarity)
    return parser


@contextlib.contextmanager
def _one_line_warnings():
    """Print warnings as one `jaxstrain: warning: ...` line each (no source line, no path)."""

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{PROG}: warning: {_one_line(message)}", file=sys.stderr)

    previous = warnings.showwarning
    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = previous


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    0: done; 1: unexpected failure; 2: usage or input error; 3: a relaxation
    did not converge and `--strict` was given.
    """
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    debug = bool(getattr(args, "debug", False))
    if args.command is None:
        parser.print_help(sys.stderr)
        return 2
    if getattr(args, "float64", False):
        import jax

        jax.config.update("jax_enable_x64", True)
    os.environ.setdefault("MPLBACKEND", "Agg")
    try:
        with _one_line_warnings():
            return int(args.func(args))
    except (ValueError, OSError) as err:  # InputError, FileExistsError, unreadable files, ...
        if debug:
            raise
        print(f"{PROG}: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # noqa: BLE001 - one line, not a traceback
        if debug:
            raise
        print(
            f"{PROG}: error: unexpected {type(err).__name__}: {_one_line(err)} "
            "(rerun with --debug for the traceback)",
            file=sys.stderr,
        )
        return 1
