"""Input files of the command line (meshes, pins) and mesh outputs with fields."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._mesh._io import READ_FORMATS
from ._common import InputError, one_line


def load_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a mesh file; return `(V, F)` (triangles) or raise `InputError` naming the file.

    Checks: the file exists, is a file, is not empty, parses as a mesh with at
    least one face, has finite vertex coordinates, face indices in range and
    no zero-area faces. Vertex `i` is the file's vertex `i` (`read_mesh`: no
    merging, unreferenced vertices kept, texture seams not split), so vertex `i`
    of two frames of one template still correspond and per-vertex outputs line
    up with the input file.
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
    try:
        V, F = _read_mesh(p)
    except InputError:
        raise
    except Exception as err:  # noqa: BLE001 - any parser failure is an unreadable file
        msg = one_line(err).replace(f"cannot read mesh file {str(p)!r}: ", "")
        raise InputError(f"{p}: cannot read mesh: {msg}") from err
    try:
        V, F = check_mesh(V, F, "the mesh", "the file")
    except ValueError as err:
        raise InputError(f"{p}: {one_line(err)}") from err
    return V, F


def missing_faces_note(F, nv: int) -> str:
    """For errors about a mesh's shape: a note when many vertices are in no face (truncated?)."""
    unused = int(np.count_nonzero(~used_vertices(F, nv)))
    if not unused:
        return ""
    return (
        f" ({unused} of {nv} vertices are used by no face: is the file truncated or missing faces?)"
    )


def _read_mesh(p: Path) -> tuple[np.ndarray, np.ndarray]:
    from .._mesh._io import read_mesh

    V, F = read_mesh(p)
    return np.asarray(V, float), np.asarray(F)


def used_vertices(F, nv: int) -> np.ndarray:
    """Boolean (#V,): vertices some face uses."""
    used = np.zeros(nv, bool)
    used[np.asarray(F).ravel()] = True
    return used


def compact(V, F) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`(V', F', keep)`: the vertices some face uses, renumbered; `keep` indexes them in `V`."""
    keep = np.flatnonzero(used_vertices(F, len(V)))
    new = np.full(len(V), -1, np.int64)
    new[keep] = np.arange(keep.size)
    return np.asarray(V)[keep], new[np.asarray(F)], keep


def warn_unused(path, F, nv: int) -> np.ndarray | None:
    """Warn once when the file has vertices no face uses; returns their indices (or `None`)."""
    import warnings

    unused = np.flatnonzero(~used_vertices(F, nv))
    if not unused.size:
        return None
    warnings.warn(
        f"{path}: {unused.size} of {nv} vertices are used by no face (first: "
        f"{unused[:5].tolist()}); they are kept so that vertex numbers match the file, with "
        "NaN in every per-vertex output",
        UserWarning,
        stacklevel=2,
    )
    return unused


# `pair_checks` warns where two meshes' sizes (bounding-box diagonals) differ by more than this
# factor: frames of one object in different units (mm vs m: 1000).
UNIT_RATIO = 100.0


def pair_checks(paths, meshes) -> list:
    """Checks of the later meshes against the first: one warning line where a mesh's size
    differs from the first's by more than `UNIT_RATIO` (units?), and where its faces are the
    first's each reversed (an inside-out copy: it then takes the first's faces, so that vertex i
    pairs with vertex i as for one connectivity). **Returns:** the meshes, those replaced."""
    import warnings

    from .._mesh._align import inside_out

    def size(V, F):
        U = np.asarray(V, np.float64)[np.unique(np.asarray(F))] if len(F) else np.asarray(V, np.float64)
        return float(np.linalg.norm(U.max(0) - U.min(0))) if len(U) else 0.0

    out = list(meshes)
    V0, F0 = meshes[0]
    s0 = size(V0, F0)
    for k in range(1, len(meshes)):
        V, F = meshes[k]
        sk = size(V, F)
        if s0 > 0 and sk > 0 and max(sk / s0, s0 / sk) > UNIT_RATIO:
            warnings.warn(
                f"{paths[k]}: its size ({sk:.4g}, bounding-box diagonal) is {sk / s0:.3g} x "
                f"{paths[0]}'s ({s0:.4g}): units differ? (mm vs m); the strain measures the ratio as stretch",
                UserWarning, stacklevel=2,
            )
        if V.shape == V0.shape and inside_out(F0, F):
            warnings.warn(
                f"{paths[k]}: its faces are {paths[0]}'s, each reversed (an inside-out copy of the "
                f"same connectivity): vertex i is paired with vertex i, through {paths[0]}'s faces",
                UserWarning, stacklevel=2,
            )
            out[k] = (V, F0)
    return out


def read_pins(path):
    """`(pins, lines)`: the pins of a text file, `s t` or `x y z` per line (one kind per file),
    and the line number of each. Separators: whitespace or commas; `#` starts a comment. Raises
    `InputError` naming the file and the line.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    try:
        text_lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{p}: cannot read pins ({one_line(err)})") from err
    rows, lines = [], []
    for n, line in enumerate(text_lines, 1):
        text = line.split("#", 1)[0].replace(",", " ").split()
        if not text:
            continue
        try:
            values = [float(x) for x in text]
        except ValueError:
            raise InputError(
                f"{p}: line {n}: expected numbers 's t' or 'x y z', got {line.strip()!r}"
            ) from None
        if len(values) not in (2, 3) or not all(np.isfinite(values)):
            raise InputError(
                f"{p}: line {n}: expected two finite numbers 's t' (a parameter point) or three "
                f"'x y z' (a point on the reference mesh), got {line.strip()!r}"
            )
        if rows and len(values) != len(rows[0]):
            raise InputError(
                f"{p}: line {n}: {len(values)} numbers after lines of {len(rows[0])}: one kind of "
                "pin per file ('s t' or 'x y z')"
            )
        if len(values) == 2 and not (0.0 <= values[1] <= 1.0):
            raise InputError(f"{p}: line {n}: t = {values[1]} is outside [0, 1]")
        rows.append(values)
        lines.append(n)
    if not rows:
        raise InputError(f"{p}: no pins found (expected lines 's t' or 'x y z')")
    return np.asarray(rows, float), lines


def pins_on_reference(path, pins, lines, reference, scale):
    """The reference parameter values of the pins: `s t` as they are (square or strip only),
    `x y z` points (the file's units) snapped to the reference mesh (closest point, as
    landmarks are), unit vectors on the sphere. Raises `InputError` naming the file and line."""
    from .._mesh._landmarks import snap_points

    sphere = reference.domain == "sphere"
    if pins.shape[1] == 2:
        if sphere:
            raise InputError(
                f"{path}: pins 's t' are parameter points of the square or strip, but the reference "
                "maps to the sphere (a closed or capped mesh): give points 'x y z' on the reference mesh"
            )
        return pins
    try:
        st = snap_points(reference, pins * scale, "pin")[0]
    except ValueError as err:
        msg = one_line(err)
        k = int(msg.split(":", 1)[0].split()[-1]) if msg.startswith("landmark ") else 0
        raise InputError(f"{path}: line {lines[k]}: {msg.split(': ', 1)[-1]} (the reference mesh)") from err
    if sphere:
        return st / np.linalg.norm(st, axis=1, keepdims=True)
    return st


class MeshInputs:
    """Meshes read for `relax` / `similarity`: the files' `(V, F)`, the `MeshSurface`s (of the
    vertices some face uses, all scaled by one power of 4 `scale`, holes treated as the library's
    `MeshSurface(holes=...)` treats them) and the used vertices."""

    def __init__(self, paths, surfaces, meshes, keeps, scale):
        self.paths, self.surfaces, self.meshes, self.keeps, self.scale = paths, surfaces, meshes, keeps, scale

    @property
    def capped(self) -> int:
        """The boundary loops the first surface's mesh capped (0 if none)."""
        return len(self.surfaces[0].repair.cap_loops)


def mesh_surfaces(paths, meshes=None, holes: str = "keep") -> MeshInputs:
    """`MeshSurface(V, F, holes=holes)`s of mesh files (or of `meshes`, their `(V, F)`, when
    given); meshes sharing the first one's connectivity share its UV (and its caps).

    Frames of one template (vertex i <-> vertex i) then start from that
    correspondence instead of from independent parameterisations.
    """
    from ._guards import check_precision, common_scale, seam_note

    meshes = [load_mesh(path) for path in paths] if meshes is None else meshes
    meshes = pair_checks(paths, meshes)
    scale = common_scale(meshes)
    for path, (V, F) in zip(paths, meshes, strict=True):
        check_precision(path, V, F, scale)
    note = seam_note(paths, meshes) if len({len(V) for V, _ in meshes}) > 1 else ""
    surfaces, keeps, first, first_F = [], [], None, None
    for path, (V, F) in zip(paths, meshes, strict=True):
        if first is None or not np.array_equal(F, first_F) or V.shape != meshes[0][0].shape:
            warn_unused(path, F, len(V))
        Vc, Fc, keep = compact(V, F)
        keeps.append(keep)
        try:
            if first is not None and np.array_equal(F, first_F) and V.shape == meshes[0][0].shape:
                surfaces.append(first.with_input_vertices(Vc * scale))
                continue
            surface = mesh_surface(path, Vc * scale, Fc, holes)
        except ValueError as err:
            raise InputError(
                f"{path}: {one_line(err)}{note}{missing_faces_note(F, len(V))}"
            ) from err
        if first is None:
            first, first_F = surface, F
        surfaces.append(surface)
    if holes == "auto":  # tubes kept on the strip capped where the others were (the library's rule)
        from .._mesh._caps import one_domain

        try:
            surfaces = one_domain(surfaces)
        except ValueError as err:
            raise InputError(f"the tubes kept on the strip cannot be capped as the others were ({one_line(err)})") from err
    if len(paths) > 2 and len({_topology(s) for s in surfaces}) > 1:
        groups = {}
        for path, surface in zip(paths, surfaces, strict=True):
            groups.setdefault(_topology(surface), []).append(str(path))
        raise InputError(
            "the meshes have different topology ("
            + "; ".join(f"{kind}: {', '.join(names)}" for kind, names in groups.items())
            + f"); no common parameter domain{note}"
        )
    for path, surface in zip(paths[1:], surfaces[1:], strict=True):
        same_domain(paths[0], path, surfaces[0], surface, note)
    return MeshInputs(list(paths), surfaces, meshes, keeps, scale)


DOMAIN_NAMES = {
    "square": "a disk (the square)",
    "strip": "a tube (the strip)",
    "sphere": "closed (the sphere)",
}


def _topology(surface) -> str:
    """The surface's domain in words, with the boundary loops its mesh capped."""
    caps = len(surface.repair.cap_loops)
    kind = DOMAIN_NAMES.get(surface.domain, surface.domain)
    return f"{caps} boundary loops, capped: {kind}" if caps else kind


def same_domain(path_a, path_b, a, b, note: str = "") -> None:
    """`InputError` unless the surfaces of two files share the parameter domain (and, capped, the
    number of capped loops: a tube capped is no disk capped)."""
    if _topology(a) != _topology(b):
        raise InputError(
            f"{path_a} and {path_b} have different topology ({path_a}: {_topology(a)}, "
            f"{path_b}: {_topology(b)}); no common parameter domain{note}"
        )


def write_mesh_fields(path: Path, V, F, point_data: dict, cell_data: dict, overwrite: bool) -> None:
    """Write a triangle mesh with per-vertex and per-face fields (PLY, VTK, VTU), atomically."""
    from .._mesh._io import write_mesh

    write_mesh(path, V, F, point_data=point_data, cell_data=cell_data, overwrite=overwrite)


def mesh_surface(path, V, F, holes: str = "keep"):
    """`MeshSurface(V, F, holes=holes)` (repaired, balanced uv, boundary loops capped where
    `holes` asks) of a file; its warnings (a repair) name the file, but not the capping's, which
    the commands report in their own lines. Errors propagate to the caller, which names the file
    with its own notes."""
    import warnings

    from .._mesh._surface import MeshSurface

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        surface = MeshSurface(V, F, holes=holes)
    caps = f"MeshSurface: {surface.repair.describe_caps()}"
    for w in caught:
        if not (surface.repair.cap_loops and str(w.message) == caps):
            warnings.warn_explicit(f"{path}: {w.message}", w.category, w.filename, w.lineno)
    return surface
