"""`relax`'s outputs on the reference file's mesh: the strain before and after, per face and per
vertex (computed by the library: `_strain._correspondence`), and the mesh file with them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._inputs import write_mesh_fields


def on_reference(args) -> bool:
    """Whether the output has the reference file's vertices and faces: `.npz` (with the grid's
    arrays) and mesh formats under `--mesh reference` (the default)."""
    return Path(args.output).suffix.lower() == ".npz" or getattr(args, "mesh", "reference") == "reference"


def reference_strain(inputs, ref, dfm, result, xyz_after, vertex_correspondence) -> dict:
    """The strain of the reference file's mesh before (the correspondence the relaxation
    started from, `initial_map`) and after (`xyz_after`: `vertex_xyz`), per face and per vertex
    (`reference_strain_arrays`); `{"arrays", "V", "F", "mean_before", "mean_after"}`."""
    from .._strain._correspondence import initial_map, reference_strain_arrays

    V, F = inputs.meshes[0]  # the file's
    xyz_before = vertex_correspondence(inputs, ref, dfm, initial_map(result).map)["vertex_xyz"]
    arrays, means = {"faces": np.asarray(F)}, {}
    for when, xyz in (("before", xyz_before), ("after", xyz_after)):
        face, vertex, means[when] = reference_strain_arrays(V, F, xyz, f"_{when}")
        arrays.update({f"face_{k}": v for k, v in face.items()})
        arrays.update({f"vertex_{k}": v for k, v in vertex.items()})
    return {"arrays": arrays, "V": V, "F": F, "mean_before": means["before"], "mean_after": means["after"]}


def write_reference_mesh(out: Path, arrays: dict, reference: dict, overwrite: bool) -> None:
    """The reference file's mesh with the point fields (`vertex_*`: corresponding point,
    displacement, strain) and the cell fields (`face_*`: strain), names without the prefix."""
    V = np.asarray(reference["V"], np.float64)
    point = {
        "xyz_deformed": arrays["vertex_xyz"],
        "displacement": arrays["vertex_xyz"] - V,
        "inside": arrays["vertex_inside"].astype(np.float64),
    }
    point.update({k[len("vertex_"):]: v for k, v in arrays.items() if k.startswith("vertex_") and k.endswith(("_before", "_after"))})
    cell = {k[len("face_"):]: v for k, v in arrays.items() if k.startswith("face_") and k.endswith(("_before", "_after"))}
    write_mesh_fields(out, V, reference["F"], point, cell, overwrite)
