"""The command `relax`."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .._mesh._caps import cap_faces_uv, grid_on_cap
from .._mesh._io import FIELD_FORMATS
from ._align import (
    align_mode,
    alignment_line,
    describe,
    in_surface_units,
    landmark_error,
    read_landmarks,
)
from ._common import (
    PROG,
    InputError,
    absolute,
    commit,
    emit,
    field_arrays,
    outcome,
    progress_enabled,
    stats,
    strict_suffix,
    unconverged_status,
)
from ._guards import reserve_output, same_surface_guard
from ._inputs import MeshInputs, mesh_surfaces, pins_on_reference, read_pins, write_mesh_fields
from ._reference import on_reference, reference_strain, write_reference_mesh
from ._sphere import sphere_figure, sphere_grid_arg, write_sphere_output


def cmd_relax(args) -> int:
    """`jaxstrain relax`; the stored programs its last run used load on a second thread while
    it reads the meshes (`_util.preload`)."""
    from .._util import preload, programs

    preload.start(programs.directory(), "relax", programs.preload_program)
    done = False
    try:
        code = _relax(args)
        done = True
        return code
    finally:
        from .._mesh._transfer import wait_prepared

        wait_prepared()  # no compile left running on a thread when the process exits
        preload.finish(programs.directory(), "relax", write=done)


def _relax(args) -> int:
    holes = getattr(args, "holes", "auto")
    inputs = mesh_surfaces([args.reference, args.deformed], holes=holes)
    out = reserve_output(args, args.output, (".npz",) + FIELD_FORMATS)
    figure = Path(args.figure) if args.figure else out.with_suffix(".png")
    if not args.no_figure:
        reserve_output(args, figure, (".png",), "figure")
    pins = _pins(args, inputs, holes)
    # a tube that --holes auto capped gets the sphere's default grid (--grid was meant for the strip)
    result, landmarks, lines = _relax_inputs(args, inputs, pins, strip_grid=holes == "auto" and inputs.capped == 2)
    if getattr(result, "holes", ""):  # the library relaxed the tubes again capped
        inputs.surfaces = [result.reference, result.deformed]
    why = "" if holes == "cap" else _reason(inputs.surfaces[0])
    ref = inputs.surfaces[0]
    sphere = ref.domain == "sphere"
    # phi maps onto the aligned mesh (on the sphere: onto the deformed mesh, rotation applied)
    dfm = inputs.surfaces[1] if sphere else result.deformed
    arrays, before, after, real, caps, reference = _relax_arrays(args, inputs, ref, dfm, result)
    if on_reference(args) and out.suffix.lower() != ".npz":
        write_reference_mesh(out, arrays, reference, args.overwrite)
    elif sphere:
        write_sphere_output(out, arrays, result, args.overwrite)
    else:
        _write_relax_output(out, arrays, ref.periodic_s, args.overwrite)
    if not args.no_figure:
        _relax_figure(args, figure, ref, dfm, result, arrays, before, after, inputs.scale, caps)
    commit(args)
    n_landmarks = 0 if landmarks is None else len(lines)
    summary, text = _relax_summary(args, inputs, result, (before, after, real), reference, why, n_landmarks, (out, figure))
    emit(args, summary, text)
    converged = summary["converged"]
    if not converged:
        print(
            f"{PROG}: warning: the relaxation did not converge ({outcome(summary['result'])}); "
            "the result was written anyway" + strict_suffix(args),
            file=sys.stderr,
        )
    return unconverged_status(args, not converged)


def _pins(args, inputs: MeshInputs, holes: str):
    """The reference parameter values of `--pins` (`None` without): `x y z` points snapped to the
    reference mesh, `s t` as they are (refused on capped meshes and on the sphere)."""
    if not args.pins:
        return None
    pins, pin_lines = read_pins(args.pins)
    if pins.shape[1] == 2 and inputs.capped:
        raise InputError(
            "--pins are parameter points of the square or strip: not with "
            + ("--holes cap" if holes == "cap" else f"capped holes ({_reason(inputs.surfaces[0])}; --holes keep keeps them)")
        )
    return pins_on_reference(args.pins, pins, pin_lines, inputs.surfaces[0], inputs.scale)


def _relax_arrays(args, inputs: MeshInputs, ref, dfm, result):
    """The output's arrays (grid, strain before and after, the caps' points, and with
    `--on-reference` every vertex and face of the reference file):
    `(arrays, before, after, real, caps, reference)`, `real` the grid points on the files'
    surface (off the caps)."""
    before, after = field_arrays(result.strain_before), field_arrays(result.strain_after)
    same_connectivity = np.array_equal(inputs.meshes[0][1], inputs.meshes[1][1]) and (
        inputs.meshes[0][0].shape == inputs.meshes[1][0].shape
    )
    if not same_connectivity:
        same_surface_guard(
            args.reference, args.deformed, inputs.meshes[0], inputs.meshes[1], (after["E1"], after["E2"]),
            "relaxed correspondence",
        )
    st = np.asarray(result.st)
    arrays = {
        "st": st,
        "phi": np.asarray(result.phi),
        "ref_points": absolute(result.ref_points, inputs.scale),
        "def_points": absolute(result.def_points, inputs.scale),
        **{f"{k}_before": v for k, v in before.items()},
        **{f"{k}_after": v for k, v in after.items()},
    }
    real = np.ones(len(st.reshape(-1, st.shape[-1])), bool)
    caps = None
    if inputs.capped:  # capped meshes: the points whose reference lies on a cap
        caps = cap_faces_uv(ref)
        arrays["grid_on_cap"] = grid_on_cap(ref, st)
        real = ~arrays["grid_on_cap"]
    reference = None
    if on_reference(args):  # the correspondence and strain of every vertex and face of the reference file
        arrays.update(_vertex_correspondence(inputs, ref, dfm, result.map))
        reference = reference_strain(inputs, ref, dfm, result, arrays["vertex_xyz"], _vertex_correspondence)
        arrays.update(reference["arrays"])
    return arrays, before, after, real, caps, reference


def _relax_figure(args, figure, ref, dfm, result, arrays, before, after, scale, caps) -> None:
    """The figure: the sphere's maps, or the grid on the deformed surface before and after."""
    names = f"{Path(args.reference).name} -> {Path(args.deformed).name}"
    if ref.domain == "sphere":
        title = f"{names}: relaxed on the sphere" + (" (holes capped)" if caps is not None else "")
        sphere_figure(figure, dfm, result, arrays, before, after, scale, title, caps=caps)
        return
    from ..plot import relax_figure, save_figure

    st = arrays["st"]
    origin = np.asarray(dfm.origin if dfm.origin is not None else np.zeros(3))
    fig = relax_figure(
        st, absolute(np.asarray(dfm(st), np.float64) + origin, scale), arrays["def_points"], before, after,
        phi_before=st, phi_after=arrays["phi"], periodic_s=ref.periodic_s, title=f"{names}: relaxed",
    )
    save_figure(fig, figure)


def _relax_summary(args, inputs: MeshInputs, result, fields, reference, why, n_landmarks, outputs):
    """`(summary, lines)`: the JSON summary and the printed lines of a relaxation (`fields`: the
    grid's strain before and after and the points off the caps; `outputs`: the files written)."""
    before, after, real = fields
    out, figure = outputs
    sphere = inputs.surfaces[0].domain == "sphere"
    grid = [result.grid_n] * 2 if sphere else [int(n) for n in np.shape(result.st)[:2]]
    converged = bool(np.asarray(result.converged))
    code = int(result.result)
    summary = {
        "reference": str(args.reference),
        "deformed": str(args.deformed),
        "grid": grid,
        "boundary": args.boundary,
        "levels": int(len(np.atleast_1d(result.iterations))),
        "alignment": describe(result.alignment),
        "landmarks": n_landmarks,
        "holes_capped": inputs.capped,
        "holes_reason": why or None,
        "converged": converged,
        "result": code,
        "message": result.message,
        "iterations": np.asarray(result.iterations).tolist(),
        "energy_before": stats(np.asarray(before["energy"]).reshape(-1)[real]),  # off the caps
        "energy_after": stats(np.asarray(after["energy"]).reshape(-1)[real]),
        "reference_energy_before": None if reference is None else reference["mean_before"],
        "reference_energy_after": None if reference is None else reference["mean_after"],
        "output": str(out),
        "figure": None if args.no_figure else str(figure),
    }
    lines = [
        f"relax {args.reference} -> {args.deformed}: grid "
        + (f"cubed sphere {grid[0]}x{grid[0]}x6, " if sphere else f"{grid[0]}x{grid[1]}, boundary {args.boundary}, ")
        + f"{'converged' if converged else 'NOT converged'} "
        f"after {summary['iterations']} iterations ({outcome(code)})",
        f"  mean strain energy {summary['energy_before']['mean']:.4g} -> "
        f"{summary['energy_after']['mean']:.4g}" + (" (grid points off the caps)" if not real.all() else ""),
        *(
            []
            if reference is None
            else [
                f"  on the reference mesh: area-weighted mean strain energy per face "
                f"{reference['mean_before']:.4g} -> {reference['mean_after']:.4g}"
            ]
        ),
        *alignment_line(result.alignment),
        *capped_line(inputs.capped, why),
        f"wrote {out}" + ("" if args.no_figure else f" and {figure}"),
    ]
    return summary, lines


def _reason(surface) -> str:
    """Why the library capped the surface's loops ("" if not), in the command line's words."""
    return surface.repair.cap_reason.replace("holes='auto': ", "")


def capped_line(capped: int, why: str) -> list[str]:
    """The line saying that the meshes were closed for the relaxation (none if not); `why`: the
    reason `--holes auto` capped them ("" under `--holes cap`)."""
    if not capped:
        return []
    why = f"{why}, so " if why else ""
    return [
        f"  holes: {why}each mesh's {capped} boundary loops were capped (a fan around "
        "each loop's centre) and the closed meshes relaxed on the sphere; vertex outputs are "
        "the file's vertices; the grid covers the caps too (grid_on_cap marks them)"
    ]


def _relax_inputs(args, inputs: MeshInputs, pins, strip_grid: bool = False):
    """`relax` of the two surfaces of `inputs` with the command's options:
    `(result, landmarks, landmark lines)`. `strip_grid`: `--grid` was meant for the strip (a
    tube capped by `--holes auto` gets the sphere's default `n`; so does the library's second
    relaxation, capped, of tubes whose strip relaxation did not converge)."""
    from .._pairing._api import relax

    ref, dfm = inputs.surfaces
    landmarks, lines = file_landmarks(args, inputs)
    sphere = ref.domain == "sphere"
    grid = None if strip_grid else args.grid
    kwargs = {
        "align": align_mode(args),
        "landmarks": landmarks,
        "grid": sphere_grid_arg(grid) if sphere else None if grid is None else tuple(grid),
        "boundary": args.boundary,
        "progress": progress_enabled(args),
        "throw": False,
        "smooth_meshes": not args.raw_mesh,  # relax smooth (bicubic) surfaces through the samples
    }
    if args.levels is not None:
        kwargs["levels"] = args.levels
    if pins is not None:
        kwargs["pins"] = pins
    if sphere and on_reference(args):  # the vertices' correspondence
        _prepare_sphere_transfer(ref, dfm, kwargs["grid"])
    try:
        return relax(ref, dfm, **kwargs), landmarks, lines
    except ValueError as err:
        if landmarks is not None and "landmark" in str(err):
            raise landmark_error(err, args.landmarks, lines) from err
        raise


def _prepare_sphere_transfer(ref, dfm, grid) -> None:
    """Compile the vertices' transfer (`_vertex_correspondence`) while the relaxation compiles:
    through a map of the relaxation's grid (a `GridMap` of the same shapes as the result's)."""
    import jax.numpy as jnp

    from .._mesh._transfer import prepare_transfer
    from .._pairing._sphere_api import check_sphere_grid
    from .._relax._sphere_grid import sphere_grid
    from .._relax._types import GridMap
    from .._util.arrays import device_array

    try:
        n = check_sphere_grid(grid, ref, dfm)
    except ValueError:  # relax reports it
        return
    dtype = jnp.result_type(float)
    g = sphere_grid(n, dtype)
    identity = GridMap(g.x, g, device_array(np.eye(3), dtype))
    prepare_transfer(ref, dfm, identity.map)


def file_landmarks(args, inputs: MeshInputs):
    """`(landmarks, lines)` of `--landmarks` in the units and numbering of `inputs.surfaces`."""
    landmarks, lines = read_landmarks(args)
    try:
        landmarks = in_surface_units(landmarks, inputs.keeps[:2], [len(V) for V, _ in inputs.meshes[:2]], inputs.scale)
    except ValueError as err:
        raise landmark_error(err, args.landmarks, lines) from err
    return landmarks, lines


def _vertex_correspondence(inputs: MeshInputs, ref, dfm, phi) -> dict:
    """`vertex_*` arrays for every vertex of the reference file (NaN, -1, False for vertices in
    no face), positions in the input's units; `dfm`: the (aligned) deformed surface; `phi`: the
    map (`result.map`, or `initial_map(result).map`)."""
    from .._mesh._transfer import transfer_correspondence

    corr = transfer_correspondence(ref, dfm, phi)  # the files' numbering; points on a cap moved to its ring
    nv, keep = len(inputs.meshes[0][0]), inputs.keeps[0]
    values = {key: np.asarray(getattr(corr, key)) for key in ("st", "face", "bary", "xyz", "inside")}
    out = {}
    for key in ("st", "face", "bary", "xyz", "inside"):
        value = values[key]
        if key == "xyz":
            value = absolute(value, inputs.scale)
        fill = {"face": -1, "inside": False}.get(key, np.nan)
        dtype = value.dtype if key in ("face", "inside") else np.float64
        full = np.full((nv,) + value.shape[1:], fill, dtype=dtype)
        full[keep] = value
        out[f"vertex_{key}"] = full
    return out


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
