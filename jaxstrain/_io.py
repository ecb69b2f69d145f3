"""Mesh files: read OBJ/PLY/OFF/STL (and VTK/VTU) with trimesh/meshio; write PLY/VTK/VTU with fields.

Writes are atomic (a temporary file in the target's folder, then a rename or
hard link) and never replace an existing file unless `overwrite=True`.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import numpy as np

from ._mesh import triangulate

READ_FORMATS = (".obj", ".ply", ".off", ".stl", ".vtk", ".vtu")
WRITE_FORMATS = (".ply", ".vtk", ".vtu", ".obj", ".off", ".stl")
FIELD_FORMATS = (".ply", ".vtk", ".vtu")


def _fail(path, why: str):
    raise ValueError(f"cannot read mesh file {str(path)!r}: {why}")


def read_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh: `(V, F)`, #V by 3 float64 and #F by 3 int64.

    OBJ, PLY, OFF and STL go through `trimesh.load(path, process=False,
    force="mesh")` (vertex order kept; quads and polygons triangulated; a scene
    of several objects concatenated); STL stores every triangle's corners
    separately, so duplicate vertices are merged. VTK/VTU go through meshio
    (triangles and quads). Raises `ValueError` naming the file when it is
    missing, empty, unreadable, not a surface mesh or holds NaN/inf coordinates.
    """
    p = Path(path)
    if not p.exists():
        _fail(p, "no such file")
    if p.is_dir():
        _fail(p, "it is a directory")
    ext = p.suffix.lower()
    if ext not in READ_FORMATS:
        _fail(p, f"unknown format {ext!r}; supported: {', '.join(READ_FORMATS)}")
    if p.stat().st_size == 0:
        _fail(p, "the file is empty")
    try:
        if ext in (".vtk", ".vtu"):
            V, F = _read_meshio(p)
        else:
            V, F = _read_trimesh(p, ext)
    except ValueError as err:
        if str(err).startswith("cannot read mesh file"):
            raise
        _fail(p, f"{type(err).__name__}: {err}")
    except Exception as err:  # noqa: BLE001 - any parser failure is a bad file
        _fail(p, f"{type(err).__name__}: {err}")
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        _fail(p, f"no vertices (got an array of shape {V.shape})")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        _fail(p, "no triangle faces (a point cloud or line set is not a surface mesh)")
    if not np.all(np.isfinite(V)):
        bad = np.flatnonzero(~np.all(np.isfinite(V), axis=1))
        _fail(p, f"NaN or inf coordinates at vertices {bad[:5].tolist()}")
    if F.min() < 0 or F.max() >= len(V):
        _fail(p, f"face indices out of range [0, {len(V) - 1}]")
    return V, F


def _read_trimesh(p: Path, ext: str):
    import trimesh

    mesh = trimesh.load(str(p), process=False, force="mesh")
    if not isinstance(mesh, trimesh.Trimesh):
        _fail(p, f"not a surface mesh (trimesh loaded a {type(mesh).__name__})")
    if ext == ".stl":
        mesh.merge_vertices()
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    return V, F.reshape(-1, 3) if F.size else np.zeros((0, 3), np.int64)


def _read_meshio(p: Path):
    import meshio

    m = meshio.read(str(p))
    V = np.asarray(m.points, dtype=np.float64)
    if V.ndim == 2 and V.shape[1] == 2:
        V = np.column_stack([V, np.zeros(len(V))])
    faces = []
    for block in m.cells:
        if block.type == "triangle":
            faces.append(np.asarray(block.data, np.int64))
        elif block.type == "quad":
            faces.append(triangulate(V, np.asarray(block.data, np.int64)))
    F = np.concatenate(faces) if faces else np.zeros((0, 3), np.int64)
    return V, F


# -- writing -------------------------------------------------------------------
@contextlib.contextmanager
def atomic_output(path, overwrite: bool = False):
    """Yield a temporary path beside `path` (same suffix); on success move it to `path`.

    Raises `FileExistsError` before writing if `path` exists and not
    `overwrite`; without `overwrite` the final step is a hard link, which
    fails rather than replace a file created meanwhile. On error the
    temporary file is removed and `path` is left untouched.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{str(path)!r} is a directory, not a file")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{str(path)!r} exists; pass overwrite=True to replace it")
    if not path.parent.exists():
        raise FileNotFoundError(f"folder {str(path.parent)!r} of the output does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise FileExistsError(
                    f"{str(path)!r} appeared while writing; pass overwrite=True to replace it"
                ) from None
            except OSError:  # no hard links on this file system
                if path.exists():
                    raise FileExistsError(
                        f"{str(path)!r} exists; pass overwrite=True to replace it"
                    ) from None
                os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _check_data(data, n: int, what: str, name: str) -> dict[str, np.ndarray]:
    out = {}
    for key, value in (data or {}).items():
        arr = np.asarray(value)
        if not isinstance(key, str) or not key:
            raise ValueError(f"{name} keys must be non-empty strings, got {key!r}")
        if arr.ndim == 0 or arr.shape[0] != n:
            raise ValueError(
                f"{name}[{key!r}] must have leading dimension {what} = {n}, got shape {arr.shape}"
            )
        if arr.dtype == bool:
            arr = arr.astype(np.uint8)
        if not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"{name}[{key!r}] must be numeric, got dtype {arr.dtype}")
        out[key] = arr.reshape(n, -1) if arr.ndim > 2 else arr
    return out


def _components(key: str, arr: np.ndarray) -> dict[str, np.ndarray]:
    """Scalar columns for PLY: `E1`; `dir1_x`, `dir1_y`, `dir1_z`; `F_0` ... `F_3`."""
    if arr.ndim == 1:
        return {key: arr}
    names = "xyz" if arr.shape[1] == 3 else [str(k) for k in range(arr.shape[1])]
    return {f"{key}_{c}": arr[:, k] for k, c in enumerate(names)}


def write_mesh(
    path,
    V,
    F,
    point_data: dict | None = None,
    cell_data: dict | None = None,
    *,
    overwrite: bool = False,
) -> Path:
    """Write a triangle mesh with optional per-vertex and per-face fields, atomically.

    **Arguments:**

    - `path`: `.vtk` (legacy VTK) or `.vtu` (XML) via meshio — ParaView opens
      both with all fields, vectors (#, 3) as vectors; `.ply` (binary) via
      trimesh, fields as scalar properties (vectors split into `name_x`,
      `name_y`, `name_z`); `.obj`, `.off`, `.stl` geometry only.
    - `V` #V by 3, `F` #F by 3 (quads are split).
    - `point_data`, `cell_data`: dicts of arrays with leading dimension #V / #F
      (scalars, vectors; higher shapes such as (#F, 2, 2) are flattened).
    - `overwrite`: replace an existing file (default: raise `FileExistsError`).

    **Returns:** the path written.
    """
    import trimesh

    from ._mesh_strain import check_mesh

    p = Path(path)
    ext = p.suffix.lower()
    if ext not in WRITE_FORMATS:
        raise ValueError(f"path must end in one of {', '.join(WRITE_FORMATS)}, got {str(p)!r}")
    V, F = check_mesh(V, triangulate(V, F), "V", "F", allow_degenerate=True)
    V = np.asarray(V, dtype=np.float64)
    pdata = _check_data(point_data, len(V), "#V", "point_data")
    cdata = _check_data(cell_data, len(F), "#F", "cell_data")
    if (pdata or cdata) and ext not in FIELD_FORMATS:
        raise ValueError(
            f"{ext} files hold no fields; write point_data/cell_data to one of {FIELD_FORMATS}"
        )
    with atomic_output(p, overwrite) as tmp:
        if ext in (".vtk", ".vtu"):
            import meshio

            mesh = meshio.Mesh(
                V,
                [("triangle", F.astype(np.int64))],
                point_data=pdata,
                cell_data={k: [v] for k, v in cdata.items()},
            )
            mesh.write(tmp, file_format="vtk" if ext == ".vtk" else "vtu")
        else:
            mesh = trimesh.Trimesh(V, F, process=False)
            for key, arr in pdata.items():
                for name, col in _components(key, arr).items():
                    mesh.vertex_attributes[name] = np.asarray(col, dtype=np.float64)
            for key, arr in cdata.items():
                for name, col in _components(key, arr).items():
                    mesh.face_attributes[name] = np.asarray(col, dtype=np.float64)
            kwargs = {"encoding": "binary", "include_attributes": True} if ext == ".ply" else {}
            data = mesh.export(file_type=ext[1:], **kwargs)
            with open(tmp, "wb") as fh:
                fh.write(data if isinstance(data, bytes) else data.encode())
    return p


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
    from ._mesh_strain import face_to_vertex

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
