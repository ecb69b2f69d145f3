"""What the commands check before and after computing: output paths, whether the float type can
hold the coordinates, texture seams, and that two copies of one surface get about zero strain."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._common import InputError

# A correspondence between two copies of one surface must give about zero strain; above this
# (95th percentile of |E1|, |E2|, dimensionless) the result is refused.
SAME_SURFACE_STRAIN = 0.05


def reserve_output(args, path, suffixes, what: str = "output") -> Path:
    """Check an output path (format, not a directory, overwrite rule, folder exists and is
    writable) and reserve it in the command's output set, before anything is computed."""
    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise InputError(
            f"{p}: unsupported {what} format {p.suffix or '(no extension)'!r}; "
            f"use one of {', '.join(suffixes)}"
        )
    args.outputs.reserve(p, what)
    return p


def common_scale(meshes) -> float:
    """One power of 4 for all meshes (from the first one's extent) that keeps float32 strain
    away from over- and underflow; 1 for ordinary sizes. Strain does not change."""
    from .._util.precision import extent, power_of_four

    return power_of_four(extent(meshes[0][0]))


def check_precision(path, V, F, scale: float = 1.0) -> None:
    """Refuse coordinates that the float type cannot represent well enough for strain (after the
    centring the library does and the common power-of-4 `scale`), naming --float64."""
    import jax.numpy as jnp

    from .._util.precision import (
        WARN_STRAIN_ERROR,
        far_origin,
        precision_message,
        rounding_strain_error,
    )

    dtype = jnp.result_type(float)
    V = np.asarray(V, np.float64)
    err = rounding_strain_error((V - far_origin(V)) * scale, F, dtype)
    if err > WARN_STRAIN_ERROR:
        raise InputError(
            precision_message(str(path), err, dtype).replace(
                "compute in float64 (jax.config.update('jax_enable_x64', True); --float64 on the "
                "command line)",
                "pass --float64",
            )
        )


def coincident_vertices(V) -> int:
    """How many vertices share their position with another one (e.g. split at a texture seam)."""
    _, counts = np.unique(np.asarray(V), axis=0, return_counts=True)
    return int(np.sum(counts[counts > 1] - 1))


def seam_note(paths, meshes) -> str:
    """A note for errors when one mesh has vertices split at a seam (coincident vertices) and
    another has not."""
    counts = [coincident_vertices(V) for V, _ in meshes]
    if len(set(counts)) <= 1:
        return ""
    parts = [
        f"{p} has {c} {'vertex' if c == 1 else 'vertices'} at the position of another"
        for p, c in zip(paths, counts, strict=True)
    ]
    return (
        "; " + ", ".join(parts) + ": a texture seam split vertices in one file but not in the "
        "other (merge coincident vertices, or write both frames with one vertex numbering)"
    )


def same_surface_guard(path_a, path_b, mesh_a, mesh_b, strain_values, what: str) -> None:
    """Refuse a parameter-domain result between two copies of one surface that is far from 0.

    `strain_values`: arrays of E1, E2 (any shapes). Two meshes that are one surface up to a
    rigid motion (Hausdorff distance below 1e-3 of the size) have zero strain; when the
    correspondence through their independently computed parameter domains gives more, their
    domains do not line up and the numbers would be wrong.
    """
    values = np.concatenate([np.abs(np.asarray(v, float)).ravel() for v in strain_values])
    values = values[np.isfinite(values)]
    if values.size == 0:
        return
    level = float(np.percentile(values, 95))
    if level <= SAME_SURFACE_STRAIN:
        return
    from .._mesh._same import same_surface

    (Va, Fa), (Vb, Fb) = mesh_a, mesh_b
    found = same_surface(Va, Fa, Vb, Fb)
    if not found.same:
        return
    moved = (
        ""
        if np.allclose(found.rotation, np.eye(3)) and not found.translation.any()
        else (" after a rigid motion")
    )
    raise InputError(
        f"{path_a} and {path_b} are the same surface{moved} (Hausdorff distance "
        f"{found.hausdorff:.3g}, {found.relative:.2g} of its size) with different vertex "
        f"numberings, but the {what} through their parameter domains gives strains up to "
        f"{values.max():.3g} (95th percentile {level:.3g}) instead of about 0: their "
        "parameterisations do not line up, so these numbers would be wrong. Give both files "
        "one vertex numbering (vertex i <-> vertex i: per-face strain is exact), e.g. write "
        "them as OBJ/PLY/OFF rather than STL, which renumbers vertices"
    )
