"""The commands `demo` and `strain` (`relax` and `similarity` in `_relax_commands`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._mesh._io import FIELD_FORMATS
from ._align import (
    align_meshes,
    align_sphere_meshes,
    alignment_line,
    describe,
    in_surface_units,
    landmark_error,
    read_landmarks,
)
from ._common import InputError, commit, emit, field_arrays, one_line, progress_enabled, stats
from ._guards import check_precision, common_scale, reserve_output, same_surface_guard, seam_note
from ._inputs import (
    compact,
    load_mesh,
    mesh_surface,
    missing_faces_note,
    pair_checks,
    same_domain,
    warn_unused,
    write_mesh_fields,
)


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
    commit(args)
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
    """Parameter points of the face centroids, unwrapping faces that cross a periodic seam (on the
    sphere: the normalised mean of the corners)."""
    tri = np.asarray(uv, float)[np.asarray(F)]  # (#F, 3, 2), or (#F, 3, 3) on the sphere
    if tri.shape[-1] == 3:
        c = tri.mean(axis=1)
        return c / np.linalg.norm(c, axis=1, keepdims=True)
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
    from .._strain._mesh_strain import mesh_strain

    (V_ref, F_ref), (V_def, F_def) = pair_checks(
        [args.reference, args.deformed], [load_mesh(args.reference), load_mesh(args.deformed)]
    )
    out = reserve_output(args, args.output, FIELD_FORMATS)
    if args.figure:
        reserve_output(args, args.figure, (".png",), "figure")
    scale = common_scale([(V_ref, F_ref)])  # as mesh_strain and the domain path scale
    for path, (V, F) in ((args.reference, (V_ref, F_ref)), (args.deformed, (V_def, F_def))):
        check_precision(path, V, F, scale)
    same = V_ref.shape == V_def.shape and np.array_equal(F_ref, F_def)
    note = seam_note([args.reference, args.deformed], [(V_ref, F_ref), (V_def, F_def)])
    method = _strain_method(args, (V_ref, F_ref), (V_def, F_def), same, note)
    unused = warn_unused(args.reference, F_ref, len(V_ref))
    if not same:
        warn_unused(args.deformed, F_def, len(V_def))
    uv, alignment, capped = None, None, (0, "")
    if method == "faces":
        if getattr(args, "landmarks", None):
            raise InputError(
                "--landmarks needs --method domain (per-face strain pairs vertex i with vertex i)"
            )
        field = mesh_strain(V_ref, V_def, F_ref)
        mesh_fig = (V_def, F_ref)
    else:
        field, uv, mesh_fig, alignment, capped = _domain_strain(
            args, (V_ref, F_ref), (V_def, F_def), same, note
        )
    faces = field_arrays(field)
    vertices = _vertex_fields(faces, V_ref, F_ref, unused)
    V_out = V_def if args.on == "deformed" else V_ref
    write_mesh_fields(out, V_out, F_ref, vertices, faces, args.overwrite)
    figure = _strain_figure(args, method, mesh_fig, faces, uv)
    commit(args)
    result = {
        "reference": str(args.reference),
        "deformed": str(args.deformed),
        "method": method,
        "alignment": describe(alignment),
        "faces": int(F_ref.shape[0]),
        "holes_capped": capped[0],
        "holes_reason": capped[1] or None,
        "output": str(out),
        "figure": figure,
        "E1": stats(faces["E1"]),
        "E2": stats(faces["E2"]),
        "J": stats(faces["J"]),
        "fields": {"per_face": sorted(faces), "per_vertex": sorted(vertices)},
    }
    emit(args, result, _strain_lines(args, result, alignment, capped))
    return 0


def _strain_method(args, ref_mesh, def_mesh, same: bool, note: str) -> str:
    """`--method` decided (`auto`: faces when the connectivity matches) and checked with `--on`."""
    (V_ref, F_ref), (V_def, F_def) = ref_mesh, def_mesh
    method = args.method
    if method == "faces" and not same:
        raise InputError(
            f"{args.reference} and {args.deformed} do not share connectivity "
            f"({len(V_ref)} vs {len(V_def)} vertices, {len(F_ref)} vs {len(F_def)} faces); "
            "per-face strain needs vertex i of one to be vertex i of "
            "the other (use --method domain to correspond through the parameter domain)" + note
        )
    if method == "auto":
        method = "faces" if same else "domain"
    if args.on == "deformed" and method != "faces":
        raise InputError("--on deformed needs two meshes with the same connectivity")
    return method


def _vertex_fields(faces, V, F, unused) -> dict:
    """Area-weighted per-vertex E1, E2, energy, J; NaN at the vertices in no face (`unused`)."""
    from .._mesh._ops import face_to_vertex

    vertices = {
        k: np.asarray(face_to_vertex(faces[k], V, F), dtype=float)
        for k in ("E1", "E2", "energy", "J")
    }
    if unused is not None:
        for v in vertices.values():
            v[unused] = np.nan
    return vertices


def _strain_figure(args, method: str, mesh, faces, uv) -> str | None:
    """`--figure`: E1, E2 drawn on the deformed mesh (faces) or the reference (domain)."""
    if not args.figure:
        return None
    from ..plot import mesh_strain_figure, save_figure

    fig = mesh_strain_figure(
        *mesh,
        faces,
        uv=uv,
        surface="deformed" if method == "faces" else "reference",
        title=f"{Path(args.reference).name} -> {Path(args.deformed).name}",
    )
    save_figure(fig, Path(args.figure))
    return str(args.figure)


def _strain_lines(args, result: dict, alignment, capped) -> list[str]:
    """The human-readable summary of `strain`."""
    E1, E2, figure = result["E1"], result["E2"], result["figure"]
    return [
        f"strain {args.reference} -> {args.deformed} ({result['method']}, {result['faces']} faces)",
        f"  E1 median {E1['median']:.4g} [{E1['min']:.4g}, {E1['max']:.4g}]; E2 median "
        f"{E2['median']:.4g} [{E2['min']:.4g}, {E2['max']:.4g}] (Green strain, dimensionless)",
        *alignment_line(alignment),
        *(
            [f"  holes: {capped[0]} boundary loops capped ({capped[1] or '--holes cap'}), the closed "
             "meshes corresponding through the sphere; the strain is of the file's faces"]
            if capped[0] else []
        ),
        f"wrote {result['output']}" + (f" and {figure}" if figure else ""),
    ]


def _domain_strain(args, ref_mesh, def_mesh, same: bool, note: str):
    """Strain at the reference face centroids through the parameter domain.

    The meshes are scaled by one power of 4 (float32 range), vertices in no face are left
    out of the surfaces (faces keep their numbers), and two copies of one surface must give
    about zero strain (`same_surface_guard`). `--align`/`--landmarks` align the deformed mesh
    first. Returns `(field, uv, (V, F), alignment, caps)`: the field per reference face, the
    reference's used vertices, faces and UV for the figure, the `Alignment` (or `None`) and
    `(boundary loops capped, why)` (`--holes`: `MeshSurface(holes=...)`).
    """
    from .._strain._evaluate import strain

    scale = common_scale([ref_mesh, def_mesh])
    (Vr, Fr, keep_r), (Vd, Fd, keep_d) = compact(*ref_mesh), compact(*def_mesh)
    try:
        ref = mesh_surface(args.reference, Vr * scale, Fr, getattr(args, "holes", "auto"))
    except ValueError as err:
        raise InputError(
            f"{args.reference}: {one_line(err)}{note}{missing_faces_note(ref_mesh[1], len(ref_mesh[0]))}"
        ) from err
    try:
        if same:  # same connectivity: vertex i <-> vertex i, through the reference UV
            dfm = ref.with_input_vertices(Vd * scale)  # the reference's repair and UV
        else:
            dfm = mesh_surface(args.deformed, Vd * scale, Fd, getattr(args, "holes", "auto"))
    except ValueError as err:
        raise InputError(
            f"{args.deformed}: {one_line(err)}{note}{missing_faces_note(def_mesh[1], len(def_mesh[0]))}"
        ) from err
    same_domain(args.reference, args.deformed, ref, dfm, note)
    if ref.on_sphere and not same and ref.F.shape == dfm.F.shape and np.array_equal(ref.F, dfm.F):
        # the same repaired faces (a seam merged back): vertex i <-> vertex i, as `align` pairs
        # disks and tubes (on the sphere the library's relax does it too, issue 30 item 6)
        dfm = ref.with_vertices(np.asarray(dfm.V, np.float64) + np.asarray(dfm.origin or np.zeros(3)))
        same = True
    landmarks, lines = read_landmarks(args)
    try:
        landmarks = in_surface_units(
            landmarks, (keep_r, keep_d), (len(ref_mesh[0]), len(def_mesh[0])), scale
        )
    except ValueError as err:
        raise landmark_error(err, args.landmarks, lines) from err
    if ref.domain == "sphere":  # two closed meshes: aligned over the sphere's rotations
        dfm, alignment = align_sphere_meshes(args, ref, dfm, same, landmarks, lines)
    else:
        dfm, alignment = align_meshes(args, ref, dfm, landmarks, lines)
    uv = ref.repair.to_input(np.asarray(ref.uv))  # in the numbering of Vr, Fr (repair undone)
    field = strain(ref, dfm, _face_centroids_uv(uv, Fr, ref.periodic_s), align=None)
    if ref.domain == "sphere":
        uv = None  # the figure's parameter-domain panel is for the square and the strip
    if not same:
        same_surface_guard(
            args.reference,
            args.deformed,
            (Vr, Fr),
            (Vd, Fd),
            (field.E1, field.E2),
            "per-face strain",
        )
    caps = (len(ref.repair.cap_loops), ref.repair.cap_reason.replace("holes='auto': ", "").replace("holes='cap'", ""))
    return field, uv, (Vr, Fr), alignment, caps


from ._relax_commands import cmd_relax as cmd_relax  # noqa: E402
from ._similarity_command import cmd_similarity as cmd_similarity  # noqa: E402
