"""Mesh I/O: read OBJ/PLY/OFF/STL, write PLY/VTK with fields, atomic and no-overwrite."""

import os

import meshio
import numpy as np
import pytest
import trimesh

import jaxstrain
from jaxstrain import write_strain
from jaxstrain._mesh._io import read_mesh, write_mesh
from jaxstrain._strain._io import strain_point_data
from tests.mesh_fixtures import heart


@pytest.fixture(scope="module")
def box():
    m = trimesh.creation.box()
    return np.asarray(m.vertices, float), np.asarray(m.faces)


def _same_mesh(V, F, V2, F2, atol=1e-6):
    assert V2.shape == V.shape and F2.shape == F.shape
    np.testing.assert_allclose(V2, V, atol=atol)
    np.testing.assert_array_equal(F2, F)


@pytest.mark.parametrize("ext", [".obj", ".ply", ".off", ".vtk", ".vtu"])
def test_round_trip_keeps_vertex_order(tmp_path, box, ext):
    V, F = box
    p = write_mesh(tmp_path / f"m{ext}", V, F)
    _same_mesh(V, F, *read_mesh(p))


def test_stl_merges_duplicate_vertices(tmp_path, box):
    V, F = box
    p = write_mesh(tmp_path / "m.stl", V, F)
    V2, F2 = read_mesh(p)
    assert len(V2) == len(V) and len(F2) == len(F)
    # same triangles up to vertex renumbering
    np.testing.assert_allclose(
        np.sort(V2[F2].reshape(-1, 9), 0), np.sort(V[F].reshape(-1, 9), 0), atol=1e-6
    )


def test_heart_obj_reads(tmp_path):
    V, F = heart(0)
    p = write_mesh(tmp_path / "heart.ply", V, F)
    _same_mesh(V, F, *read_mesh(p), atol=1e-4)  # PLY stores float32 coordinates (mm)


def test_fields_vtk_and_ply(tmp_path):
    V0, F = heart(0)
    V8, _ = heart(8)
    field = jaxstrain.mesh_strain(V0, V8, F)
    p = write_strain(tmp_path / "s.vtk", V0, F, field)
    m = meshio.read(p)
    for k in ("E1", "E2", "dir1", "dir2", "energy", "J"):
        assert k in m.point_data and k in m.cell_data
    np.testing.assert_allclose(m.cell_data["E1"][0], np.asarray(field.E1), rtol=1e-6, atol=1e-7)
    assert m.cell_data["dir1"][0].shape == (len(F), 3)
    q = write_strain(tmp_path / "s.ply", V0, F, field, where="face")
    faces = trimesh.load(q, process=False, force="mesh").metadata["_ply_raw"]["face"]["data"]
    np.testing.assert_allclose(faces["E2"], np.asarray(field.E2), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(faces["dir1_z"], np.asarray(field.dir1)[:, 2], atol=1e-6)


def test_vertex_strain_of_uniform_stretch_is_exact():
    V, F, _ = _plane()
    field = jaxstrain.mesh_strain(V, V * np.array([1.3, 0.8, 1.0]), F)
    pd = strain_point_data(field, V, F)
    np.testing.assert_allclose(pd["E1"], 0.5 * (1.3**2 - 1), atol=1e-5)
    np.testing.assert_allclose(pd["E2"], 0.5 * (0.8**2 - 1), atol=1e-5)
    np.testing.assert_allclose(np.abs(pd["dir1"][:, 0]), 1.0, atol=1e-5)
    np.testing.assert_allclose(pd["J"], 1.3 * 0.8, atol=1e-5)


def _plane(n=6):
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    V = np.stack([u.ravel(), v.ravel(), np.zeros(n * n)], 1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    a = (i * n + j).ravel()
    F = np.concatenate([np.stack([a, a + n, a + n + 1], 1), np.stack([a, a + n + 1, a + 1], 1)])
    return V, F, V[:, :2]


def test_no_overwrite_and_atomic(tmp_path, box):
    V, F = box
    p = tmp_path / "m.vtk"
    write_mesh(p, V, F)
    before = p.read_bytes()
    with pytest.raises(FileExistsError, match="overwrite=True"):
        write_mesh(p, 2 * V, F)
    assert p.read_bytes() == before
    write_mesh(p, 2 * V, F, overwrite=True)
    np.testing.assert_allclose(read_mesh(p)[0], 2 * V)
    # a failing write leaves the target and no temporary files behind
    with pytest.raises(ValueError, match="point_data"):
        write_mesh(tmp_path / "bad.vtk", V, F, point_data={"x": np.zeros(3)})
    assert sorted(os.listdir(tmp_path)) == ["m.vtk"]


def test_write_errors(tmp_path, box):
    V, F = box
    with pytest.raises(ValueError, match="must end in one of"):
        write_mesh(tmp_path / "m.xyz", V, F)
    with pytest.raises(ValueError, match="hold no fields"):
        write_mesh(tmp_path / "m.obj", V, F, cell_data={"a": np.zeros(len(F))})
    with pytest.raises(FileNotFoundError, match="does not exist"):
        write_mesh(tmp_path / "nope" / "m.vtk", V, F)


def test_read_errors(tmp_path):
    with pytest.raises(ValueError, match=r"missing\.obj.*no such file"):
        read_mesh(tmp_path / "missing.obj")
    (tmp_path / "empty.ply").write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.ply.*empty"):
        read_mesh(tmp_path / "empty.ply")
    (tmp_path / "garbage.stl").write_bytes(os.urandom(300))
    with pytest.raises(ValueError, match=r"garbage\.stl"):
        read_mesh(tmp_path / "garbage.stl")
    (tmp_path / "garbage.off").write_text("this is not a mesh\n")
    with pytest.raises(ValueError, match=r"garbage\.off"):
        read_mesh(tmp_path / "garbage.off")
    (tmp_path / "nan.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    with pytest.raises(ValueError, match=r"nan\.obj.*NaN"):
        read_mesh(tmp_path / "nan.obj")
    (tmp_path / "points.obj").write_text("v 0 0 0\nv 1 0 0\n")
    with pytest.raises(ValueError, match=r"points\.obj"):
        read_mesh(tmp_path / "points.obj")
    with pytest.raises(ValueError, match="unknown format"):
        read_mesh(_touch(tmp_path / "x.txt"))
    with pytest.raises(ValueError, match="directory"):
        read_mesh(tmp_path)


def _touch(p):
    p.write_text("x")
    return p
