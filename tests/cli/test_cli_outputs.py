"""No silent wrong answers from the command line (issue 19): files as other tools write them,
float32 on raw coordinates, vertex numbering, copies of one surface, all-or-nothing outputs,
CSV quoting, non-convergence said, and the messages that misled. Ctrl-C: test_cli_interrupt.py."""

from __future__ import annotations

import csv
import json
import os
import stat
import subprocess
import sys

import meshio
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain._cli._main import main
from tests.mesh_fixtures import heart

V0, F0 = heart(0)
V8, _ = heart(8)
E1 = np.asarray(js.mesh_strain(V0, V8, F0).E1)


def _obj(path, V, F, base=1):
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V]
    lines += ["f " + " ".join(str(int(i) + base) for i in f) for f in F]
    path.write_text("\n".join(lines) + "\n")
    return path


def _refuse_nan(name):
    raise ValueError(f"not strict JSON: {name}")


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _json(out):
    return json.loads(out, parse_constant=_refuse_nan)


def _error(err) -> str:
    lines = [x for x in err.strip().splitlines() if x.startswith("jaxstrain: error: ")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _no_temporaries(folder):
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]


# ------------------------------------------------------------------ wrong answers with exit 0


def test_zero_based_obj(tmp_path, capsys):
    """Case 1: E1 max 48.8 (read as 1-based, 1571 vertices); truth 0.724."""
    a, b = _obj(tmp_path / "a.obj", V0, F0, 0), _obj(tmp_path / "b.obj", V8, F0, 0)
    code, out, err = _run(["strain", a, b, "-o", tmp_path / "s.vtk", "--json"], capsys)
    assert code == 0, err
    assert _json(out)["E1"]["max"] == pytest.approx(E1.max(), abs=1e-5)
    assert "0-based" in err and err.count("jaxstrain: warning:") == 2


@pytest.mark.parametrize("shift", [1e6, 1e8])
def test_far_offset(tmp_path, capsys, shift):
    """Case 2: a shift of 1e6 gave max |dE1| 0.127, 1e8 E1 up to 8192 (float32, no warning)."""
    a, b = _obj(tmp_path / "a.obj", V0 + shift, F0), _obj(tmp_path / "b.obj", V8 + shift, F0)
    code, out, err = _run(["strain", a, b, "-o", tmp_path / "s.vtk", "--json"], capsys)
    assert code == 0, err
    res = _json(out)
    assert res["E1"]["max"] == pytest.approx(E1.max(), abs=1e-5)
    assert res["E1"]["min"] == pytest.approx(E1.min(), abs=1e-5)
    m = meshio.read(tmp_path / "s.vtk")
    np.testing.assert_allclose(m.cell_data["E1"][0], E1, atol=1e-5)
    np.testing.assert_allclose(m.points, V0 + shift, rtol=0, atol=1e-6 * shift)  # units kept


def test_far_offset_through_the_domain(tmp_path, capsys):
    base = [_obj(tmp_path / "a.obj", V0, F0), _obj(tmp_path / "b.obj", V8, F0)]
    far = [_obj(tmp_path / "fa.obj", V0 + 1e6, F0), _obj(tmp_path / "fb.obj", V8 + 1e6, F0)]
    results = []
    for name, (a, b) in (("near", base), ("far", far)):
        code, out, err = _run(["strain", a, b, "-o", tmp_path / f"{name}.vtk", "--method", "domain", "--json"], capsys)
        assert code == 0, err
        results.append(meshio.read(tmp_path / f"{name}.vtk").cell_data["E1"][0])
    assert np.abs(results[1] - results[0]).max() < 1e-4


def test_huge_coordinates_give_strict_json(tmp_path, capsys):
    """Case 2: scaled by 1e10, every E1 was NaN and --json printed a bare NaN."""
    a, b = _obj(tmp_path / "a.obj", V0 * 1e10, F0), _obj(tmp_path / "b.obj", V8 * 1e10, F0)
    code, out, err = _run(["strain", a, b, "-o", tmp_path / "s.vtk", "--json"], capsys)
    assert code == 0, err
    res = _json(out)  # raises on NaN / Infinity
    assert res["E1"]["max"] == pytest.approx(E1.max(), abs=1e-5)


def test_unrepresentable_in_float32_is_refused_naming_float64(tmp_path):
    """Triangles far smaller than the coordinates: float32 rounding would dominate the strain."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.5, 0.5, 0], [0.5 + 1e-5, 0.5, 0], [0.5, 0.5 + 1e-5, 0]])
    F = np.array([[0, 1, 2], [3, 4, 5]])
    a, b = _obj(tmp_path / "a.obj", V, F), _obj(tmp_path / "b.obj", V * 1.1, F)
    cmd = [sys.executable, "-m", "jaxstrain", "strain", str(a), str(b), "-o", str(tmp_path / "s.vtk"), "--json"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "--float64" in _error(res.stderr)
    assert not (tmp_path / "s.vtk").exists()
    res = subprocess.run(cmd + ["--float64"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert _json(res.stdout)["E1"]["max"] == pytest.approx(0.5 * (1.1**2 - 1), rel=1e-9)


def test_unreferenced_vertex_keeps_the_rows(tmp_path, capsys):
    """Case 3: 1573 vertices in the file, 1572 rows written, every later row shifted by one."""
    k = 700
    Va, Vb = (np.insert(V, k, [0.0, 0.0, 500.0], axis=0) for V in (V0, V8))
    F = np.where(F0 >= k, F0 + 1, F0)
    code, _, err = _run(["strain", _obj(tmp_path / "b0.obj", V0, F0), _obj(tmp_path / "b8.obj", V8, F0), "-o", tmp_path / "base.vtk"], capsys)
    assert code == 0, err
    code, _, err = _run(["strain", _obj(tmp_path / "a.obj", Va, F), _obj(tmp_path / "b.obj", Vb, F), "-o", tmp_path / "u.vtk"], capsys)
    assert code == 0, err
    assert "1 of 1573 vertices are used by no face" in err
    base, got = meshio.read(tmp_path / "base.vtk"), meshio.read(tmp_path / "u.vtk")
    assert got.points.shape == (1573, 3)
    np.testing.assert_allclose(got.points, Va)
    e = got.point_data["E1"]
    assert np.isnan(e[k]) and np.all(np.isfinite(np.delete(e, k)))
    np.testing.assert_allclose(np.delete(e, k), base.point_data["E1"], atol=1e-6)


def test_unreferenced_vertex_through_the_domain(tmp_path, capsys):
    k = 5
    Va = np.insert(V0, k, [0.0, 0.0, 500.0], axis=0)
    Fa = np.where(F0 >= k, F0 + 1, F0)
    code, _, err = _run(["strain", _obj(tmp_path / "a.obj", Va, Fa), _obj(tmp_path / "b.obj", V8, F0), "-o", tmp_path / "u.vtk", "--json"], capsys)
    assert code == 0, err
    e = meshio.read(tmp_path / "u.vtk").point_data["E1"]
    assert e.shape == (1573,) and np.isnan(e[k]) and np.isfinite(np.delete(e, k)).all()


def test_texture_seam_in_one_frame_only(tmp_path, capsys):
    """Case 3: a vt seam split a vertex (1572 -> 1573); now both frames read as 1572 vertices."""
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V0] + ["vt 0 0", "vt 1 1"]
    seam = set(np.flatnonzero((F0 == 10).any(axis=1))[:2].tolist())
    lines += ["f " + " ".join(f"{i + 1}/{2 if (n in seam and i == 10) else 1}" for i in f) for n, f in enumerate(F0)]
    a = tmp_path / "seam.obj"
    a.write_text("\n".join(lines) + "\n")
    code, out, err = _run(["strain", a, _obj(tmp_path / "b.obj", V8, F0), "-o", tmp_path / "s.vtk", "--json"], capsys)
    assert code == 0, err
    res = _json(out)
    assert res["method"] == "faces" and res["E1"]["max"] == pytest.approx(E1.max(), abs=1e-6)


def test_seam_split_vertices_are_merged_and_give_the_per_face_strain(tmp_path, capsys):
    """A file whose writer split a vertex at a seam, the other frame not: the duplicate is merged
    (said in a warning naming the file), the meshes then share their faces, and the strain through
    the parameter domain is the exact per-face strain of the unsplit pair."""
    on = np.flatnonzero((F0 == 10).any(axis=1))
    F = F0.copy()
    F[on[: len(on) // 2]] = np.where(F[on[: len(on) // 2]] == 10, len(V0), F[on[: len(on) // 2]])
    js.write_mesh(tmp_path / "seam.ply", np.vstack([V0, V0[10]]), F)
    argv = ["strain", tmp_path / "seam.ply", _obj(tmp_path / "b.obj", V8, F0), "-o", tmp_path / "s.vtk"]
    code, out, err = _run(argv + ["--json"], capsys)
    assert code == 0, err
    assert "seam.ply" in err and "merged 1 duplicate vertices" in err
    res = _json(out)
    assert res["method"] == "domain"
    assert res["E1"]["median"] == pytest.approx(float(np.median(E1)), abs=2e-3)
    assert res["E1"]["max"] == pytest.approx(float(E1.max()), rel=0.05)


@pytest.mark.parametrize("ext", ["obj", "ply", "off"])
def test_round_trip_same_numbering_gives_zero(tmp_path, capsys, ext):
    """Case 4, OBJ/PLY/OFF: the copy keeps vertex i <-> vertex i: exact per-face strain 0."""
    copy = js.write_mesh(tmp_path / f"copy.{ext}", V0, F0)
    code, out, err = _run(["strain", _obj(tmp_path / "a.obj", V0, F0), copy, "-o", tmp_path / "s.vtk", "--json"], capsys)
    assert code == 0, err
    res = _json(out)
    assert res["method"] == "faces" and max(abs(res["E1"]["max"]), abs(res["E2"]["min"])) < 1e-5


def _p95(res) -> float:
    return max(abs(res["E1"]["max"]), abs(res["E2"]["min"]))


def test_stl_round_trip_gives_zero_not_e1_484(tmp_path, capsys):
    """Case 4: the LV saved as STL (renumbered) got E1 median -0.49, max 484 through the domain.
    The alignment of the two parameterisations now finds the identity: about zero strain (above
    `SAME_SURFACE_STRAIN` the copy would be refused, never reported)."""
    a = _obj(tmp_path / "a.obj", V0, F0)
    stl = js.write_mesh(tmp_path / "copy.stl", V0, F0)
    code, out, err = _run(["strain", a, stl, "-o", tmp_path / "s.vtk", "--json"], capsys)
    assert code == 0, err
    res = _json(out)
    assert res["method"] == "domain" and abs(res["E1"]["median"]) < 5e-3 and abs(res["E2"]["median"]) < 5e-3
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 degrees about z
    moved = js.write_mesh(tmp_path / "moved.stl", V0 @ R.T + [5.0, -3.0, 2.0], F0)
    code, out, err = _run(["strain", a, moved, "-o", tmp_path / "t.vtk", "--json"], capsys)
    assert code == 0, err
    res = _json(out)
    assert abs(res["E1"]["median"]) < 5e-3 and abs(res["E2"]["median"]) < 5e-3


def test_copies_whose_domains_do_not_line_up_are_refused(tmp_path, capsys):
    """The guard behind the alignment: with `--align none` the STL copy's own parameterisation
    (renumbered, another seam) gives large strain between two copies of one surface: refused."""
    a = _obj(tmp_path / "a.obj", V0, F0)
    stl = js.write_mesh(tmp_path / "copy.stl", V0, F0)
    # the strip's maps (a seam each): --holes auto caps the LV, whose two spherical maps line up
    code, _, err = _run(["strain", a, stl, "-o", tmp_path / "s.vtk", "--align", "none", "--holes", "keep"], capsys)
    line = _error(err)
    assert code == 2 and "are the same surface" in line and "STL" in line
    assert not (tmp_path / "s.vtk").exists()


def test_different_surfaces_pass_the_guard(tmp_path, capsys):
    """Frames 0 and 8 with different numberings are different surfaces: no refusal."""
    stl = js.write_mesh(tmp_path / "b.stl", V8, F0)
    code, out, err = _run(["strain", _obj(tmp_path / "a.obj", V0, F0), stl, "-o", tmp_path / "s.vtk", "--json"], capsys)
    assert code == 0, err
    assert _json(out)["method"] == "domain"


# ------------------------------------------------------------------ all-or-nothing outputs


@pytest.fixture
def pair(tmp_path):
    return _obj(tmp_path / "a.obj", V0, F0), _obj(tmp_path / "b.obj", V8, F0)


def test_unwritable_figure_with_overwrite_keeps_the_old_output(tmp_path, capsys, pair, monkeypatch):
    """Case 6: --overwrite with an unwritable --figure replaced the old .vtk, then exited 2."""
    import jaxstrain._strain._mesh_strain as ms

    out = tmp_path / "s.vtk"
    out.write_text("old result")
    (tmp_path / "blocker").write_text("a file, not a folder")

    def never(*a, **k):
        raise AssertionError("computed before the outputs were checked")

    monkeypatch.setattr(ms, "_mesh_strain", never)
    for figure in (tmp_path / "blocker" / "f.png", tmp_path / "missing" / "f.png"):
        code, _, err = _run(["strain", *pair, "-o", out, "--figure", figure, "--overwrite"], capsys)
        assert code == 2 and str(figure) in _error(err)
        assert out.read_text() == "old result"
    _no_temporaries(tmp_path)
    assert not (tmp_path / "missing").exists()


@pytest.mark.parametrize(
    "command, option",
    [("strain", ["-o", "{d}/s.vtk"]), ("relax", ["-o", "{d}/r.npz"]), ("relax", ["-o", "{d}/r.ply"]),
     ("strain", ["-o", "{o}/s.vtk", "--figure", "{d}/f.png"]), ("similarity", ["--csv", "{d}/t.csv"])],
)
def test_missing_output_folder_is_one_error_before_computing(tmp_path, capsys, pair, command, option, monkeypatch):
    """Case 6: a missing folder was found after a full relaxation (naming the hidden temporary
    file) for .vtk/.ply, while .npz, --figure and --csv silently created it: one rule now."""
    import jaxstrain._pairing._api as api
    import jaxstrain._similarity._pairs as pairs

    def never(*a, **k):
        raise AssertionError("computed before the outputs were checked")

    monkeypatch.setattr(api, "relax", never)
    monkeypatch.setattr(pairs, "similarity_matrix", never)
    d = tmp_path / "no" / "such"
    argv = [command, *pair] + [o.format(d=d, o=tmp_path) for o in option]
    code, _, err = _run(argv, capsys)
    line = _error(err)
    assert code == 2 and "does not exist" in line and ".s." not in line and ".r." not in line
    assert not (tmp_path / "no").exists()
    _no_temporaries(tmp_path)


def test_output_that_is_a_directory_is_named_so(tmp_path, capsys, pair):
    """'pass --overwrite' was the advice when the output is a directory."""
    (tmp_path / "out.vtk").mkdir()
    for extra in ([], ["--overwrite"]):
        code, _, err = _run(["strain", *pair, "-o", tmp_path / "out.vtk", *extra], capsys)
        line = _error(err)
        assert code == 2 and "is a directory" in line and "--overwrite" not in line


def test_default_figure_is_under_the_overwrite_rule(tmp_path, capsys, pair):
    """Case 6: -o run.npz and -o run.vtk both wrote run.png; the second replaced the first."""
    (tmp_path / "run.png").write_bytes(b"figure of the first run")
    code, _, err = _run(["relax", *pair, "-o", tmp_path / "run.vtk"], capsys)
    line = _error(err)
    assert code == 2 and "run.png" in line and "overwrite" in line
    assert not (tmp_path / "run.vtk").exists()
    assert (tmp_path / "run.png").read_bytes() == b"figure of the first run"


def test_outputs_have_the_mode_of_a_plain_open(tmp_path, capsys, pair):
    """Issue 18: `jaxstrain strain ... -o s.vtk` gave -rw------- under umask 022."""
    old = os.umask(0o027)
    try:
        code, _, err = _run(["strain", *pair, "-o", tmp_path / "s.vtk", "--figure", tmp_path / "s.png"], capsys)
    finally:
        os.umask(old)
    assert code == 0, err
    for name in ("s.vtk", "s.png"):
        assert stat.S_IMODE(os.stat(tmp_path / name).st_mode) == 0o640


# ------------------------------------------------------------------ relax, similarity


def test_relax_far_offset_unused_vertex_and_why_not_converged(tmp_path, capsys):
    """Case 8: the shipped heart at 24x20 ended 'NOT converged' while its energy rose 0.071 ->
    0.081, and nothing said why. Also: a 1e6 offset and a vertex in no face (NaN row) in .npz."""
    k, shift = 700, 1e6
    Va, Vb = (np.insert(V, k, [0.0, 0.0, 500.0], axis=0) + shift for V in (V0, V8))
    F = np.where(F0 >= k, F0 + 1, F0)
    a, b = _obj(tmp_path / "a.obj", Va, F), _obj(tmp_path / "b.obj", Vb, F)
    out = tmp_path / "r.npz"
    code, stdout, err = _run(["relax", a, b, "-o", out, "--no-figure", "--json", "--no-progress"], capsys)
    assert code == 0, err
    res = _json(stdout)
    assert "result" in res and isinstance(res["message"], str) and res["message"]
    if not res["converged"]:
        assert f"result {res['result']}: " in err and "did not converge" in err
    z = np.load(out)
    xyz = z["vertex_xyz"]
    assert xyz.shape == (1573, 3) and np.isnan(xyz[k]).all() and z["vertex_face"][k] == -1
    rest = np.delete(xyz, k, axis=0)
    lo, hi = V8.min(0) + shift - 5, V8.max(0) + shift + 5  # on the deformed frame, in file units
    assert np.all((rest > lo) & (rest < hi))
    assert np.all(np.abs(z["def_points"] - shift).max() < 300)
    code, stdout, err = _run(["relax", a, b, "-o", tmp_path / "t.npz", "--no-figure", "--no-progress"], capsys)
    assert "result" in stdout.splitlines()[0]


def test_similarity_csv_is_quoted(tmp_path, capsys):
    """Case 7: file names with commas or quotes gave rows of 4 and 5 fields."""
    a = _obj(tmp_path / "frame, 0.obj", V0, F0)
    b = _obj(tmp_path / 'the "8" frame.obj', V8, F0)
    for extra, name in (([], "pairs.csv"), (["--matrix"], "matrix.csv")):
        code, _, err = _run(
            # --no-strict: the raw LV's strip relaxations diverge (result 5), exit 3 by default
            ["similarity", a, b, "--grid", "8", "6", "--holes", "keep", "--csv", tmp_path / name, "--no-progress",
             "--no-strict", *extra],
            capsys,
        )
        assert code == 0, err
        rows = list(csv.reader((tmp_path / name).open(newline="")))
        assert all(len(r) == 3 for r in rows), rows
        assert {str(a), str(b)} <= {cell for r in rows for cell in r}


# ------------------------------------------------------------------ messages that misled


def test_messages_say_what_is_wrong(tmp_path, capsys, pair):
    a, b = pair
    cloud = tmp_path / "cloud.obj"
    cloud.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    code, _, err = _run(["strain", cloud, b, "-o", tmp_path / "s.vtk"], capsys)
    assert code == 2 and "no faces: the file has 3 vertices but no faces" in _error(err)  # not 'no vertices'
    text = a.read_text()
    cut = tmp_path / "cut.obj"
    cut.write_text(text[: len(text) - len(text) // 4 - 3])
    code, _, err = _run(["strain", cut, b, "-o", tmp_path / "s.vtk"], capsys)
    line = _error(err)
    assert code == 2 and "truncated" in line and "manifold" not in line
    lines = text.splitlines()
    cut.write_text("\n".join(lines[: 1572 + 2000]) + "\n")  # cut at a line end: faces missing
    code, _, err = _run(["strain", cut, b, "-o", tmp_path / "s.vtk"], capsys)
    assert code == 2 and "is the file truncated or missing faces?" in _error(err)


def test_polygon_mesh_with_t_junctions_is_accepted(tmp_path, capsys):
    """'vertices has 50 zero-area faces of faces' for a valid polygon mesh (fan triangulation)."""
    from tests.mesh.test_io_files import _tjunction_mesh

    V, faces = _tjunction_mesh()
    for name, W in (("a.obj", V), ("b.obj", V * [1.2, 0.9, 1.0])):
        lines = [f"v {x} {y} {z}" for x, y, z in W] + ["f " + " ".join(str(i + 1) for i in f) for f in faces]
        (tmp_path / name).write_text("\n".join(lines) + "\n")
    code, out, err = _run(["strain", tmp_path / "a.obj", tmp_path / "b.obj", "-o", tmp_path / "s.vtk", "--json"], capsys)
    assert code == 0, err
    res = _json(out)
    assert res["E1"]["max"] == pytest.approx(0.5 * (1.2**2 - 1), abs=1e-5)
    assert res["E2"]["min"] == pytest.approx(0.5 * (0.9**2 - 1), abs=1e-5)


def test_stl_copy_in_relax_and_similarity(tmp_path, capsys):
    """Case 4: `similarity` called the STL copy 20x farther than the real systolic contraction.
    Aligned, the copy relaxes to about zero strain and is the nearest shape; without alignment
    the guard refuses it rather than report the number."""
    a = _obj(tmp_path / "a.obj", V0, F0)
    stl = js.write_mesh(tmp_path / "copy.stl", V0, F0)
    code, out, err = _run(["relax", a, stl, "-o", tmp_path / "r.npz", "--no-figure", "--no-progress", "--json"], capsys)
    assert code == 0, err
    assert _json(out)["energy_after"]["mean"] < 1e-4
    b = _obj(tmp_path / "b.obj", V8, F0)
    shapes = [a, b, stl]
    code, out, err = _run(["similarity", *shapes, "--grid", "8", "6", "--holes", "keep", "--no-progress", "--json"], capsys)
    assert code == 3 and "did not converge" in err  # the raw LV's strip pairs diverge (result 5)
    D = np.asarray(_json(out)["matrix"])
    assert D[0, 2] < 0.1 * D[0, 1] and D[2, 0] < 0.1 * D[2, 1]
    code, _, err = _run(
        [
            "similarity", *shapes, "--grid", "8", "6", "--holes", "keep", "--no-progress", "--align", "none",
            "--csv", tmp_path / "d.csv",
        ],
        capsys,
    )
    line = _error(err)
    assert code == 2 and "are the same surface" in line and "copy.stl" in line
    assert not (tmp_path / "d.csv").exists()


@pytest.mark.parametrize("domain", ["strip", "square"])
def test_relax_vertex_inside_is_false_for_a_vertex_in_no_face(domain, tmp_path, capsys):
    """Issue 30 item 13 (already right: pinned here): `relax`'s npz `vertex_inside` is False and
    `vertex_xyz` NaN for a file vertex in no face, on the strip and the square."""
    from tests.mesh_fixtures import regular_cylinder

    if domain == "strip":
        V, F, _ = regular_cylinder(n_s=16, n_t=6)
    else:
        x, y = np.meshgrid(np.linspace(0, 1, 8), np.linspace(0, 1, 8))
        idx = np.arange(64).reshape(8, 8)
        a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
        F = np.concatenate([np.stack(q, -1).reshape(-1, 3) for q in ((a, b, d), (a, d, c))])
        V = np.c_[x.ravel(), y.ravel(), 0.1 * x.ravel() * y.ravel()]
    V, F = np.asarray(V), np.asarray(F)
    Va, Fa = np.insert(V, 5, [0.5, 0.5, 9.0], axis=0), np.where(F >= 5, F + 1, F)
    out = tmp_path / "r.npz"
    code, _, err = _run(["relax", _obj(tmp_path / "a.obj", Va, Fa), _obj(tmp_path / "b.obj", Va * [1.1, 1, 1], Fa),
                         "-o", out, "--no-figure"], capsys)
    assert code == 0, err
    z = np.load(out)
    inside = z["vertex_inside"]
    assert inside.shape == (len(Va),) and not inside[5] and inside[np.arange(len(Va)) != 5].all()
    assert np.isnan(z["vertex_xyz"][5]).all() and int(z["vertex_face"][5]) == -1
