"""Input files of the command line (meshes, pins) and mesh outputs with fields."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._mesh._io import READ_FORMATS
from ._common import InputError, one_line


def load_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle (or quad) mesh file; return `(V, F)` or raise `InputError` naming the file.

    Checks: the file exists, is a file, is not empty, parses as a mesh with at
    least one face, has finite vertex coordinates, face indices in range and
    no zero-area faces. Vertex order is kept (no merging), so vertex `i` of
    two frames of one template still correspond.
    """
    from .._mesh._checks import check_mesh

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if p.is_dir():
        raise InputError(f"{p}: is a folder, expected a mesh file")
    if p.stat().st_size == 0:
        raise InputError(f"{p}: file is empty")
    if p.suffix.lower() not in READ_FORMATS:
        raise InputError(
            f"{p}: unsupported mesh format {p.suffix or '(no extension)'!r}; "
            f"use one of {', '.join(READ_FORMATS)}"
        )
    if p.suffix.lower() in (".obj", ".off"):
        try:
            with open(p, encoding="utf-8") as fh:
                fh.read()
        except UnicodeDecodeError:
            raise InputError(
                f"{p}: not a text {p.suffix.lower()[1:].upper()} file (binary or corrupt content)"
            ) from None
    try:
        V, F = _read_mesh(p)
    except InputError:
        raise
    except Exception as err:  # noqa: BLE001 - any parser failure is an unreadable file
        msg = one_line(err)
        raise InputError(msg if str(p) in msg else f"{p}: cannot read mesh ({msg})") from err
    if V.ndim != 2 or V.shape[0] == 0:
        raise InputError(f"{p}: no vertices found (not a mesh file?)")
    if F.ndim != 2 or F.shape[0] == 0:
        raise InputError(f"{p}: no faces found (not a mesh file, or a point cloud?)")
    if not np.all(np.isfinite(V)):
        bad = np.flatnonzero(~np.all(np.isfinite(V), axis=1))
        raise InputError(
            f"{p}: {bad.size} vertices have NaN or inf coordinates (first: {bad[:5].tolist()})"
        )
    if F.shape[1] == 4:
        from .._mesh._checks import triangulate

        F = np.asarray(triangulate(V, F))
    try:
        V, F = check_mesh(V, F, "vertices", "faces")
    except ValueError as err:
        raise InputError(f"{p}: {one_line(err)}") from err
    return V, F


def _read_mesh(p: Path) -> tuple[np.ndarray, np.ndarray]:
    from .._mesh._io import read_mesh

    V, F = read_mesh(p)
    return np.asarray(V, float), np.asarray(F)


def load_pins(path) -> np.ndarray:
    """Reference parameter points `(k, 2)` from a text file: two numbers `s t` per line.

    Separators: whitespace or commas; `#` starts a comment. Raises
    `InputError` naming the file and the line.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{p}: cannot read pins ({one_line(err)})") from err
    rows = []
    for n, line in enumerate(lines, 1):
        text = line.split("#", 1)[0].replace(",", " ").split()
        if not text:
            continue
        try:
            values = [float(x) for x in text]
        except ValueError:
            raise InputError(
                f"{p}: line {n}: expected two numbers 's t', got {line.strip()!r}"
            ) from None
        if len(values) != 2 or not all(np.isfinite(values)):
            raise InputError(
                f"{p}: line {n}: expected two finite numbers 's t', got {line.strip()!r}"
            )
        if not (0.0 <= values[1] <= 1.0):
            raise InputError(f"{p}: line {n}: t = {values[1]} is outside [0, 1]")
        rows.append(values)
    if not rows:
        raise InputError(f"{p}: no pins found (expected lines 's t')")
    return np.asarray(rows, float)


def write_mesh_fields(path: Path, V, F, point_data: dict, cell_data: dict, overwrite: bool) -> None:
    """Write a triangle mesh with per-vertex and per-face fields (PLY, VTK, VTU), atomically."""
    from .._mesh._io import write_mesh

    write_mesh(path, V, F, point_data=point_data, cell_data=cell_data, overwrite=overwrite)
