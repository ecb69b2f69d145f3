"""The command line on closed meshes: strain (faces and domain, aligned), relax on the sphere
(npz with the vertex correspondence, a mesh file, the figure), similarity of closed meshes (and a mix
with open ones refused in one line)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jaxstrain._cli._main import main
from tests.sphere_fixtures import chiral_pair, icosphere, uv_sphere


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


@pytest.fixture(scope="module")
def small_closed(tmp_path_factory):
    """A 162-vertex icosphere, a mild and a strong ellipsoid of its vertices (one connectivity:
    one shared parameterisation, nothing to align), and an open square patch."""
    d = tmp_path_factory.mktemp("small")
    V, F = icosphere(2)
    s, t = (x.ravel() for x in np.meshgrid(np.linspace(0, 1, 6), np.linspace(0, 1, 6), indexing="ij"))
    idx = np.arange(36).reshape(6, 6)
    a, b, c, e = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    Fp = np.concatenate([np.stack(q, -1).reshape(-1, 3) for q in ((a, b, c), (a, c, e))])
    return {
        "sphere": _write_obj(d / "sphere.obj", V, F),
        "mild": _write_obj(d / "mild.obj", V * [1, 1, 1.2], F),
        "strong": _write_obj(d / "strong.obj", V * [1, 1.4, 2], F),
        "patch": _write_obj(d / "patch.obj", np.stack([s, t, 0 * s], 1), Fp),
    }


def _one_error_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("jaxstrain: error: ") and "Traceback" not in err, err
    return lines[0]


def test_similarity_of_closed_meshes(small_closed, tmp_path, capsys):
    files = [small_closed[k] for k in ("sphere", "mild", "strong")]
    csv = tmp_path / "d.csv"
    code, out, err = _run(["similarity", *files, "--csv", csv, "--no-progress"], capsys)
    assert code == 0, err
    lines = out.strip().splitlines()
    assert lines[0].startswith("a\tb\tdistance") and len(lines) == 1 + 6 + 1 and lines[-1] == f"wrote {csv}"
    rows = [line.split(",") for line in csv.read_text().strip().splitlines()]
    assert rows[0] == ["a", "b", "distance"] and len(rows) == 7
    d = {(Path(a).stem, Path(b).stem): float(v) for a, b, v in rows[1:]}
    # the sphere is closer to the mild ellipsoid than to the strong one (measured 0.0131, 0.796 at n = 8)
    assert 0 < d["sphere", "mild"] < 0.05 < 0.3 < d["sphere", "strong"]
    code, out, err = _run(["similarity", *files[:2], "--json", "--symmetric", "--no-progress"], capsys)
    assert code == 0, err
    r = json.loads(out)
    assert r["grid"] == [8, 8] and r["domain"] == "sphere" and r["alignment"] is None  # n from 162 vertices
    assert r["matrix"][0][1] == r["matrix"][1][0] > 0 and r["not_converged"] == 0
    assert [p["alignment"] for p in r["pairs"]] == [None, None]  # one connectivity: not aligned


def test_similarity_of_closed_and_open_meshes_is_refused(small_closed, capsys):
    sphere, mild, patch = small_closed["sphere"], small_closed["mild"], small_closed["patch"]
    code, _, err = _run(["similarity", sphere, patch], capsys)
    line = _one_error_line(err)
    assert code == 2 and "different topology" in line and str(sphere) in line and str(patch) in line
    code, _, err = _run(["similarity", sphere, patch, mild], capsys)
    line = _one_error_line(err)
    assert code == 2 and f"closed (the sphere): {sphere}, {mild}; a disk (the square): {patch}" in line
    code, _, err = _run(["similarity", sphere, mild, "--grid", "8", "6"], capsys)
    assert code == 2 and "cubed sphere" in _one_error_line(err)
    code, _, err = _run(["similarity", sphere, mild, "--grid", "2", "2"], capsys)
    assert code == 2 and "N >= 4" in _one_error_line(err)


def test_relax_of_a_closed_pair_far_from_the_origin_keeps_its_positions(tmp_path, capsys):
    """Issue 30, case 8: offset by 1e6, `vertex_xyz` (and the grid's points) were off by a
    median of 0.029 on a radius of 1.2 (measured here): the origin was added back in float32.
    Now the run without the offset, plus the offset, in float64."""
    from tests.sphere_fixtures import ellipsoid

    V, F = ellipsoid(2, (1.0, 1.1, 1.2))
    shift, size = 1e6, np.ptp(1.2 * V, axis=0).max()
    z = {}
    for offset in (0.0, shift):
        a = _write_obj(tmp_path / f"a{offset:g}.obj", (V + offset).tolist(), F)
        b = _write_obj(tmp_path / f"b{offset:g}.obj", (1.2 * V + offset).tolist(), F)
        out = tmp_path / f"r{offset:g}.npz"
        code, _, err = _run(["relax", a, b, "-o", out, "--no-figure", "--no-progress"], capsys)
        assert code == 0, err
        z[offset] = np.load(out)
    for key in ("vertex_xyz", "ref_points", "def_points"):
        err = np.linalg.norm(z[shift][key] - shift - z[0.0][key], axis=-1)
        assert err.max() < 1e-4 * size, (key, np.median(err), err.max())


def test_contradicting_landmarks_on_closed_meshes_name_the_line(tmp_path, capsys):
    """Issue 30, case 13: the sphere's landmark contradiction named the file but no line."""
    from tests.sphere_fixtures import ellipsoid

    V, F = ellipsoid(2, (1.0, 1.5, 2.5))
    W, G = ellipsoid(3, (1.0, 1.5, 2.5))
    nearest = lambda p: int(np.argmin(np.linalg.norm(W - p, axis=1)))  # noqa: E731
    a, b = _write_obj(tmp_path / "a.obj", V, F), _write_obj(tmp_path / "b.obj", 1.1 * W, G)
    # the last: vertex 14's far side, 55 degrees from any fit of the others (test_align.py)
    pairs = [(i, nearest(V[i])) for i in range(4)] + [(14, nearest(-V[14]))]
    path = tmp_path / "lm.txt"
    path.write_text("# reference deformed\n" + "\n".join(f"{i} {j}" for i, j in pairs) + "\n")
    for cmd, out in (("relax", "r.npz"), ("strain", "s.vtk")):
        code, _, err = _run([cmd, a, b, "-o", tmp_path / out, "--landmarks", path], capsys)
        lines = [x for x in err.splitlines() if x.startswith("jaxstrain: error:")]
        assert code == 2 and len(lines) == 1, err
        assert f"{path}: line 6: " in lines[0] and "landmark 4 contradicts" in lines[0], lines[0]


def test_vertex_landmarks_of_a_triangle_soup_are_read_in_the_file_numbering(tmp_path, capsys):
    """Issue 30, item 2: a closed triangle soup (3,840 vertices merged to 642) with landmarks in the
    file's numbering. Before: 'reference vertex indices out of range' (indices >= 642) or another
    vertex read."""
    from tests.relax.test_sphere_landmarks import AXES, DIRS, FLIP, _ellipsoid_case, _soup

    (A, Fa), (B, Fb), move, _ = _ellipsoid_case()
    Vs, Fs = _soup(A, Fa)
    P = DIRS / np.linalg.norm(DIRS, axis=1, keepdims=True) * AXES
    near = lambda V, X: np.argmin(np.linalg.norm(V[None] - X[:, None], axis=2), axis=1)  # noqa: E731
    iv = near(A, P)
    soup_idx = [int(np.flatnonzero(np.all(Vs == A[i], axis=1)).max()) for i in iv]
    assert max(soup_idx) >= len(A)
    path = tmp_path / "lm.txt"
    path.write_text("".join(f"{i} {j}\n" for i, j in zip(soup_idx, near(B, move(A[iv], FLIP)), strict=True)))
    a, b = _write_obj(tmp_path / "soup.obj", Vs, Fs), _write_obj(tmp_path / "b.obj", B, Fb)
    code, out, err = _run(["strain", a, b, "-o", tmp_path / "s.vtk", "--landmarks", path, "--json"], capsys)
    assert code == 0, err
    al = json.loads(out)["alignment"]
    assert al["n_landmarks"] == 4 and np.degrees(al["landmark_max"]) < 10, al


def test_a_symmetric_closed_shape_is_not_passed_off_as_certain(tmp_path, capsys):
    """Issue 26, item 4: an ellipsoid with three distinct axes meshed twice (icosphere, UV sphere
    permuted, rotated, stretched). `strain` chose one symmetric copy silently (its Procrustes
    runner-up 8% behind, above the 2% tie); now it decides as `relax` does and warns in one line.
    Landmarks decide: no warning, and the copy they name."""
    from tests.relax.test_sphere_landmarks import AXES, DIRS, FLIP, _ellipsoid_case

    (A, Fa), (B, Fb), move, _ = _ellipsoid_case()
    a, b = _write_obj(tmp_path / "a.obj", A, Fa), _write_obj(tmp_path / "b.obj", B, Fb)
    code, _, err = _run(["strain", a, b, "-o", tmp_path / "s.vtk"], capsys)
    assert code == 0, err
    warned = [x for x in err.splitlines() if "ambiguous" in x]
    assert len(warned) == 1 and warned[0].startswith("jaxstrain: warning: ") and "symmetric" in warned[0], err
    P = DIRS / np.linalg.norm(DIRS, axis=1, keepdims=True) * AXES
    Q = move(P, FLIP)
    path = tmp_path / "lm.txt"
    path.write_text("".join(" ".join(f"{x:.9g}" for x in (*p, *q)) + "\n" for p, q in zip(P, Q, strict=True)))
    code, out, err = _run(["strain", a, b, "-o", tmp_path / "t.vtk", "--landmarks", path, "--json"], capsys)
    assert code == 0 and "ambiguous" not in err, err
    al = json.loads(out)["alignment"]
    assert al["n_landmarks"] == 4 and np.degrees(al["landmark_max"]) < 5, al


def test_closed_meshes_are_pinned_by_points_on_the_reference(small_closed, tmp_path, capsys, monkeypatch):
    """Issue 30 item 11: `--pins` takes `x y z` points, snapped to the reference mesh and given
    to `relax` as its parameter values (unit vectors on the sphere, `s t` on the square); `s t`
    on a closed mesh, a point far from the mesh, and mixed lines: one line naming the file."""
    import jaxstrain._pairing._api as api
    from jaxstrain import MeshSurface
    from jaxstrain._cli._inputs import load_mesh, pins_on_reference, read_pins

    V, _ = load_mesh(small_closed["sphere"])
    pins = tmp_path / "pins.txt"
    pins.write_text("# x y z\n" + "".join(f"{x} {y} {z}\n" for x, y, z in 1.02 * V[[0, 40, 100]]))
    seen = {}
    relax = api.relax
    monkeypatch.setattr(api, "relax", lambda *a, **k: seen.update(k) or relax(*a, **k))
    out = tmp_path / "o.npz"
    code, _, err = _run(["relax", small_closed["sphere"], small_closed["mild"], "-o", out, "--no-figure",
                         "--pins", pins], capsys)
    assert code == 0, err
    got = np.asarray(seen["pins"])
    assert got.shape == (3, 3)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-12)
    ref = MeshSurface(*load_mesh(small_closed["sphere"]))
    near = np.linalg.norm(np.asarray(ref(got)) - V[[0, 40, 100]], axis=1)
    assert near.max() < 1e-3  # the snapped points (radius 1.02 -> 1) are the vertices
    # on the square: x y z points become s t on the patch
    Vp, Fp = load_mesh(small_closed["patch"])
    patch = MeshSurface(Vp, Fp)
    P = np.array([[0.3, 0.4, 0.05], [0.8, 0.1, -0.02]])
    pins.write_text("".join(f"{x} {y} {z}\n" for x, y, z in P))
    st = pins_on_reference(pins, *read_pins(pins), patch, 1.0)
    np.testing.assert_allclose(np.asarray(patch(st)), P * [1, 1, 0], atol=1e-6)
    for text, want in (("0.2 0.5\n", "pins 's t' are parameter points of the square or strip"),
                       ("0 0 9\n", "line 1: the pin lies"), ("1 0 0\n0.2 0.5\n", "line 2: 2 numbers after")):
        pins.write_text(text)
        code, _, err = _run(["relax", small_closed["sphere"], small_closed["mild"], "-o", tmp_path / "x.npz",
                             "--no-figure", "--pins", pins], capsys)
        assert code == 2 and want in _one_error_line(err) and str(pins) in err


def test_an_inside_out_copy_pairs_vertex_i_and_a_unit_mismatch_is_named(small_closed, tmp_path, capsys):
    """Issue 30 item 13: a deformed file whose faces are the reference's each reversed is the
    same connectivity (one warning line; the per-face strain of vertex i <-> vertex i: E1 = 0.22
    along z, not a search's 0.149); sizes 1000x apart warn "units differ? (mm vs m)"."""
    from jaxstrain._cli._inputs import load_mesh

    V, F = load_mesh(small_closed["sphere"])
    flipped = _write_obj(tmp_path / "flipped.obj", V * [1, 1, 1.2], F[:, ::-1])
    code, out, err = _run(["strain", small_closed["sphere"], flipped, "-o", tmp_path / "s.vtk", "--json"], capsys)
    assert code == 0, err
    warned = [line for line in err.splitlines() if "inside-out" in line]
    assert len(warned) == 1 and warned[0].startswith("jaxstrain: warning: ") and str(flipped) in warned[0]
    res = json.loads(out)
    assert res["method"] == "faces" and res["E1"]["max"] == pytest.approx(0.5 * (1.2**2 - 1), rel=1e-4)
    big = _write_obj(tmp_path / "big.obj", 1000.0 * V * [1, 1, 1.2], F)
    code, out, err = _run(["strain", small_closed["sphere"], big, "-o", tmp_path / "b.vtk", "--json"], capsys)
    assert code == 0 and "inside-out" not in err
    warned = [line for line in err.splitlines() if "units differ? (mm vs m)" in line]
    assert len(warned) == 1 and str(big) in warned[0]
    code, out, err = _run(["strain", small_closed["sphere"], small_closed["mild"], "-o", tmp_path / "m.vtk"], capsys)
    assert code == 0 and "units differ" not in err and "inside-out" not in err


def test_library_relax_warns_of_an_inside_out_copy(small_closed):
    import warnings

    import jaxstrain._pairing._api as api
    from jaxstrain import MeshSurface
    from jaxstrain._cli._inputs import load_mesh

    V, F = load_mesh(small_closed["sphere"])
    ref, dfm = MeshSurface(V, F), MeshSurface(V * [1, 1, 1.2], F[:, ::-1])
    with pytest.warns(UserWarning, match=r"relax: the deformed mesh's faces are the reference's, each reversed"):
        api._warn_inside_out(ref, dfm)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        api._warn_inside_out(ref, MeshSurface(V * [1, 1, 1.2], F))


def test_strain_of_a_mirror_image_says_so_in_one_line(tmp_path, capsys):
    """Issue 30 item 5: `strain` of a chiral shape and its mirror image (meshed another way)
    warns once that it is a mirror image, and strains as the unmirrored copy does."""
    (A, Fa), (B, Fb) = chiral_pair()
    a = _write_obj(tmp_path / "a.obj", A, Fa)
    results = {}
    for name, V in (("copy", B), ("mirror", B * [-1.0, 1.0, 1.0])):
        b = _write_obj(tmp_path / f"{name}.obj", V, Fb if name == "copy" else np.asarray(Fb)[:, ::-1])
        code, out, err = _run(["strain", a, b, "-o", tmp_path / f"{name}.vtk", "--json"], capsys)
        assert code == 0, err
        results[name] = (json.loads(out), [line for line in err.splitlines() if "mirror image" in line])
    (copy, none), (mirror, said) = results["copy"], results["mirror"]
    assert not none and len(said) == 1 and said[0].startswith("jaxstrain: warning: ")
    assert mirror["alignment"]["mirror_3d"] and not copy["alignment"]["mirror_3d"]
    assert mirror["E1"]["max"] == pytest.approx(copy["E1"]["max"], abs=1e-3)
