"""`MeshSurface.distortion()` on a closed mesh (the sphere domain) — it called the uv version
and failed (issue 27: every domain reports its parameterisation's distortion)."""

import warnings

import numpy as np
import trimesh

from jaxstrain import MeshSurface
from tests.mesh_fixtures import heart


def test_round_sphere_is_even_and_conformal():
    s = trimesh.creation.icosphere(3)
    d = MeshSurface(s.vertices, s.faces).distortion()
    assert d["flipped"] == 0
    assert abs(d["area_max"] - 1) < 0.02 and abs(d["area_min"] - 1) < 0.02
    assert d["angle_max"] < 1.02 and abs(d["cell_share_max"] - 1) < 0.02


def test_an_uneven_map_is_reported():
    s = trimesh.creation.icosphere(3)
    X = np.asarray(s.vertices) / np.linalg.norm(s.vertices, axis=1, keepdims=True)
    squeezed = X + [0.0, 0.0, 0.6]  # a bijective map that crowds the south of the surface
    squeezed /= np.linalg.norm(squeezed, axis=1, keepdims=True)
    d = MeshSurface(s.vertices, s.faces, uv=squeezed).distortion(6)
    assert d["area_max"] > 2.0 and d["area_min"] < 0.5 and d["cell_share_max"] > 1.5
    assert d["flipped"] == 0


def test_stretched_sphere_has_angle_distortion_and_capped_lv_reports():
    s = trimesh.creation.icosphere(3)
    d = MeshSurface(np.asarray(s.vertices) * [1.0, 1.5, 2.5], s.faces).distortion()
    assert d["angle_median"] > 1.3
    V, F = heart(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the capping's line
        lv = MeshSurface(V, F)
    d = lv.distortion()
    assert lv.domain == "sphere" and d["flipped"] == 0 and d["cell_share_max"] < 1.5
    assert set(d) == set(MeshSurface(V, F, holes="keep").distortion())
