"""The command `similarity`."""

from __future__ import annotations

import sys

import numpy as np

from ._align import (
    align_meshes,
    align_mode,
    align_sphere_meshes,
    describe,
)
from ._common import (
    PROG,
    STRICT_EXIT,
    InputError,
    commit,
    emit,
    outcome,
    progress_enabled,
    unconverged_status,
)
from ._guards import reserve_output, same_surface_guard
from ._inputs import MeshInputs, mesh_surfaces
from ._relax_commands import file_landmarks
from ._sphere import sphere_grid_arg


def cmd_similarity(args) -> int:
    from .._similarity._pairs import similarity_matrix
    from .._similarity._plan import DEFAULT_GRID
    from .._similarity._sphere import sphere_grid_n

    if len(args.shapes) < 2:
        raise InputError("similarity needs at least two mesh files")
    inputs = mesh_surfaces(args.shapes, holes=getattr(args, "holes", "auto"))
    surfaces = inputs.surfaces
    sphere = surfaces[0].domain == "sphere"
    if sphere:  # closed meshes: one cubed sphere for every pair (`--grid N N` or from the meshes)
        grid = sphere_grid_n(sphere_grid_arg(args.grid), surfaces)
    else:
        grid = tuple(args.grid or DEFAULT_GRID)
    if args.csv:
        reserve_output(args, args.csv, (".csv",), "CSV table")
    kwargs = {"grid": grid, "symmetric": args.symmetric, "throw": False, "align": align_mode(args)}
    if progress_enabled(args):
        kwargs["progress"] = True
    fixed = None
    if getattr(args, "landmarks", None):  # they fix the alignment of the second shape to the first
        surfaces, fixed = _landmark_alignment(args, inputs, sphere)
        kwargs["align"] = None
    D, info = similarity_matrix(surfaces, return_info=True, **kwargs)
    n = len(surfaces)
    if sphere:  # aligned pair by pair: each entry's alignment (direction i -> j) in `pairs`
        pair_alignment, alignments = info["alignment"], None
        if fixed is not None:
            pair_alignment[0, 1] = fixed
    else:
        pair_alignment = None
        alignments = [None, fixed] if fixed is not None else info.get("alignment") or [None] * n
    D = np.asarray(D, float)
    names = [str(p) for p in args.shapes]
    _similarity_guard(inputs, D, names)
    pairs, failed_runs = _pair_rows(names, D, info, pair_alignment)
    if args.csv:
        _write_csv(args, names, D, pairs)
    commit(args)
    result = {
        "shapes": names,
        "grid": [grid, grid] if sphere else list(grid),
        "domain": surfaces[0].domain,
        "matrix": D.tolist(),
        "pairs": pairs,
        "csv": args.csv,
        "symmetric": args.symmetric,
        "alignment": None if alignments is None else [describe(a) for a in alignments],
        "not_converged": len(failed_runs),  # relaxations, not matrix entries
        "relaxations": n * (n - 1),
        "units": "area-weighted mean strain energy (dimensionless)",
    }
    emit(args, result, _similarity_lines(args, names, D, pairs))
    if failed_runs:
        for line in not_converged_lines(names, failed_runs, n * (n - 1), args.symmetric):
            print(line, file=sys.stderr)
        if args.strict:
            print(f"{PROG}: {STRICT_EXIT}", file=sys.stderr)
    return unconverged_status(args, bool(failed_runs))


def _landmark_alignment(args, inputs: MeshInputs, sphere: bool):
    """`(surfaces, alignment)`: the second of two surfaces aligned to the first by `--landmarks`."""
    surfaces = inputs.surfaces
    if len(surfaces) != 2:
        raise InputError(
            f"--landmarks needs exactly two shapes (pairs between them), got {len(surfaces)}"
        )
    landmarks, lines = file_landmarks(args, inputs)
    surfaces = list(surfaces)
    if sphere:
        (Va, Fa), (Vb, Fb) = inputs.meshes[:2]
        same = Va.shape == Vb.shape and np.array_equal(Fa, Fb)
        surfaces[1], fixed = align_sphere_meshes(args, *surfaces, same, landmarks, lines)
    else:
        surfaces[1], fixed = align_meshes(args, *surfaces, landmarks, lines)
    return surfaces, fixed


def _pair_rows(names, D, info: dict, pair_alignment):
    """The rows `i -> j` (`i != j`) of the table, and the relaxations `(i, j, code)` that were not
    accepted (with --symmetric an entry fails when either direction did)."""
    from .._relax._results import ACCEPTED

    codes = np.asarray(info.get("result", np.zeros_like(D))).astype(int)
    off = ~np.eye(len(names), dtype=bool)
    accepted = [int(c) for c in ACCEPTED]
    failed = off & ~np.isin(codes, accepted)  # entries (with --symmetric: either direction)
    directed = np.asarray(info.get("result_directed", codes)).astype(int)  # each relaxation's
    failed_runs = [(i, j, directed[i, j]) for i, j in np.argwhere(off & ~np.isin(directed, accepted))]
    pairs = [
        {
            "a": names[i],
            "b": names[j],
            "distance": float(D[i, j]),
            "result": int(codes[i, j]),
            **({"message": outcome(codes[i, j])} if failed[i, j] else {}),
            **({} if pair_alignment is None else {"alignment": describe(pair_alignment[i, j])}),
        }
        for i in range(len(names))
        for j in range(len(names))
        if i != j
    ]
    return pairs, failed_runs


def _similarity_lines(args, names, D, pairs) -> list[str]:
    """The distances as a matrix (`--matrix`) or as a table of pairs."""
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
    return lines


def not_converged_lines(names, failed_runs, relaxations: int, symmetric: bool) -> list[str]:
    """The warning for relaxations that did not converge: a count of relaxations (not of matrix
    entries: with `--symmetric` each entry averages two), then one line per relaxation with short
    names (`[index] file name`) and its outcome."""
    from pathlib import Path

    short = [f"[{i}] {Path(n).name}" for i, n in enumerate(names)]
    how = " (each pair relaxed both ways, the entries averaged)" if symmetric else ""
    lines = [
        f"{PROG}: warning: {len(failed_runs)} of {relaxations} relaxations{how} did not converge; "
        "their distances are reported anyway:"
    ]
    lines += [f"  {short[i]} -> {short[j]}: {outcome(code)}" for i, j, code in failed_runs]
    return lines


def _similarity_guard(inputs: MeshInputs, D, names) -> None:
    """Refuse a distance far from 0 between two files that are one surface (`same_surface_guard`)."""
    from ._guards import SAME_SURFACE_STRAIN

    n = len(names)
    for i in range(n):
        for j in range(n):
            if i == j or not np.isfinite(D[i, j]) or D[i, j] <= SAME_SURFACE_STRAIN**2:
                continue
            (Vi, Fi), (Vj, Fj) = inputs.meshes[i], inputs.meshes[j]
            if Vi.shape == Vj.shape and np.array_equal(Fi, Fj):
                continue
            # the mean energy E1^2 + E2^2 stands in for the strains' size
            same_surface_guard(
                names[i],
                names[j],
                inputs.meshes[i],
                inputs.meshes[j],
                (np.sqrt(np.full(1, D[i, j])),),
                "similarity distance (mean strain energy)",
            )


def _write_csv(args, names, D, pairs) -> None:
    """The table (or matrix) through the csv module: file names with commas or quotes are quoted."""
    import csv
    import io

    from .._util.atomic import write_text

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    if args.matrix:
        writer.writerow([""] + names)
        for i, name in enumerate(names):
            writer.writerow([name] + [f"{v:.9g}" for v in D[i]])
    else:
        writer.writerow(["a", "b", "distance"])
        for p in pairs:
            writer.writerow([p["a"], p["b"], f"{p['distance']:.9g}"])
    write_text(args.csv, buf.getvalue(), overwrite=args.overwrite, newline="")
