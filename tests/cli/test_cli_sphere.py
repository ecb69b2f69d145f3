"""The command line on closed meshes: strain (faces and domain, aligned), relax on the sphere
(npz with the vertex correspondence, a mesh file, the figure), similarity refused clearly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jaxstrain._cli._main import main
from tests.sphere_fixtures import icosphere, uv_sphere


def _write_obj(path: Path, V, F) -> Path:
    lines = [f"v {x} {y} {z}" for x, y, z in V] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")
    return path


def _potato(U):
    return U * [1.0, 1.5, 2.5] * (1 + 0.15 * U[:, [0]] * U[:, [1]] + 0.1 * U[:, [2]] ** 3)


@pytest.fixture(scope="module")
def closed(tmp_path_factory):
    d = tmp_path_factory.mktemp("closed")
    Vi, Fi = icosphere(3)
    Vu, Fu = uv_sphere((32, 24))
    Ui, Uu = (V / np.linalg.norm(V, axis=1, keepdims=True) for V in (Vi, Vu))
    return {
        "a": _write_obj(d / "a.obj", _potato(Ui), Fi),
        "a2": _write_obj(d / "a2.obj", 1.05 * _potato(Ui), Fi),  # same connectivity, 5% larger
        "b": _write_obj(d / "b.obj", 1.05 * _potato(Uu), Fu),  # the same, meshed another way
    }


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_strain_of_closed_meshes(closed, tmp_path, capsys):
    e = (1.05**2 - 1) / 2
    code, out, err = _run(["strain", closed["a"], closed["a2"], "-o", tmp_path / "s.vtk", "--json"], capsys)
    assert code == 0, err
    r = json.loads(out)
    assert r["E1"]["median"] == pytest.approx(e, abs=1e-4) and r["E2"]["median"] == pytest.approx(e, abs=1e-4)
    # meshed differently: through the sphere, after alignment (the initial map: not exact)
    code, out, err = _run(["strain", closed["a"], closed["b"], "-o", tmp_path / "t.vtk", "--json"], capsys)
    assert code == 0, err
    r = json.loads(out)
    assert abs(r["E1"]["median"] - e) < 0.05 and abs(r["E2"]["median"] - e) < 0.05


@pytest.mark.slow
def test_relax_of_closed_meshes(closed, tmp_path, capsys):
    out = tmp_path / "r.npz"
    code, stdout, err = _run(["relax", closed["a"], closed["b"], "-o", out, "--json", "--no-progress"], capsys)
    assert code == 0, err
    r = json.loads(stdout)
    data = np.load(out)
    n = r["grid"][0]
    assert data["st"].shape == data["phi"].shape == (6 * n * n, 3)
    assert np.allclose(np.linalg.norm(data["phi"], axis=1), 1.0, atol=1e-5)
    assert data["vertex_xyz"].shape == (642, 3) and np.all(data["vertex_inside"])
    # the uniform 5% stretch is what is left: energy 2 e^2 = 0.00525 (measured 0.0056 at n = 8)
    assert r["energy_after"]["mean"] < r["energy_before"]["mean"]
    assert abs(r["energy_after"]["mean"] - 2 * ((1.05**2 - 1) / 2) ** 2) < 1e-3
    assert Path(r["figure"]).read_bytes()[:4] == b"\x89PNG"
    code, _, err = _run(["relax", closed["a"], closed["a2"], "-o", tmp_path / "r.vtk", "--no-figure"], capsys)
    assert code == 0 and (tmp_path / "r.vtk").stat().st_size > 0, err
    code, _, err = _run(["relax", closed["a"], closed["b"], "-o", tmp_path / "x.npz", "--grid", "8", "6"], capsys)
    assert code != 0 and "cubed sphere" in err


def test_similarity_of_closed_meshes_is_refused(closed, capsys):
    code, _, err = _run(["similarity", closed["a"], closed["b"]], capsys)
    assert code != 0 and "closed meshes" in err
