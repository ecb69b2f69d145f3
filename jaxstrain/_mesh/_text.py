"""Text mesh formats read faithfully: OBJ and OFF.

Vertex `i` of the result is the `i`-th vertex of the file: vertices no face uses are kept,
texture (`vt`) and normal (`vn`) indices do not split vertices (a texture seam leaves one
vertex), polygons are triangulated without degenerate triangles (`_polygons`), and a line
that does not parse is reported by its number (with a note when the file ends in the middle
of a line: truncated).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ._polygons import triangulate_faces


class MeshFileError(ValueError):
    """A mesh file that cannot be read; the message names the problem (and the line)."""


class MeshFileWarning(UserWarning):
    """A mesh file read with an interpretation the user should know about."""


def _lines(p: Path) -> tuple[list[str], bool]:
    kind = p.suffix.lower().lstrip(".").upper() or "mesh"
    data = p.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        try:
            text = data.decode("latin-1")
        except UnicodeDecodeError:  # pragma: no cover - latin-1 decodes anything
            raise MeshFileError(f"not a text {kind} file (binary or corrupt content)") from None
    if "\x00" in text:
        raise MeshFileError(f"not a text {kind} file (binary or corrupt content)")
    return text.splitlines(), not text.endswith(("\n", "\r"))


def _bad_line(n: int, what: str, line: str, last: bool, unterminated: bool):
    cut = (
        "; the file ends in the middle of this line: it looks truncated"
        if last and unterminated
        else ""
    )
    shown = line.strip()
    shown = shown if len(shown) <= 60 else shown[:57] + "..."
    raise MeshFileError(f"cannot parse line {n} ({what}): {shown!r}{cut}")


def read_obj(p: Path) -> tuple[np.ndarray, np.ndarray]:
    """`(V, F)` of a Wavefront OBJ file (`v` and `f` lines; others are skipped)."""
    lines, unterminated = _lines(p)
    last_n = len(lines)
    while last_n > 0 and not lines[last_n - 1].strip():
        last_n -= 1
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    face_lines: list[int] = []
    zero = negative = False
    joined, start = "", 0
    for n, raw in enumerate(lines, 1):
        line = raw.split("#", 1)[0]
        if line.rstrip().endswith("\\"):  # continuation line
            joined += line.rstrip()[:-1] + " "
            start = start or n
            continue
        if joined:
            line, joined = joined + line, ""
        first, start = start or n, 0
        parts = line.split()
        if not parts:
            continue
        key = parts[0]
        if key == "v":
            if len(parts) < 4:
                _bad_line(first, "a vertex needs 3 coordinates", raw, n == last_n, unterminated)
            try:
                verts.append([float(x) for x in parts[1:4]])
            except ValueError:
                _bad_line(first, "vertex coordinates must be numbers", raw, n == last_n, unterminated)
        elif key in ("f", "fo"):
            if len(parts) < 4:
                _bad_line(first, "a face needs at least 3 vertices", raw, n == last_n, unterminated)
            idx = []
            try:
                for tok in parts[1:]:
                    i = int(tok.split("/", 1)[0])
                    if i < 0:
                        negative = True
                        i = len(verts) + i  # relative: -1 is the last vertex so far
                    else:
                        zero = zero or i == 0
                        i -= 1
                    idx.append(i)
            except ValueError:
                _bad_line(first, "face indices must be integers", raw, n == last_n, unterminated)
            faces.append(idx)
            face_lines.append(first)
    V = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    if zero:
        if negative:
            raise MeshFileError(
                "face indices include 0 and negative (relative) indices; OBJ counts vertices "
                "from 1, so 0 is not a vertex"
            )
        # a 0-based file: every index was shifted down by one; shift back
        faces = [[i + 1 for i in f] for f in faces]
        top = max(max(f) for f in faces)
        if top >= len(V):
            raise MeshFileError(
                f"face indices run from 0 to {top}, but the file has {len(V)} vertices: neither "
                "1-based (OBJ) nor 0-based numbering fits"
            )
        warnings.warn(
            f"{p}: face indices start at 0, which OBJ does not allow (it counts from 1); read "
            "as 0-based indices (vertex 0 is the first 'v' line)",
            MeshFileWarning,
            stacklevel=3,
        )
    _check_range(faces, face_lines, len(V), unterminated, 0 if zero else 1)
    if unterminated:
        _warn_unterminated(p, "faces" if faces else "faces (it has none)")
    F, _ = triangulate_faces(V, faces)
    return V, F


def _warn_unterminated(p, what: str) -> None:
    warnings.warn(
        f"{p}: the file does not end with a line break: if it was cut short, {what} are missing",
        MeshFileWarning,
        stacklevel=4,
    )


def _check_range(faces, face_lines, nv: int, unterminated: bool, base: int) -> None:
    """Face indices (0-based here) in range; the message counts as the file does (`base`)."""
    for f, n in zip(faces, face_lines, strict=True):
        if min(f) < 0 or max(f) >= nv:
            bad = [i for i in f if i < 0 or i >= nv][0]
            hint = " (the file looks truncated)" if unterminated else ""
            raise MeshFileError(
                f"line {n}: a face uses vertex {bad + base} but the file has {nv} vertices "
                f"(numbered from {base}){hint}"
            )


def read_off(p: Path) -> tuple[np.ndarray, np.ndarray]:
    """`(V, F)` of an OFF file (0-based faces of any size; colours skipped)."""
    lines, unterminated = _lines(p)
    rows = []  # (line number, tokens) of the non-comment lines
    for n, raw in enumerate(lines, 1):
        parts = raw.split("#", 1)[0].split()
        if parts:
            rows.append((n, parts, raw))
    if not rows:
        raise MeshFileError("no OFF header")
    n0, head, raw0 = rows[0]
    if not head[0].upper().endswith("OFF"):
        raise MeshFileError(f"line {n0}: expected the header 'OFF', got {raw0.strip()[:40]!r}")
    if head[0].upper() not in ("OFF", "COFF", "NOFF", "CNOFF", "STOFF"):
        raise MeshFileError(f"line {n0}: unsupported OFF variant {head[0]!r}")
    counts = head[1:] if len(head) > 1 else None
    body = rows[1:]
    if counts is None:
        if not body:
            raise MeshFileError("no vertex and face counts after the header")
        n1, counts, raw1 = body[0]
        body = body[1:]
    else:
        n1, raw1 = n0, raw0
    try:
        nv, nf = int(counts[0]), int(counts[1])
    except (ValueError, IndexError):
        raise MeshFileError(f"line {n1}: expected 'nvertices nfaces nedges', got {raw1.strip()!r}") from None
    last = len(body) - 1
    if len(body) < nv + nf:
        have_v = min(len(body), nv)
        raise MeshFileError(
            f"the header promises {nv} vertices and {nf} faces, but the file ends after "
            f"{have_v} vertices and {max(len(body) - nv, 0)} faces: truncated"
        )
    V = np.empty((nv, 3))
    for k in range(nv):
        n, parts, raw = body[k]
        if len(parts) < 3:
            _bad_line(n, "a vertex needs 3 coordinates", raw, k == last, unterminated)
        try:
            V[k] = [float(x) for x in parts[:3]]
        except ValueError:
            _bad_line(n, "vertex coordinates must be numbers", raw, k == last, unterminated)
    faces, face_lines = [], []
    for k in range(nv, nv + nf):
        n, parts, raw = body[k]
        try:
            m = int(parts[0])
            idx = [int(x) for x in parts[1 : 1 + m]]
        except ValueError:
            _bad_line(n, "face indices must be integers", raw, k == last, unterminated)
        if m < 3 or len(idx) < m:
            _bad_line(n, f"a face of {m} vertices", raw, k == last, unterminated)
        faces.append(idx)
        face_lines.append(n)
    if not faces:
        return V, np.zeros((0, 3), np.int64)
    _check_range(faces, face_lines, nv, unterminated, 0)
    F, _ = triangulate_faces(V, faces)
    return V, F
