"""Reading mesh files as other tools write them (issue 19): vertex numbers as in the file, 0-based
OBJ, texture seams, unreferenced vertices, polygons, truncated files, and the messages."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import jaxstrain as js
from jaxstrain._mesh._checks import check_mesh, face_areas
from jaxstrain._mesh._io import read_mesh
from jaxstrain._mesh._text import MeshFileWarning
from tests.mesh_fixtures import heart

V0, F0 = heart(0)
V8, _ = heart(8)
E1_MAX = float(np.max(js.mesh_strain(V0, V8, F0).E1))  # 0.724 (frame 0 -> 8, per face)


def _obj(path, V, F, base=1, extra=""):
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V]
    lines += ["f " + " ".join(str(int(i) + base) for i in f) for f in F]
    path.write_text(extra + "\n".join(lines) + "\n")
    return path


def test_heart_reference_value():
    assert 0.72 < E1_MAX < 0.73


def test_zero_based_obj_is_read_as_zero_based_with_a_warning(tmp_path):
    """Case 1: `f 0 1 2 ...` was read as 1-based (1571 vertices, E1 max 48.8); now 1572 and 0.724."""
    a, b = _obj(tmp_path / "a.obj", V0, F0, base=0), _obj(tmp_path / "b.obj", V8, F0, base=0)
    with pytest.warns(MeshFileWarning, match="start at 0.*0-based"):
        Va, Fa = read_mesh(a)
    with pytest.warns(MeshFileWarning):
        Vb, Fb = read_mesh(b)
    assert Va.shape == (1572, 3)
    np.testing.assert_array_equal(Fa, F0)
    np.testing.assert_array_equal(Fb, F0)
    assert float(np.max(js.mesh_strain(Va, Vb, Fa).E1)) == pytest.approx(E1_MAX, abs=1e-6)


def test_zero_based_indices_that_fit_neither_numbering_are_refused(tmp_path):
    p = tmp_path / "mixed.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\nf 1 2 3\n")
    with pytest.raises(ValueError, match="neither 1-based"):
        read_mesh(p)
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 -1\n")
    with pytest.raises(ValueError, match="0 is not a vertex"):
        read_mesh(p)


def test_unreferenced_vertex_is_kept_in_place(tmp_path):
    """Case 3: a vertex used by no face was dropped and every later row shifted by one."""
    k = 700
    V = np.insert(V0, k, [1e3, 1e3, 1e3], axis=0)
    F = np.where(F0 >= k, F0 + 1, F0)
    Vr, Fr = read_mesh(_obj(tmp_path / "u.obj", V, F))
    assert Vr.shape == (1573, 3)
    np.testing.assert_array_equal(Vr, V)
    np.testing.assert_array_equal(Fr, F)


def test_texture_seam_does_not_split_vertices(tmp_path):
    """Case 3: `vt` seams split a vertex (1572 -> 1573) when read by trimesh; the file has 1572."""
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V0]
    lines += [f"vt {i / 1572:.6f} 0.5" for i in range(1572)] + ["vt 0.999 0.5", "vn 0 0 1"]
    seam = np.flatnonzero((F0 == 10).any(axis=1))[:2]  # vertex 10 gets a second uv on two faces
    for n, f in enumerate(F0):
        tex = [1573 if (n in seam and i == 10) else i + 1 for i in f]
        lines.append("f " + " ".join(f"{i + 1}/{t}/1" for i, t in zip(f, tex, strict=True)))
    p = tmp_path / "seam.obj"
    p.write_text("\n".join(lines) + "\n")
    V, F = read_mesh(p)
    assert V.shape == (1572, 3)
    np.testing.assert_array_equal(F, F0)


def _tjunction_mesh(n=6):
    """Unit square: fine quads below, coarse quads above whose bottom edge carries a midpoint of
    the fine row: valid pentagons with a straight corner (T-junction). A fan from the first
    corner gives degenerate triangles."""
    V, idx, faces = [], {}, []

    def vid(x, y):
        key = (round(x, 12), round(y, 12))
        if key not in idx:
            idx[key] = len(V)
            V.append([x, y, 0.0])
        return idx[key]

    xs_f, xs_c, rows = np.linspace(0, 1, 2 * n + 1), np.linspace(0, 1, n + 1), n // 2
    for j in range(rows):
        y0, y1 = 0.5 * j / rows, 0.5 * (j + 1) / rows
        for i in range(2 * n):
            faces.append([vid(xs_f[i], y0), vid(xs_f[i + 1], y0), vid(xs_f[i + 1], y1), vid(xs_f[i], y1)])
    for j in range(rows):
        y0, y1 = 0.5 + 0.5 * j / rows, 0.5 + 0.5 * (j + 1) / rows
        for i in range(n):
            a, b = xs_c[i], xs_c[i + 1]
            bottom = [vid(a, y0), vid(0.5 * (a + b), y0), vid(b, y0)] if j == 0 else [vid(a, y0), vid(b, y0)]
            faces.append(bottom + [vid(b, y1), vid(a, y1)])
    return np.array(V), faces


@pytest.mark.parametrize("ext", ["obj", "off", "ply"])
def test_polygons_are_triangulated_without_degenerate_triangles(tmp_path, ext):
    """'vertices has 50 zero-area faces of faces' for a valid polygon mesh: the fan made them."""
    V, faces = _tjunction_mesh()
    p = tmp_path / f"poly.{ext}"
    vtx = [f"{x} {y} {z}" for x, y, z in V]
    if ext == "obj":
        p.write_text("\n".join(["v " + v for v in vtx] + ["f " + " ".join(str(i + 1) for i in f) for f in faces]) + "\n")
    else:
        body = vtx + [f"{len(f)} " + " ".join(map(str, f)) for f in faces]
        head = (
            f"OFF\n{len(V)} {len(faces)} 0\n"
            if ext == "off"
            else f"ply\nformat ascii 1.0\nelement vertex {len(V)}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
        )
        p.write_text(head + "\n".join(body) + "\n")
    Vr, F = read_mesh(p)
    check_mesh(Vr, F)  # raises on zero-area faces
    area = face_areas(Vr, F)
    assert area.min() > 1e-3 and area.sum() == pytest.approx(1.0, abs=1e-6)
    normals = np.cross(Vr[F[:, 1]] - Vr[F[:, 0]], Vr[F[:, 2]] - Vr[F[:, 0]])[:, 2]
    assert np.all(normals > 0)  # every triangle keeps its polygon's orientation
    assert len(F) == sum(len(f) - 2 for f in faces)


def test_truncated_obj_says_truncated_not_non_manifold(tmp_path):
    text = _obj(tmp_path / "full.obj", V0, F0).read_text()
    p = tmp_path / "cut.obj"
    p.write_text(text[: len(text) - len(text) // 4 - 3])  # inside a face line: 'f 939 13'
    with pytest.raises(ValueError, match=r"cannot parse line \d+ .*truncated"):
        read_mesh(p)
    lines = text.splitlines()
    p.write_text("\n".join(lines[:800] + lines[1572:1600]))  # faces use vertices that are cut away
    with pytest.raises(ValueError, match=r"line 801: a face uses vertex \d+ but the file has 800 vertices.*truncated"):
        read_mesh(p)
    p.write_text("\n".join(lines[:1572 + 2000]))  # at a line end, no final line break
    with pytest.warns(MeshFileWarning, match="does not end with a line break"):
        V, F = read_mesh(p)
    assert V.shape == (1572, 3) and F.shape == (2000, 3)


@pytest.mark.parametrize(
    "text, words",
    [
        ("v 0 0 0\nv 1 0\nv 0 1 0\nf 1 2 3\n", r"line 2 \(a vertex needs 3 coordinates\)"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 x 3\n", r"line 4 \(face indices must be integers\)"),
        ("v 0 0 0\nv 1 0 0\nv a 1 0\nf 1 2 3\n", r"line 3 \(vertex coordinates must be numbers\)"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", r"line 4 \(a face needs at least 3 vertices\)"),
    ],
)
def test_obj_errors_name_the_line(tmp_path, text, words):
    p = tmp_path / "bad.obj"
    p.write_text(text)
    with pytest.raises(ValueError, match=words):
        read_mesh(p)


def test_off_truncated_and_counts(tmp_path):
    p = tmp_path / "t.off"
    p.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(ValueError, match="promises 4 vertices and 2 faces.*truncated"):
        read_mesh(p)
    p.write_text("OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n")
    V, F = read_mesh(p)
    np.testing.assert_array_equal(F, [[0, 1, 2], [0, 2, 3]])


def test_vertices_without_faces_say_no_faces(tmp_path):
    """'no vertices' for a file that has vertices but no faces."""
    p = tmp_path / "cloud.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(ValueError, match="no faces: the file has 3 vertices but no faces"):
        read_mesh(p)
    q = tmp_path / "cloud.ply"
    q.write_text(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
        "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n"
    )
    with pytest.raises(ValueError, match=r"cloud\.ply"):
        read_mesh(q)


@pytest.mark.bad_shapes
def test_complex_refused_and_float16_warned():
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    F = np.array([[0, 1, 2]])
    with pytest.raises(ValueError, match="must be real, got complex"):
        check_mesh(V.astype(complex), F)
    with pytest.raises(ValueError, match="V_ref must be real"):
        js.mesh_strain(V.astype(np.complex64), V, F)
    with pytest.warns(UserWarning, match="float16"):
        js.mesh_strain(V.astype(np.float16), V, F)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_mesh(V.astype(np.float32), F)


@pytest.mark.bad_shapes
def test_mesh_surface_with_points_of_three_columns_is_a_value_error():
    """A JAX TypeError came from `MeshSurface(...)(np.zeros((4, 3)))`."""
    mesh = js.MeshSurface(V0, F0, holes="keep")  # the strip: points (..., 2)
    for call in (mesh, mesh.jacobian, mesh.locate, mesh.point_and_jacobian):
        with pytest.raises(ValueError, match=r"st must have shape \(\.\.\., 2\).*\(4, 3\)"):
            call(np.zeros((4, 3)))


@pytest.mark.parametrize("ext", ["obj", "ply", "off", "stl"])
def test_round_trips_keep_the_surface(tmp_path, ext):
    """OBJ/PLY/OFF keep the vertex numbering (strain 0 per face); STL renumbers (its vertices are
    numbered in order of first use) but keeps every triangle."""
    p = js.write_mesh(tmp_path / f"lv.{ext}", V0, F0)
    V, F = read_mesh(p)
    if ext == "stl":
        assert V.shape == V0.shape and not np.array_equal(F, F0)
        np.testing.assert_allclose(np.sort(V[F].reshape(-1, 9), 0), np.sort(V0[F0].reshape(-1, 9), 0), atol=1e-5)
    else:
        np.testing.assert_array_equal(F, F0)
        assert float(np.abs(js.mesh_strain(V0, V, F).E1).max()) < 1e-5
