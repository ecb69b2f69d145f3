"""Strain of a reference mesh carried onto a deformed surface by a correspondence:
`correspondence_strain` (per face, exact for the piecewise-linear map of the mesh) and the
per-face and per-vertex arrays the command line writes (`reference_strain_arrays`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from jaxtyping import ArrayLike, Float, Int

from ._field import StrainField

# the fields written per face and, area-weighted (`strain_point_data`), per vertex
REFERENCE_FIELDS = ("E1", "E2", "J", "energy")


def initial_map(result):
    """The correspondence a relaxation started from, as a map of the same kind (and compiled
    program) as `result.map_only()`, its `phi` replaced: on the square or strip the identity on
    the aligned deformed surface (`phi = st`), on the sphere the alignment's rotation alone
    (the unrelaxed grid, rotated). `result.strain_before` is its strain on the grid."""
    import equinox as eqx

    from .._surfaces._sphere import rotated_points

    start = result.map_only()
    rotation = getattr(start, "rotation", None)
    phi = result.st if rotation is None else rotated_points(rotation, result.st)
    return eqx.tree_at(lambda m: m.phi, start, phi)


def _relaxed_target(deformed, result):
    """The mesh `result.phi` maps onto (`result.deformed`, the aligned mesh: the same vertices
    and faces as `deformed`, other uv), else `deformed` (as `transfer_correspondence` does for
    a result's own map)."""
    from .._mesh._transfer import relaxed_surface

    return relaxed_surface(deformed, result)


def correspondence_strain(
    reference,
    deformed,
    phi: Callable | Any | None = None,
    *,
    initial: bool = False,
) -> StrainField:
    """Strain of the reference mesh under a correspondence, per reference face.

    Each vertex of `reference` moves to its corresponding point on `deformed`
    (`transfer_correspondence(reference, deformed, phi, numbering="mesh").xyz`) and each
    triangle maps linearly, so the strain is `mesh_strain(reference.V, xyz, reference.F)`:
    exact for the mesh, with no smoothing. This is the relaxed strain of `relax` on the
    reference mesh itself (the result's `strain_after` is on the relaxation's grid).

    **Arguments:**

    - `reference`, `deformed`: `MeshSurface`s on the same parameter domain.
    - `phi`: as in `transfer_correspondence`: a `RelaxResult` (its
      map), a callable on the parameter domain, or `None` (the identity).
    - `initial`: with a result as `phi`, the correspondence the relaxation started from
      instead of the relaxed one: the identity on the aligned mesh (the rotation of the
      alignment on the sphere), whose strain on the grid is `strain_before`.

    **Returns:** a `StrainField` of batch shape (len(reference.F),), in the faces of the
    mesh (`reference.F`: the input's faces when `MeshSurface` repaired nothing; a capped
    mesh's cap fans come last). `face_to_vertex` or `write_strain` take it to the vertices.

    On a mesh capped by `MeshSurface` (`holes`), a corresponding point may lie on a cap of
    `deformed` (a fan, not the input's surface); `transfer_correspondence(reference,
    deformed, phi).xyz` (the input's numbering) moves such points to the boundary edge they
    border, and `mesh_strain(V, xyz, F)` on the input's `V, F` is then the strain on the
    input's faces (what `jaxstrain relax` writes).

    A face that the correspondence flattens (a zero-area image, e.g. reference vertices
    whose points fall on one boundary edge) gets its strain from the edge lengths, as every
    face does: `J` about 0 and `E2` about -1/2 there; `mesh_strain` itself refuses such a
    pair of meshes.
    """
    from .._mesh._transfer import transfer_correspondence
    from .._util.precision import with_origin

    if initial:
        if not callable(getattr(phi, "map_only", None)):
            raise ValueError("initial=True needs the relaxation's result as phi")
        deformed = _relaxed_target(deformed, phi)
        phi = initial_map(phi).map
    corr = transfer_correspondence(reference, deformed, phi, numbering="mesh")
    V = np.asarray(with_origin(reference.V, reference), np.float64)
    return points_strain(V, np.asarray(reference.F), np.asarray(corr.xyz, np.float64))


def points_strain(
    V: Float[ArrayLike, "nv 3"], F: Int[ArrayLike, "nf 3"], X: Float[ArrayLike, "nv 3"]
) -> StrainField:
    """`mesh_strain(V, X, F)` where the images `X` may flatten faces (see
    `correspondence_strain`); vertices in no face may be NaN in both."""
    from ._mesh_strain import _mesh_strain, mesh_strain

    V, X, F = np.asarray(V, np.float64), np.asarray(X, np.float64), np.asarray(F, np.int64)
    used = np.unique(F)
    new = np.full(len(V), -1, np.int64)
    new[used] = np.arange(used.size)
    Vc, Xc, Fc = V[used], X[used], new[F]
    try:
        return mesh_strain(Vc, Xc, Fc)
    except ValueError as err:
        if "V_def" not in str(err) or "zero-area" not in str(err):
            raise
    import jax.numpy as jnp

    from .._util.arrays import device_array

    dtype = jnp.result_type(float)  # centred: the rounding of a far-away mesh stays small
    return _mesh_strain(
        device_array(Vc - Vc.mean(axis=0), dtype), device_array(Xc - Xc.mean(axis=0), dtype), device_array(Fc)
    )


def reference_strain_arrays(V, F, X, suffix: str = "") -> tuple[dict, dict, float]:
    """Per-face and per-vertex strain of the mesh `V, F` (a file's vertices and faces) moved to
    the points `X` (one per vertex: NaN for vertices in no face): `(face, vertex, mean)`, dicts
    of `E1`, `E2`, `J`, `energy` (names with `suffix`), per face exact (`points_strain`), per
    vertex area-weighted (`strain_point_data`: the Green tensor averaged, then diagonalised;
    NaN for vertices in no face), and the area-weighted mean of the per-face energy."""
    from ._io import strain_point_data

    V, X, F = np.asarray(V, np.float64), np.asarray(X, np.float64), np.asarray(F, np.int64)
    field = points_strain(V, F, X)
    used = np.unique(F)
    new = np.full(len(V), -1, np.int64)
    new[used] = np.arange(used.size)
    point = strain_point_data(field, V[used], new[F])
    face_out, vertex_out = {}, {}
    for key in REFERENCE_FIELDS:
        face_out[key + suffix] = np.asarray(getattr(field, key), np.float64)
        full = np.full(len(V), np.nan)
        full[used] = point[key]
        vertex_out[key + suffix] = full
    corners = V[F]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    mean = float(np.sum(area * face_out["energy" + suffix]) / np.sum(area))
    return face_out, vertex_out, mean
