"""The plain-OBJ reader gives trimesh's arrays (vertex order, unreferenced vertices kept) and
leaves every other OBJ to trimesh."""

from importlib.resources import files

import numpy as np
import pytest
import trimesh

import jaxstrain as js
from jaxstrain._mesh._obj import read_plain_obj

DATA = files("jaxstrain") / "data" / "heart-bivme"


def _trimesh(path):
    m = trimesh.load(str(path), process=False, force="mesh")
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


@pytest.mark.parametrize("name", ["patient1_LV_ENDOCARDIAL_000.obj", "patient1_EPICARDIAL_008.obj"])
def test_heart_frames_equal_trimesh(name):
    V, F = read_plain_obj(DATA / name)
    Vt, Ft = _trimesh(DATA / name)
    assert np.array_equal(V, Vt) and np.array_equal(F, Ft)
    V2, F2 = js.read_mesh(DATA / name)
    assert np.array_equal(V2, Vt) and np.array_equal(F2, Ft)


def test_comments_and_blank_lines(tmp_path):
    path = tmp_path / "m.obj"
    path.write_text("# c\nv 0 0 0\nv 1 0 0\n\nv 0 1 0\n   \nv 5 5 5\nf 1 2 3\nf 1 3 4\n")
    V, F = read_plain_obj(path)
    assert V.shape == (4, 3) and F.tolist() == [[0, 1, 2], [0, 2, 3]]
    Vt, Ft = _trimesh(path)
    assert np.array_equal(V, Vt) and np.array_equal(F, Ft)


@pytest.mark.parametrize(
    "text",
    [
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 4 3\n",  # a quad
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n",  # texture coordinates
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n",  # relative indices
        "o a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",  # an object name
        "v 0 0 0 1 0 0\nv 1 0 0 1 0 0\nv 0 1 0 1 0 0\nf 1 2 3\n",  # vertex colours
        "v 0 0 0\nv 1 0 0\nf 1 2 3\n",  # out of range
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 5 5 5\nf 1 2 3\n",  # an unreferenced vertex (trimesh drops it)
        "v 0 0 0\nv 1 0 0\nv 0 1 0\n  f 1 2 3\n",  # an indented line (trimesh skips it)
    ],
)
def test_anything_else_is_left_to_trimesh(tmp_path, text):
    path = tmp_path / "m.obj"
    path.write_text(text)
    assert read_plain_obj(path) is None
