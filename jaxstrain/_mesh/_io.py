"""Mesh files: read OBJ/OFF (parsed here), PLY/STL (trimesh), VTK/VTU (meshio); write PLY/VTK/VTU with fields.

Writes are atomic (a temporary file in the target's folder, then a rename or
hard link) and never replace an existing file unless `overwrite=True`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._util.atomic import atomic_output
from ._checks import triangulate
from ._polygons import triangulate_faces
from ._text import MeshFileError, read_obj, read_off

READ_FORMATS = (".obj", ".ply", ".off", ".stl", ".vtk", ".vtu")
WRITE_FORMATS = (".ply", ".vtk", ".vtu", ".obj", ".off", ".stl")
FIELD_FORMATS = (".ply", ".vtk", ".vtu")


def _fail(path, why: str):
    raise ValueError(f"cannot read mesh file {str(path)!r}: {why}")


def read_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh: `(V, F)`, #V by 3 float64 and #F by 3 int64.

    Vertex `i` is the file's vertex `i` wherever the format numbers vertices:

    - OBJ and OFF are parsed here: vertices no face uses are kept, texture and
      normal indices (`f 1/1/1 ...`) do not split vertices, an OBJ whose face
      indices start at 0 (0-based, which OBJ does not allow) is read as 0-based
      with a warning, and a line that does not parse raises naming its number
      (and whether the file looks truncated).
    - PLY through `trimesh` (vertex order kept), STL through `trimesh` with
      duplicate corners merged (STL stores every triangle's corners separately,
      so its vertices are numbered in order of first use), VTK/VTU through meshio.

    Polygons are triangulated without degenerate triangles (quads by the
    diagonal that keeps both triangles non-degenerate, larger polygons by ear
    clipping), their triangles in the order of the polygons. Raises
    `ValueError` naming the file when it is missing, empty, unreadable, not a
    surface mesh or holds NaN/inf coordinates.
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
        if ext == ".obj":
            V, F = read_obj(p)
        elif ext == ".off":
            V, F = read_off(p)
        elif ext in (".vtk", ".vtu"):
            V, F = _read_meshio(p)
        else:
            V, F = _read_trimesh(p, ext)
    except MeshFileError as err:
        _fail(p, str(err))
    except ValueError as err:
        if str(err).startswith("cannot read mesh file"):
            raise
        _fail(p, f"{type(err).__name__}: {err}")
    except Exception as err:  # noqa: BLE001 - any parser failure is a bad file
        _fail(p, f"{type(err).__name__}: {err}")
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        _fail(p, f"no vertices (got an array of shape {V.shape})")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        _fail(
            p,
            f"no faces: the file has {len(V)} vertices but no faces (a point cloud or line "
            "set is not a surface mesh)",
        )
    if not np.all(np.isfinite(V)):
        bad = np.flatnonzero(~np.all(np.isfinite(V), axis=1))
        _fail(p, f"NaN or inf coordinates at vertices {bad[:5].tolist()}")
    if F.min() < 0 or F.max() >= len(V):
        _fail(p, f"face indices out of range [0, {len(V) - 1}]")
    return V, F


def _read_trimesh(p: Path, ext: str):
    if ext == ".obj":  # a plain triangle OBJ without importing trimesh (the same arrays)
        from ._obj import read_plain_obj

        plain = read_plain_obj(p)
        if plain is not None:
            return plain
    import trimesh

    mesh = trimesh.load(str(p), process=False, force="mesh")
    if not isinstance(mesh, trimesh.Trimesh):
        _fail(p, f"not a surface mesh (trimesh loaded a {type(mesh).__name__})")
    if ext == ".stl":
        mesh.merge_vertices()
    V = np.asarray(mesh.vertices, dtype=np.float64)
    polygons = _ply_polygons(mesh) if ext == ".ply" else None
    if polygons is not None:  # trimesh fans polygons (degenerate triangles) and reorders them
        return V, triangulate_faces(V, polygons)[0]
    F = np.asarray(mesh.faces, dtype=np.int64)
    return V, F.reshape(-1, 3) if F.size else np.zeros((0, 3), np.int64)


def _ply_polygons(mesh):
    """The PLY file's faces as lists (in file order) when any has more than 3 vertices."""
    raw = getattr(mesh, "metadata", {}).get("_ply_raw", {}).get("face", {}).get("data", {})
    for key in ("vertex_indices", "vertex_index"):
        faces = raw.get(key) if isinstance(raw, dict) else None
        if faces is None:
            continue
        faces = list(faces) if getattr(getattr(faces, "dtype", None), "kind", "") == "O" else np.asarray(faces)
        if isinstance(faces, np.ndarray):
            return faces.tolist() if faces.ndim == 2 and faces.shape[1] > 3 else None
        if any(len(f) > 3 for f in faces):
            return [np.asarray(f, np.int64).tolist() for f in faces]
    return None


def _read_meshio(p: Path):
    import meshio

    m = meshio.read(str(p))
    V = np.asarray(m.points, dtype=np.float64)
    if V.ndim == 2 and V.shape[1] == 2:
        V = np.column_stack([V, np.zeros(len(V))])
    faces = []
    for block in m.cells:
        if block.type == "triangle":
            faces += np.asarray(block.data, np.int64).tolist()
        elif block.type == "quad" or block.type.startswith("polygon"):
            faces += [list(f) for f in np.asarray(block.data, np.int64)]
    F = triangulate_faces(V, faces)[0] if faces else np.zeros((0, 3), np.int64)
    return V, F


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
    from ._checks import check_mesh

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
            import trimesh  # here: importing it costs most of a second, and VTK needs none of it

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


