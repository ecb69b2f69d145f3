"""The command line's pieces for closed meshes (relaxed on the sphere)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._common import InputError, absolute
from ._inputs import write_mesh_fields


def sphere_grid_arg(grid):
    """`--grid` on the sphere: none (the default) picks `n` from the meshes; `N N` is the cubed
    sphere's cells per face side."""
    if grid is None:
        return None
    if grid[0] != grid[1]:
        raise InputError(
            f"closed meshes relax on a cubed sphere: --grid N N sets its N cells per face side "
            f"(6 N^2 points), got --grid {grid[0]} {grid[1]}"
        )
    if grid[0] < 4:
        raise InputError(
            f"--grid N N on closed meshes needs N >= 4, got --grid {grid[0]} {grid[1]}"
        )
    return int(grid[0])


def write_sphere_output(out: Path, arrays: dict, result, overwrite: bool) -> None:
    """npz: every array; a mesh format: the deformed grid points triangulated (the cubed sphere's
    dual cells), with the grid's point fields."""
    arrays = dict(
        arrays, grid_triangles=np.asarray(result.grid.interp[1]), rotation=np.asarray(result.rotation)
    )
    if out.suffix.lower() == ".npz":
        from .._util.atomic import atomic_path

        with atomic_path(out, overwrite) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return
    skip = ("def_points", "ref_points", "grid_triangles", "rotation")
    point = {k: v for k, v in arrays.items() if k not in skip and not k.startswith("vertex_")}
    write_mesh_fields(out, arrays["def_points"], arrays["grid_triangles"], point, {}, overwrite)


def sphere_figure(
    path: Path, dfm, result, arrays, before, after, scale, title: str, caps=None
) -> None:
    """The before/after figure of a relaxation on the sphere (`plot.sphere_relax_figure`); points
    in the input's units (`scale`, the deformed mesh's `origin` added back); `caps` (K, 3, 3) the
    reference's cap faces on the sphere domain, drawn grey."""
    from ..plot import save_figure, sphere_relax_figure

    st = np.asarray(result.st)
    origin = np.asarray(getattr(dfm, "origin", None) or np.zeros(3))
    start = (
        np.asarray(dfm(st @ np.asarray(result.rotation).T), np.float64) + origin
    )  # aligned identity
    fig = sphere_relax_figure(
        st,
        np.asarray(result.grid.interp[1]),
        absolute(start, scale),
        arrays["def_points"],
        before,
        after,
        title=title,
        caps=caps,
    )
    save_figure(fig, path)
