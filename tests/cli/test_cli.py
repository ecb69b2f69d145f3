"""The command line: `main(argv)` in-process and the installed console script, good and bad files."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

import jaxstrain
from jaxstrain._cli._inputs import load_mesh, read_pins
from jaxstrain._cli._main import main
from jaxstrain._cli._parts import heart_frame

HEART0 = heart_frame(0)
HEART8 = heart_frame(8)


def _write_obj(path: Path, V, F) -> Path:
    lines = [f"v {x} {y} {z}" for x, y, z in V] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def bad_files(tmp_path):
    """A dict of broken inputs beside a good heart copy."""
    V, F = load_mesh(HEART0)
    files = {"missing": tmp_path / "missing.obj"}
    files["empty"] = tmp_path / "empty.obj"
    files["empty"].write_bytes(b"")
    files["garbage"] = tmp_path / "garbage.obj"
    files["garbage"].write_bytes(
        bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8))
    )
    Vn = V.copy()
    Vn[7, 1] = np.nan
    files["nan"] = _write_obj(tmp_path / "nan.obj", Vn, F)
    keep = F.max(axis=1) < 1500  # drop the last vertices and the faces that use them
    files["fewer"] = _write_obj(tmp_path / "fewer.obj", V[:1500], F[keep])
    files["text"] = tmp_path / "text.obj"
    files["text"].write_text("this is not a mesh\n")
    return files


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _one_error_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("jaxstrain: error: "), err
    assert "Traceback" not in err
    return lines[0]


# --------------------------------------------------------------------------- basics


def test_version_and_help(capsys):
    code, out, _ = _run(["--version"], capsys)
    assert code == 0 and jaxstrain.__version__ in out
    for cmd in ["demo", "strain", "relax", "similarity"]:
        code, out, _ = _run([cmd, "--help"], capsys)
        assert code == 0 and "usage: jaxstrain " + cmd in out


def test_usage_error_is_exit_2(capsys):
    code, _, err = _run(["strain", "a.obj"], capsys)
    assert code == 2 and "usage" in err
    code, _, _ = _run([], capsys)
    assert code == 2


# --------------------------------------------------------------------------- strain on real files


def test_strain_heart_same_connectivity(tmp_path, capsys):
    import meshio

    out = tmp_path / "heart.vtk"
    code, stdout, err = _run(["strain", HEART0, HEART8, "-o", out, "--json"], capsys)
    assert code == 0, err
    result = json.loads(stdout)
    assert result["method"] == "faces" and result["faces"] == 3072
    mesh = meshio.read(out)
    assert mesh.points.shape == (1572, 3)
    E1 = mesh.cell_data["E1"][0]
    E2 = mesh.cell_data["E2"][0]
    # independent check: the engine's per-face strain
    V0, F = load_mesh(HEART0)
    V8, _ = load_mesh(HEART8)
    ref = jaxstrain.mesh_strain(V0, V8, F)
    np.testing.assert_allclose(E1, np.asarray(ref.E1), rtol=1e-5, atol=1e-6)
    assert np.all(E1 >= E2 - 1e-7)
    assert set(mesh.point_data) >= {"E1", "E2", "energy", "J"}
    assert result["E2"]["median"] < 0  # the ventricle contracts towards end-systole


def test_strain_ply_output_and_figure(tmp_path, capsys):
    out, fig = tmp_path / "heart.ply", tmp_path / "heart.png"
    code, stdout, err = _run(["strain", HEART0, HEART8, "-o", out, "--figure", fig], capsys)
    assert code == 0, err
    assert out.stat().st_size > 0 and fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert str(out) in stdout


def test_existing_output_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "heart.vtk"
    out.write_text("keep me")
    code, _, err = _run(["strain", HEART0, HEART8, "-o", out], capsys)
    line = _one_error_line(err)
    assert code == 2 and str(out) in line and "--overwrite" in line
    assert out.read_text() == "keep me"
    code, _, err = _run(["strain", HEART0, HEART8, "-o", out, "--overwrite"], capsys)
    assert code == 0, err
    assert out.read_bytes() != b"keep me"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp files left


@pytest.mark.parametrize(
    "kind, words",
    [
        ("missing", "no such file"),
        ("empty", "empty"),
        ("garbage", "not a text obj file"),
        ("nan", "nan"),
        ("text", "no"),
    ],
)
def test_bad_reference_gives_one_line(bad_files, tmp_path, capsys, kind, words):
    out = tmp_path / "out.vtk"
    code, _, err = _run(["strain", bad_files[kind], HEART8, "-o", out], capsys)
    line = _one_error_line(err)
    assert code == 2
    assert str(bad_files[kind]) in line
    assert words in line.lower()
    assert not out.exists()


def test_mismatched_vertex_counts(bad_files, tmp_path, capsys):
    out = tmp_path / "out.vtk"
    code, _, err = _run(
        ["strain", HEART0, bad_files["fewer"], "-o", out, "--method", "faces"], capsys
    )
    line = _one_error_line(err)
    assert code == 2 and "1572 vs 1500 vertices" in line and str(bad_files["fewer"]) in line
    assert not out.exists()


def test_bad_output_format(tmp_path, capsys):
    code, _, err = _run(["strain", HEART0, HEART8, "-o", tmp_path / "x.stl"], capsys)
    assert code == 2 and "unsupported output format" in _one_error_line(err)


def test_unexpected_error_one_line_and_debug(monkeypatch, tmp_path, capsys):
    import jaxstrain._cli._commands as cli

    def boom(*args, **kwargs):
        raise RuntimeError("kaboom")

    monkeypatch.setattr(cli, "write_mesh_fields", boom)
    code, _, err = _run(["strain", HEART0, HEART8, "-o", tmp_path / "o.vtk"], capsys)
    line = _one_error_line(err)
    assert code == 1 and "kaboom" in line and "--debug" in line
    with pytest.raises(RuntimeError):
        main(["strain", str(HEART0), str(HEART8), "-o", str(tmp_path / "o.vtk"), "--debug"])


def test_read_pins(tmp_path):
    p = tmp_path / "pins.txt"
    p.write_text("# s t\n0.0 0.5\n0.25, 0.5  # comment\n\n")
    np.testing.assert_allclose(read_pins(p)[0], [[0.0, 0.5], [0.25, 0.5]])
    p.write_text("0.1 0.2 0.3\n")  # a point on the reference mesh (issue 30 item 11)
    np.testing.assert_allclose(read_pins(p)[0], [[0.1, 0.2, 0.3]])
    p.write_text("0.1 0.2 0.3 0.4\n")
    with pytest.raises(ValueError, match="line 1"):
        read_pins(p)[0]
    p.write_text("0.1 1.5\n")
    with pytest.raises(ValueError, match="outside"):
        read_pins(p)[0]


# --------------------------------------------------------------------------- commands on engine parts


@pytest.mark.skipif(not hasattr(jaxstrain, "MeshSurface"), reason="needs MeshSurface")
def test_strain_through_domain_on_heart(tmp_path, capsys):
    out = tmp_path / "dom.vtk"
    code, stdout, err = _run(
        ["strain", HEART0, HEART8, "-o", out, "--method", "domain", "--json"], capsys
    )
    assert code == 0, err
    result = json.loads(stdout)
    assert result["method"] == "domain"
    # same connectivity: the deformed mesh shares the reference UV, so the
    # parameter-domain path sees the same correspondence as the per-face one
    V0, F = load_mesh(HEART0)
    V8, _ = load_mesh(HEART8)
    faces = jaxstrain.mesh_strain(V0, V8, F)
    for key in ("E1", "E2"):
        assert result[key]["median"] == pytest.approx(
            float(np.median(getattr(faces, key))), abs=1e-3
        )


def _seam_split(path: Path, V, F, vertex: int = 100) -> Path:
    """`V, F` written with `vertex` split in two (a copy appended, half its faces moved to it),
    as exporters split meshes along seams: `MeshSurface` merges them back."""
    F = F.copy()
    faces = np.flatnonzero((F == vertex).any(axis=1))[::2]
    F[faces] = np.where(F[faces] == vertex, len(V), F[faces])
    return _write_obj(path, np.concatenate([V, V[vertex : vertex + 1]]), F)


def test_strain_through_domain_on_repaired_files(tmp_path, capsys):
    """Files with a split vertex: repaired with one warning line naming the file, per-vertex
    output in the file's numbering, the same strain as the clean pair."""
    import meshio

    V0, F = load_mesh(HEART0)
    V8, _ = load_mesh(HEART8)
    a, b = _seam_split(tmp_path / "a.obj", V0, F), _seam_split(tmp_path / "b.obj", V8, F)
    out = tmp_path / "dom.vtk"
    code, stdout, err = _run(["strain", a, b, "-o", out, "--method", "domain", "--json"], capsys)
    assert code == 0, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"jaxstrain: warning: {a}: repaired mesh: merged 1")
    mesh = meshio.read(out)
    assert mesh.points.shape == (1573, 3) and len(mesh.cell_data["E1"][0]) == 3072
    clean = tmp_path / "clean.vtk"  # the merged mesh is the clean one: the same per-face strain
    assert _run(["strain", HEART0, HEART8, "-o", clean, "--method", "domain"], capsys)[0] == 0
    np.testing.assert_allclose(mesh.cell_data["E1"][0], meshio.read(clean).cell_data["E1"][0])
    faces = jaxstrain.mesh_strain(V0, V8, F)
    result = json.loads(stdout)
    for key in ("E1", "E2"):
        assert result[key]["median"] == pytest.approx(
            float(np.median(getattr(faces, key))), abs=1e-3
        )


@pytest.mark.skipif(not hasattr(jaxstrain, "MeshSurface"), reason="needs MeshSurface")
def test_strain_unsupported_topology_names_file(tmp_path, capsys):
    epi = heart_frame(8, "EPICARDIAL")  # four boundary loops: no common parameter domain
    code, _, err = _run(["strain", HEART0, epi, "-o", tmp_path / "o.vtk"], capsys)
    line = _one_error_line(err)
    assert code == 2 and str(epi) in line and "topology" in line


@pytest.mark.skipif(
    not (hasattr(jaxstrain, "relax") and hasattr(jaxstrain, "MeshSurface")),
    reason="needs relax and MeshSurface",
)
def test_relax_heart_small(tmp_path, capsys):
    out = tmp_path / "relax.npz"
    code, stdout, err = _run(
        ["relax", HEART0, HEART8, "-o", out, "--grid", "12", "8", "--json", "--no-progress",
         "--holes", "keep"], capsys
    )
    assert code == 0, err
    result = json.loads(stdout)
    data = np.load(out)
    assert data["phi"].shape == (12, 8, 2) and np.all(np.isfinite(data["E1_after"]))
    assert data["vertex_xyz"].shape == (1572, 3) and np.all(np.isfinite(data["vertex_xyz"]))
    assert Path(result["figure"]).read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
@pytest.mark.parametrize("frame", [8, 20])
def test_relax_raw_two_valve_lv_strict_converges(tmp_path, capsys, frame):
    """The raw two-valve LV frames, as the files come: the strip grid cannot follow the map
    (it stops on a fold), so `--holes auto` caps the two valve loops and relaxes on the sphere."""
    out = tmp_path / "r.npz"
    code, stdout, err = _run(
        ["relax", HEART0, heart_frame(frame), "-o", out, "--strict", "--no-figure", "--no-progress", "--json"],
        capsys,
    )
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["converged"] and summary["result"] in (0, 4) and summary["holes_capped"] == 2
    assert "vary in shape by a factor" in summary["holes_reason"]  # capped without a strip attempt
    data = np.load(out)
    assert data["vertex_xyz"].shape == (1572, 3) and np.all(np.isfinite(data["vertex_xyz"]))
    assert np.all(data["vertex_face"] >= 0) and np.all(data["vertex_face"] < 3072)  # the file's faces
    on_cap = data["grid_on_cap"]  # the summary's energies leave these grid points out
    assert on_cap.shape == data["E1_after"].shape[:1] and 0 < on_cap.sum() < 0.2 * on_cap.size
    # frames of one template: the relaxed correspondence stays near vertex i <-> vertex i
    V8 = np.asarray(trimesh.load(heart_frame(frame), process=False).vertices)
    assert np.median(np.linalg.norm(data["vertex_xyz"] - V8, axis=1)) < 2.5  # mm; measured 1.19 (008), 0.34 (020)


@pytest.mark.slow
def test_relax_raw_two_valve_lv_kept_on_the_strip_is_not_converged(tmp_path, capsys):
    """`--holes keep`: the strip relaxation's fold stop is reported, exit 3 (the default, and
    `--strict`); `--no-strict` exits 0 with the warning."""
    code, stdout, err = _run(
        ["relax", HEART0, HEART8, "-o", tmp_path / "r.npz", "--strict", "--no-figure", "--no-progress",
         "--holes", "keep", "--json"],
        capsys,
    )
    assert code == 3 and "did not converge" in err
    assert json.loads(stdout)["holes_capped"] == 0
    # the default is --strict: the result is written, and the status says it did not converge
    args = ["relax", HEART0, HEART8, "--no-figure", "--no-progress", "--holes", "keep"]
    code, _, err = _run([*args, "-o", tmp_path / "d.npz"], capsys)
    assert code == 3 and "exit status 3 (--no-strict: 0)" in err and (tmp_path / "d.npz").exists()
    code, _, err = _run([*args, "-o", tmp_path / "n.npz", "--no-strict"], capsys)
    assert code == 0 and "did not converge" in err and (tmp_path / "n.npz").exists()


@pytest.mark.skipif(
    not (hasattr(jaxstrain, "similarity_matrix") and hasattr(jaxstrain, "MeshSurface")),
    reason="needs similarity_matrix and MeshSurface",
)
def test_similarity_heart_small(tmp_path, capsys):
    csv = tmp_path / "d.csv"
    code, stdout, err = _run(
        [
            "similarity",
            HEART0,
            HEART8,
            heart_frame(4),
            "--grid",
            "10",
            "7",
            "--csv",
            csv,
            "--matrix",
            "--json",
            "--no-progress",
            "--holes",
            "keep",  # the strip's grid (--holes auto caps the raw two-valve LV: the sphere)
            "--no-strict",  # the raw LV's strip relaxations diverge (result 5): exit 3 by default
        ],
        capsys,
    )
    assert code == 0, err
    D = np.asarray(json.loads(stdout)["matrix"])
    assert D.shape == (3, 3) and np.all(np.isfinite(D)) and np.all(D >= -1e-9)
    assert np.all(np.diag(D) == 0) and np.all(D[~np.eye(3, dtype=bool)] > 0)
    assert csv.read_text().count("\n") == 4


@pytest.mark.skipif(not hasattr(jaxstrain, "MeshSurface"), reason="needs MeshSurface")
def test_frames_of_one_template_share_uv():
    from jaxstrain._cli._inputs import mesh_surfaces

    a, b = mesh_surfaces([HEART0, HEART8]).surfaces
    np.testing.assert_array_equal(np.asarray(a.uv), np.asarray(b.uv))
    V8, _ = load_mesh(HEART8)
    np.testing.assert_allclose(np.asarray(b.V), V8, rtol=1e-6)


def test_frames_of_one_repaired_template_share_uv(tmp_path):
    from jaxstrain._cli._inputs import mesh_surfaces as _mesh_surfaces

    V0, F = load_mesh(HEART0)
    V8, _ = load_mesh(HEART8)
    files = [_seam_split(tmp_path / f"{k}.obj", V, F) for k, V in (("a", V0), ("b", V8))]
    with pytest.warns(UserWarning, match="a.obj: repaired mesh: merged 1"):
        a, b = _mesh_surfaces(files).surfaces
    assert a.V.shape == (1572, 3) and a.vertex_map[1572] == 100
    np.testing.assert_array_equal(np.asarray(a.uv), np.asarray(b.uv))
    np.testing.assert_allclose(np.asarray(b.V), V8, rtol=1e-6)


@pytest.mark.slow
def test_relax_per_vertex_output_in_the_file_numbering(tmp_path, capsys):
    V0, F = load_mesh(HEART0)
    V8, _ = load_mesh(HEART8)
    a, b = _seam_split(tmp_path / "a.obj", V0, F), _seam_split(tmp_path / "b.obj", V8, F)
    out = tmp_path / "relax.npz"
    code, _, err = _run(
        ["relax", a, b, "-o", out, "--grid", "12", "8", "--no-figure", "--no-progress"], capsys
    )
    assert code == 0, err
    data = np.load(out)
    xyz, face, bary = data["vertex_xyz"], data["vertex_face"], data["vertex_bary"]
    assert xyz.shape == (1573, 3) and np.all(np.isfinite(xyz))
    np.testing.assert_allclose(xyz[1572], xyz[100])
    Fb = load_mesh(b)[1]  # faces of the deformed file: the points rebuilt from them
    Vb = load_mesh(b)[0]
    np.testing.assert_allclose(np.einsum("nk,nkx->nx", bary, Vb[Fb[face]]), xyz, atol=1e-4)


# --------------------------------------------------------------------------- installed script


def _script() -> list[str]:
    exe = shutil.which("jaxstrain", path=str(Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "jaxstrain"]


def test_console_script_real_and_bad_files(bad_files, tmp_path):
    out = tmp_path / "heart.vtk"
    ok = subprocess.run(
        _script() + ["strain", str(HEART0), str(HEART8), "-o", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["faces"] == 3072 and out.exists()
    again = subprocess.run(
        _script() + ["strain", str(HEART0), str(bad_files["nan"]), "-o", str(tmp_path / "n.vtk")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert again.returncode == 2
    line = _one_error_line(again.stderr)
    assert str(bad_files["nan"]) in line


def test_python_m_version():
    res = subprocess.run(
        [sys.executable, "-m", "jaxstrain", "--version"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0 and jaxstrain.__version__ in res.stdout


@pytest.mark.slow
def test_relax_holes_auto_keeps_the_strip_result_when_capping_fails(tmp_path, capsys, monkeypatch):
    from jaxstrain._mesh import _caps

    def refuse(*args):
        raise ValueError("(test)")

    monkeypatch.setattr(_caps, "cap_mesh", refuse)  # the library's capping (MeshSurface(holes=...))
    out = tmp_path / "r.npz"
    code, stdout, err = _run(["relax", HEART0, HEART8, "-o", out, "--strict", "--no-figure", "--no-progress", "--json"], capsys)
    assert code == 3 and err.count("not capped") == 1 and "(test); the loops are kept" in err and out.exists()
    assert json.loads(stdout)["holes_capped"] == 0


@pytest.mark.parametrize(
    ("option", "text", "said"),
    [
        ("--pins", "0.5 0.5\n", ("--pins", "--holes cap")),  # parameter points of the strip
        # capped meshes append their cap centres: landmarks still name the files' vertices
        ("--landmarks", "0 0\n500 1572\n", ("deformed vertex 1572 is out of range [0, 1571]", "line 2")),
    ],
)
def test_relax_holes_cap_refusals(tmp_path, capsys, option, text, said):
    path = tmp_path / "input.txt"
    path.write_text(text)
    code, _, err = _run(
        ["relax", HEART0, HEART8, "-o", tmp_path / "r.npz", "--holes", "cap", option, path, "--no-progress"],
        capsys,
    )
    line = _one_error_line(err)
    assert code == 2 and all(words in line for words in said), line


def test_relax_strip_pins_on_tubes_that_auto_capped_are_refused(tmp_path, capsys):
    """Issue 30 item 11: `s t` pins are points of the strip; `--holes auto` capped the raw LV (its
    strip grid cannot follow it), so they mean nothing there: one line, naming the way out."""
    path = tmp_path / "pins.txt"
    path.write_text("0.5 0.5\n")
    code, _, err = _run(["relax", HEART0, HEART8, "-o", tmp_path / "r.npz", "--pins", path, "--no-progress"], capsys)
    line = _one_error_line(err)
    assert code == 2 and "pins are parameter points of the square or strip" in line, line
    assert "capped holes" in line and "--holes keep keeps them" in line and not (tmp_path / "r.npz").exists()


def test_relax_holes_cap_refuses_a_strip_grid(tmp_path, capsys):
    """`--holes cap` relaxes on the cubed sphere: an NS NT grid is refused, not replaced."""
    code, _, err = _run(
        ["relax", HEART0, HEART8, "-o", tmp_path / "r.npz", "--holes", "cap", "--grid", "24", "20", "--no-progress"],
        capsys,
    )
    assert code == 2 and "--grid N N" in _one_error_line(err)
