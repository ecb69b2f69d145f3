"""`relax` writes the strain of the reference mesh before and after the relaxation, per face and
per vertex (npz arrays; the reference mesh with fields as .vtk), computed by the library's
`correspondence_strain` / `reference_strain_arrays` (issue 29)."""

from __future__ import annotations

import json

import meshio
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain._cli._main import main

N = 11


def _patch():
    """A bump over the unit square (N x N vertices) and the same surface with its vertices slid
    along it (`s -> s + 0.08 sin(pi s) sin(pi t)`, the boundary kept): vertex i <-> vertex i is
    strained, the surface is not, so the relaxation should remove most of the strain."""
    s, t = (x.ravel() for x in np.meshgrid(np.linspace(0, 1, N), np.linspace(0, 1, N), indexing="ij"))
    idx = np.arange(N * N).reshape(N, N)
    a, b, c, e = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    F = np.concatenate([np.stack(q, -1).reshape(-1, 3) for q in ((a, b, c), (a, c, e))])
    V = np.stack([s, t, 0.2 * np.sin(np.pi * s) * np.sin(np.pi * t)], -1)
    s2 = s + 0.08 * np.sin(np.pi * s) * np.sin(np.pi * t)
    W = np.stack([s2, t, 0.2 * np.sin(np.pi * s2) * np.sin(np.pi * t)], -1)
    return V, W, F


def _obj(path, V, F):
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V]
    lines += ["f " + " ".join(str(int(i) + 1) for i in f) for f in F]
    path.write_text("\n".join(lines) + "\n")
    return path


def _relax(argv, capsys):
    code = main([str(a) for a in argv] + ["--no-figure", "--no-progress", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    return json.loads(out)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One relaxation of the patch to .npz and one to .vtk; the reference file has one more
    vertex, in no face (its rows must be NaN)."""
    d = tmp_path_factory.mktemp("refstrain")
    V, W, F = _patch()
    Va = np.concatenate([V, [[0.5, 0.5, 3.0]]])  # vertex N*N: in no face
    a, b = _obj(d / "a.obj", Va, F), _obj(d / "b.obj", W, F)
    return {"dir": d, "a": a, "b": b, "V": Va, "W": W, "F": F}


def test_npz_has_the_reference_strain_before_and_after(runs, capsys):
    d, V, W, F = runs["dir"], runs["V"], runs["W"], runs["F"]
    res = _relax(["relax", runs["a"], runs["b"], "-o", d / "r.npz"], capsys)
    z = np.load(d / "r.npz")
    assert np.array_equal(z["faces"], F)
    for when in ("before", "after"):
        for key in ("E1", "E2", "J", "energy"):
            assert z[f"face_{key}_{when}"].shape == (len(F),)
            assert z[f"vertex_{key}_{when}"].shape == (len(V),)
            assert np.isnan(z[f"vertex_{key}_{when}"][-1])  # the vertex in no face
            assert np.isfinite(z[f"vertex_{key}_{when}"][:-1]).all()
    used = slice(0, len(W))
    # before: the correspondence the relaxation started from, vertex i <-> vertex i here
    exact = js.mesh_strain(V[used], W, F)
    for key in ("E1", "E2", "J", "energy"):
        assert np.allclose(z[f"face_{key}_before"], np.asarray(getattr(exact, key)), atol=1e-5)
    # after: the strain of the mesh whose vertices moved to their corresponding points
    relaxed = js.mesh_strain(V[used], z["vertex_xyz"][used], F)
    for key in ("E1", "E2", "J", "energy"):
        assert np.allclose(z[f"face_{key}_after"], np.asarray(getattr(relaxed, key)), atol=1e-6)
    # per vertex: area-weighted (J averaged as it is)
    J = np.asarray(js.face_to_vertex(z["face_J_after"], V[used], F))
    assert np.allclose(z["vertex_J_after"][used], J, atol=1e-6)
    # the slid copy is the same surface: most of the strain goes away on the mesh too
    corners = V[F]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    before = np.sum(area * z["face_energy_before"]) / area.sum()
    after = np.sum(area * z["face_energy_after"]) / area.sum()
    assert res["reference_energy_before"] == pytest.approx(before, rel=1e-6)
    assert res["reference_energy_after"] == pytest.approx(after, rel=1e-6)
    assert before > 1e-3 and after < 0.05 * before, (before, after)


def test_vtk_is_the_reference_mesh_with_the_fields(runs, capsys):
    d, V, F = runs["dir"], runs["V"], runs["F"]
    _relax(["relax", runs["a"], runs["b"], "-o", d / "r.vtk", "--overwrite"], capsys)
    if not (d / "r.npz").exists():
        _relax(["relax", runs["a"], runs["b"], "-o", d / "r.npz"], capsys)
    z = np.load(d / "r.npz")
    m = meshio.read(d / "r.vtk")
    assert np.allclose(m.points, V) and np.array_equal(m.cells[0].data, F)
    for when in ("before", "after"):
        for key in ("E1", "E2", "J", "energy"):
            cell = np.asarray(m.cell_data[f"{key}_{when}"][0])
            assert np.allclose(cell, z[f"face_{key}_{when}"], atol=1e-6)
            point = np.asarray(m.point_data[f"{key}_{when}"])
            assert np.allclose(point, z[f"vertex_{key}_{when}"], atol=1e-6, equal_nan=True)
    assert np.allclose(m.point_data["xyz_deformed"], z["vertex_xyz"], equal_nan=True)
    assert np.allclose(m.point_data["displacement"], z["vertex_xyz"] - V, equal_nan=True)


def test_mesh_grid_keeps_the_deformed_grid(runs, capsys):
    d = runs["dir"]
    res = _relax(["relax", runs["a"], runs["b"], "-o", d / "g.vtk", "--mesh", "grid"], capsys)
    m = meshio.read(d / "g.vtk")
    ns, nt = res["grid"]
    assert m.points.shape == (ns * nt, 3) and "E1_after" in m.point_data and not m.cell_data
    assert res["reference_energy_after"] is None


def test_correspondence_strain_of_a_relax_result():
    """The library function the command calls: `initial=True` is the start (here vertex i <->
    vertex i: the exact strain of the two meshes), the result's map the relaxed strain."""
    V, W, F = _patch()
    ref = js.MeshSurface(V, F)
    dfm = ref.with_vertices(W)  # the same parameterisation: vertex i <-> vertex i at the start
    result = js.relax(ref, dfm, grid=(8, 8), throw=False)
    start = js.correspondence_strain(ref, dfm, result, initial=True)
    assert np.allclose(np.asarray(start.E1), np.asarray(js.mesh_strain(V, W, F).E1), atol=1e-5)
    relaxed = js.correspondence_strain(ref, dfm, result)
    xyz = js.transfer_correspondence(ref, dfm, result).xyz
    assert np.allclose(np.asarray(relaxed.E2), np.asarray(js.mesh_strain(V, np.asarray(xyz), F).E2), atol=1e-6)
    assert float(np.mean(relaxed.energy)) < 0.05 * float(np.mean(start.energy))
    with pytest.raises(ValueError, match="initial=True"):
        js.correspondence_strain(ref, dfm, None, initial=True)
