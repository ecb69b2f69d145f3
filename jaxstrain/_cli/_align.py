"""The command line's `--align` and `--landmarks`: the landmark file, its errors, the alignment
of two meshes and how it is reported."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ._common import InputError, one_line


def align_mode(args):
    """`"auto"` or `None` from `--align`."""
    return None if getattr(args, "align", "auto") == "none" else "auto"


def load_landmarks(path):
    """Landmarks from a text file and the line number of each: `(landmarks, lines)`.

    `landmarks` is an integer array (k, 2) of vertex pairs or a pair of (k, 3) point arrays.
    Separators: whitespace or commas; `#` starts a comment. Raises `InputError` naming the file
    and the line.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    try:
        text = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{p}: cannot read landmarks ({one_line(err)})") from err
    rows, lines, width = [], [], None
    for n, line in enumerate(text, 1):
        fields = line.split("#", 1)[0].replace(",", " ").split()
        if not fields:
            continue
        if len(fields) not in (2, 6):
            raise InputError(
                f"{p}: line {n}: expected 'i j' (two vertex indices) or 'x y z x y z' (two points), "
                f"got {line.strip()!r}"
            )
        if width is not None and len(fields) != width:
            raise InputError(
                f"{p}: line {n}: {len(fields)} numbers, but line {lines[0]} has {width}; use one kind "
                "of landmark per file (vertex pairs or point pairs)"
            )
        width = len(fields)
        try:
            values = [int(x) for x in fields] if width == 2 else [float(x) for x in fields]
        except ValueError:
            what = "two integer vertex indices 'i j'" if width == 2 else "six numbers 'x y z x y z'"
            raise InputError(f"{p}: line {n}: expected {what}, got {line.strip()!r}") from None
        if width == 6 and not all(np.isfinite(values)):
            raise InputError(f"{p}: line {n}: NaN or inf in {line.strip()!r}")
        rows.append(values)
        lines.append(n)
    if not rows:
        raise InputError(f"{p}: no landmarks found (expected lines 'i j' or 'x y z x y z')")
    if width == 2:
        return np.asarray(rows, np.int64), lines
    P = np.asarray(rows, float)
    return (P[:, :3], P[:, 3:]), lines


def landmark_error(err: ValueError, path, lines) -> InputError:
    """A landmark `ValueError` (`landmark k: ...`) as one line naming the file and line of `k`."""
    msg = one_line(err)
    m = re.match(r"landmark (\d+)\b", msg) or re.search(r"\blandmark (\d+)\b", msg)
    if m and int(m.group(1)) < len(lines):
        return InputError(f"{path}: line {lines[int(m.group(1))]}: {msg}")
    return InputError(f"{path}: {msg}")


def read_landmarks(args):
    """`(landmarks, lines)` from `--landmarks`, or `(None, [])`."""
    if not getattr(args, "landmarks", None):
        return None, []
    return load_landmarks(args.landmarks)


def in_surface_units(landmarks, keeps, sizes, scale):
    """Landmarks of the files as the `MeshSurface`s built from them see them: vertex indices
    renumbered past the vertices in no face (`keeps[i]`: the vertices of mesh i that faces use,
    `sizes[i]`: its number of vertices), points multiplied by the meshes' common `scale`.
    An index out of range or a vertex in no face is a `ValueError` naming the landmark."""
    if landmarks is None:
        return None
    if isinstance(landmarks, tuple):
        return tuple(np.asarray(P, np.float64) * scale for P in landmarks)
    L = np.asarray(landmarks, np.int64).copy()
    for col, who in enumerate(("reference", "deformed")):
        keep, nv = keeps[col], int(sizes[col])
        new = np.full(nv, -1, np.int64)
        new[keep] = np.arange(len(keep))
        bad = np.flatnonzero((L[:, col] < 0) | (L[:, col] >= nv))
        if bad.size:
            k = int(bad[0])
            raise ValueError(
                f"landmark {k}: {who} vertex {int(L[k, col])} is out of range [0, {nv - 1}]"
            )
        bad = np.flatnonzero(new[L[:, col]] < 0)
        if bad.size:
            k = int(bad[0])
            raise ValueError(
                f"landmark {k}: {who} vertex {int(L[k, col])} is in no face of its mesh"
            )
        L[:, col] = new[L[:, col]]
    return L


def align_meshes(args, ref, dfm, landmarks=None, lines=()):
    """`(deformed, alignment)` for `--align` / `--landmarks` (landmark errors name the line)."""
    from .._mesh._align import align_pair

    try:
        return align_pair(ref, dfm, align_mode(args), landmarks)
    except ValueError as err:
        if str(err).startswith("align: "):  # no valid map of the deformed mesh for that alignment
            msg = one_line(err).removeprefix("align: ").replace("align=None", "--align none")
            raise InputError(f"{args.deformed}: {msg}") from err
        if landmarks is not None and "landmark" in str(err):
            raise landmark_error(err, args.landmarks, list(lines)) from err
        raise


def align_sphere_meshes(args, ref, dfm, same: bool, landmarks=None, lines=()):
    """`(deformed, alignment)` of two closed meshes: over the sphere's rotations and a reflection
    (`--align none` or the same faces: the maps as computed, `alignment` `None`)."""
    from .._mesh._sphere_align import align_sphere, warn_if_mirror

    if align_mode(args) is None or (same and landmarks is None):
        return dfm, None
    try:
        aligned, alignment = align_sphere(ref, dfm, landmarks, warn=landmarks is not None)
    except ValueError as err:
        if landmarks is not None and "landmark" in str(err):
            raise landmark_error(err, args.landmarks, list(lines)) from err
        raise
    if landmarks is not None:
        return aligned, alignment
    warn_if_mirror(alignment, 2)  # one line, as relax says it
    # as relax decides (and warns about a tie): the least strain energy after a coarse relaxation
    # from each close alternative, so that a symmetric shape is never passed off as certain
    from .._pairing._sphere_api import choose_by_relaxation, closest_starts, smooth_if_mesh
    from .._surfaces._rotated import RotatedSphereSurface

    smooth = smooth_if_mesh(ref), smooth_if_mesh(dfm)
    alignment = choose_by_relaxation(*smooth, alignment, closest_starts((ref, dfm), *smooth))
    return RotatedSphereSurface(dfm, alignment.rotation), alignment


def describe(alignment) -> dict | None:
    """The alignment for the JSON summary (`None`: nothing aligned)."""
    return None if alignment is None else alignment.as_dict()


def alignment_line(alignment) -> list[str]:
    """The alignment as a line of the text summary (none where nothing was aligned)."""
    return [] if alignment is None else [f"  alignment: {alignment.describe()}"]
