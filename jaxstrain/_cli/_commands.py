"""The commands: `demo`, `strain`, `relax`, `similarity`."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .._mesh._io import FIELD_FORMATS
from ._common import (
    PROG,
    InputError,
    check_output_path,
    emit,
    field_arrays,
    one_line,
    progress_enabled,
    stats,
)
from ._inputs import load_mesh, load_pins, write_mesh_fields


def cmd_demo(args) -> int:
    from ._demo import PARTS, run_demo

    parts = args.parts or list(PARTS)
    log = None if args.json else print
    summary = run_demo(
        args.out,
        overwrite=args.overwrite,
        quick=args.quick,
        parts=parts,
        progress=progress_enabled(args),
        log=log,
    )
    figures = [f for p in summary["parts"].values() for f in p["figures"]]
    lines = [
        f"wrote {len(figures)} figures and {summary['summary_json']} in {summary['seconds']:.1f} s",
        f"open them in {summary['out']}",
    ]
    if summary["skipped"]:
        lines.append("skipped: " + ", ".join(f"{k} ({v})" for k, v in summary["skipped"].items()))
    emit(args, summary, lines)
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
    from .._mesh._ops import face_to_vertex
    from .._strain._mesh_strain import mesh_strain

    V_ref, F_ref = load_mesh(args.reference)
    V_def, F_def = load_mesh(args.deformed)
    out = check_output_path(args.output, args.overwrite, FIELD_FORMATS)
    if args.figure:
        check_output_path(args.figure, args.overwrite, (".png",))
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
        from .._mesh._surface import MeshSurface
        from .._strain._evaluate import strain
        try:
            ref = MeshSurface(V_ref, F_ref)
        except ValueError as err:
            raise InputError(f"{args.reference}: {one_line(err)}") from err
        try:
            if same:  # same connectivity: vertex i <-> vertex i, through the reference UV
                dfm = MeshSurface(V_def, F_def, uv=ref.uv, periodic_s=ref.periodic_s)
            else:
                dfm = MeshSurface(V_def, F_def)
        except ValueError as err:
            raise InputError(f"{args.deformed}: {one_line(err)}") from err
        if ref.periodic_s != dfm.periodic_s:
            raise InputError(
                f"{args.reference} and {args.deformed} have different topology "
                f"(tube: {ref.periodic_s} vs {dfm.periodic_s}); no common parameter domain"
            )
        uv = np.asarray(ref.uv)
        st = _face_centroids_uv(uv, F_ref, ref.periodic_s)
        field = strain(ref, dfm, st)
    faces = field_arrays(field)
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
        from ..plot import mesh_strain_figure, save_figure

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
        "E1": stats(faces["E1"]),
        "E2": stats(faces["E2"]),
        "J": stats(faces["J"]),
        "fields": {"per_face": sorted(faces), "per_vertex": sorted(vertices)},
    }
    lines = [
        f"strain {args.reference} -> {args.deformed} ({method}, {F_ref.shape[0]} faces)",
        f"  E1 median {result['E1']['median']:.4g} [{result['E1']['min']:.4g}, "
        f"{result['E1']['max']:.4g}]; E2 median {result['E2']['median']:.4g} "
        f"[{result['E2']['min']:.4g}, {result['E2']['max']:.4g}] (Green strain, dimensionless)",
        f"wrote {out}" + (f" and {figure}" if figure else ""),
    ]
    emit(args, result, lines)
    return 0


def _mesh_surfaces(paths) -> list:
    """`MeshSurface`s of mesh files; meshes sharing the first one's connectivity share its UV.

    Frames of one template (vertex i <-> vertex i) then start from that
    correspondence instead of from independent parameterisations.
    """
    from .._mesh._surface import MeshSurface
    surfaces, first, first_F = [], None, None
    for path in paths:
        V, F = load_mesh(path)
        try:
            if first is not None and np.array_equal(F, first_F) and V.shape == first.V.shape:
                surfaces.append(first.with_vertices(V))
                continue
            surface = MeshSurface(V, F)
        except ValueError as err:
            raise InputError(f"{path}: {one_line(err)}") from err
        if first is None:
            first, first_F = surface, F
        surfaces.append(surface)
    return surfaces


def cmd_relax(args) -> int:
    from .._relax._api import relax
    ref, dfm = _mesh_surfaces([args.reference, args.deformed])
    pins = load_pins(args.pins) if args.pins else None
    out = check_output_path(args.output, args.overwrite, (".npz",) + FIELD_FORMATS)
    figure = Path(args.figure) if args.figure else out.with_suffix(".png")
    if not args.no_figure:
        check_output_path(figure, args.overwrite, (".png",))
    if ref.periodic_s != dfm.periodic_s:
        raise InputError(
            f"{args.reference} and {args.deformed} have different topology "
            f"(tube: {ref.periodic_s} vs {dfm.periodic_s}); no common parameter domain"
        )
    ref_mesh, dfm_mesh = ref, dfm
    kwargs = {
        "grid": tuple(args.grid),
        "boundary": args.boundary,
        "progress": progress_enabled(args),
        "throw": False,
        "smooth_meshes": not args.raw_mesh,  # relax smooth (bicubic) surfaces through the samples
    }
    if args.levels is not None:
        kwargs["levels"] = args.levels
    if pins is not None:
        kwargs["pins"] = pins
    result = relax(ref, dfm, **kwargs)
    before, after = field_arrays(result.strain_before), field_arrays(result.strain_after)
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
        from .._mesh._transfer import transfer_correspondence

        corr = transfer_correspondence(ref_mesh, dfm_mesh, result.map)
        for key in ("st", "face", "bary", "xyz", "inside"):
            arrays[f"vertex_{key}"] = np.asarray(getattr(corr, key))
    _write_relax_output(out, arrays, ref.periodic_s, args.overwrite)
    if not args.no_figure:
        from ..plot import relax_figure, save_figure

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
        "energy_before": stats(before["energy"]),
        "energy_after": stats(after["energy"]),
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
    emit(args, summary, lines)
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
        from .._util.atomic import atomic_path

        with atomic_path(out, overwrite) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return
    ns, nt = arrays["st"].shape[:2]
    F = _grid_triangles(ns, nt, periodic_s)
    point = {k: v.reshape((ns * nt,) + v.shape[2:]) for k, v in arrays.items() if k != "def_points"}
    point = {k: v for k, v in point.items() if k not in ("ref_points",)}
    write_mesh_fields(out, arrays["def_points"].reshape(-1, 3), F, point, {}, overwrite)


def cmd_similarity(args) -> int:
    from .._similarity._pairs import similarity_matrix
    if len(args.shapes) < 2:
        raise InputError("similarity needs at least two mesh files")
    surfaces = _mesh_surfaces(args.shapes)
    if args.csv:
        check_output_path(args.csv, args.overwrite, (".csv",))
    kinds = {s.periodic_s for s in surfaces}
    if len(kinds) > 1:
        tubes = [str(p) for p, s in zip(args.shapes, surfaces, strict=True) if s.periodic_s]
        raise InputError(f"all shapes must have the same topology; tubes: {tubes}, others are not")
    kwargs = {"grid": tuple(args.grid), "symmetric": args.symmetric, "throw": False}
    if progress_enabled(args):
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
        from .._util.atomic import write_text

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
    emit(args, result, lines)
    if not_converged:
        print(
            f"{PROG}: warning: {not_converged} relaxations did not converge (values reported anyway)",
            file=sys.stderr,
        )
    return 3 if not_converged and args.strict else 0
