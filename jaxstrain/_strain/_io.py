"""Strain fields written onto meshes (VTK, PLY): `write_strain`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._mesh._io import write_mesh
from .._mesh._ops import face_to_vertex

# -- strain fields -------------------------------------------------------------------
STRAIN_FACE_FIELDS = ("E1", "E2", "dir1", "dir2", "dir1_def", "dir2_def", "energy", "J")


def strain_cell_data(field) -> dict[str, np.ndarray]:
    """Per-face arrays of a per-face `StrainField` (#F,): E1, E2, dir1, dir2, dir1_def, dir2_def, energy, J."""
    return {k: np.asarray(getattr(field, k)) for k in STRAIN_FACE_FIELDS}


def strain_point_data(field, V, F) -> dict[str, np.ndarray]:
    """Per-vertex strain from a per-face `StrainField`: E1, E2, dir1, dir2, energy, J.

    Area-weighted averages at the vertices. Directions are axial, so they are
    not averaged: the Green tensor is (as the 3D tensor `B E B^T` in each face's
    reference frame `B`), projected on the vertex tangent plane (normal: area-
    weighted face normal) and diagonalised; `E1 >= E2` and `dir1`, `dir2` are its
    in-plane eigenpairs, `energy = E1^2 + E2^2`. `J` is the averaged area ratio.
    """

    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F)
    B = np.asarray(field.frame_ref, dtype=np.float64)  # nf, 3, 2
    G = np.asarray(field.green, dtype=np.float64)
    if B.shape[0] != len(F):
        raise ValueError(
            f"field must be per face: batch shape (#F,) = ({len(F)},), got {field.shape}"
        )
    T = np.einsum("fia,fab,fjb->fij", B, G, B)
    n = np.cross(B[..., 0], B[..., 1])
    Tv = np.asarray(face_to_vertex(T, V, F), dtype=np.float64)
    nv = np.asarray(face_to_vertex(n, V, F), dtype=np.float64)
    nv /= np.maximum(np.linalg.norm(nv, axis=1, keepdims=True), 1e-300)
    P = np.eye(3) - nv[:, :, None] * nv[:, None, :]
    w, U = np.linalg.eigh(P @ Tv @ P)
    normal_k = np.argmax(np.abs(np.einsum("vik,vi->vk", U, nv)), axis=1)
    keep = np.array([[k for k in range(3) if k != j] for j in range(3)])[normal_k]  # ascending
    rows = np.arange(len(V))[:, None]
    w2 = w[rows, keep]
    U2 = np.take_along_axis(U, keep[:, None, :], axis=2)
    J = np.asarray(face_to_vertex(np.asarray(field.J, dtype=np.float64), V, F))
    return {
        "E1": w2[:, 1],
        "E2": w2[:, 0],
        "dir1": U2[:, :, 1],
        "dir2": U2[:, :, 0],
        "energy": w2[:, 0] ** 2 + w2[:, 1] ** 2,
        "J": J,
    }


def write_strain(
    path,
    V,
    F,
    field,
    where: str = "both",
    *,
    overwrite: bool = False,
    extra_point_data=None,
    extra_cell_data=None,
) -> Path:
    """Write a per-face `StrainField` (e.g. from `mesh_strain`) on mesh `V, F` for ParaView.

    `where`: `"face"` (cell data), `"vertex"` (point data, see
    `strain_point_data`) or `"both"`. Use a `.vtk`/`.vtu` path for ParaView
    (`.ply` also works, vectors split into components). Atomic, no overwrite
    unless `overwrite=True`.
    """
    if where not in ("face", "vertex", "both"):
        raise ValueError(f"where must be 'face', 'vertex' or 'both', got {where!r}")
    cell = strain_cell_data(field) if where in ("face", "both") else {}
    point = strain_point_data(field, V, F) if where in ("vertex", "both") else {}
    point.update(extra_point_data or {})
    cell.update(extra_cell_data or {})
    return write_mesh(path, V, F, point, cell, overwrite=overwrite)
