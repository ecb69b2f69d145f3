"""A reader for plain OBJ files (`v x y z` and `f i j k` lines only), without trimesh.

Importing trimesh takes most of a second, more than the rest of a command-line run
reads and checks; most meshes a user hands the command line (e.g. the bundled heart
frames) are plain triangle OBJ files. Anything else (texture coordinates, normals,
polygons, groups, materials, relative indices, vertex colours) is left to trimesh:
`read_plain_obj` then returns `None`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def read_plain_obj(path) -> tuple[np.ndarray, np.ndarray] | None:
    """`(V, F)` (float64 #V by 3, int64 #F by 3, 0-based, file order) of a plain triangle OBJ
    file whose every vertex is in a face, or `None` when the file holds anything else (then
    trimesh reads it: it drops unreferenced vertices and renumbers the rest, for instance)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    vs, fs = [], []
    for line in text.splitlines():
        if not line or line[0] == "#" or line.isspace():
            continue
        if line.startswith("v "):
            vs.append(line[2:])
        elif line.startswith("f "):
            fs.append(line[2:])
        else:  # anything else, also an indented line (which trimesh's parser skips)
            return None
    if not vs or not fs or any("/" in f for f in fs):
        return None
    try:
        V = np.array(" ".join(vs).split(), dtype=np.float64)
        F = np.array(" ".join(fs).split(), dtype=np.int64)
    except ValueError:
        return None
    if V.size != 3 * len(vs) or F.size != 3 * len(fs):  # w or colours per vertex, polygons
        return None
    F = F.reshape(-1, 3) - 1
    if F.min() < 0 or F.max() >= len(vs):  # relative or out-of-range indices
        return None
    if np.bincount(F.ravel(), minlength=len(vs)).min() == 0:  # trimesh drops and renumbers
        return None
    return V.reshape(-1, 3), F
