"""The command line's `--align` and `--landmarks` (issue 16) on a pair of cylinder meshes with an
analytic truth: another triangulation, vertices permuted, the mesh moved rigidly."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from jaxstrain._cli._align import load_landmarks
from jaxstrain._cli._common import InputError
from jaxstrain._cli._main import main
from tests.align_cases import cylinder_case, true_pairs


def _write_obj(path, V, F):
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in np.asarray(V, float)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(F)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """`(case, ref.obj, def.obj, landmark pairs)` of the chiral cylinder case."""
    d = tmp_path_factory.mktemp("align_cli")
    c = cylinder_case()
    ref = _write_obj(d / "ref.obj", *c["ref"])
    dfm = _write_obj(d / "def.obj", *c["dfm"])
    return c, ref, dfm, true_pairs(c, np.array([5, 300, 700]))


def _run(argv, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("always")  # every run prints its warnings (no once-per-location)
        code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _error_line(err):
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("jaxstrain: error: "), err
    return lines[0]


def _relaxed_error(case, npz):
    with np.load(npz) as z:
        return float(np.median(np.linalg.norm(case["home"](z["vertex_xyz"]) - case["truth"], axis=1)))


def test_relax_aligns_by_default_and_not_with_align_none(pair, tmp_path, capsys):
    c, ref, dfm, _ = pair
    out = tmp_path / "r.npz"
    code, stdout, err = _run(["relax", ref, dfm, "-o", out, "--json", "--no-figure", "--strict"], capsys)
    assert code == 0, err
    summary = json.loads(stdout)
    al = summary["alignment"]
    assert al["domain"] == "tube" and not al["ambiguous"] and al["gap"] > 0.05
    assert summary["levels"] == 2 and summary["grid"] == [27, 10]  # from the meshes
    assert _relaxed_error(c, out) < 2.5  # mm (measured 1.8; closest point 4.1)
    out2 = tmp_path / "none.npz"
    code, stdout, err = _run(
        ["relax", ref, dfm, "-o", out2, "--json", "--no-figure", "--align", "none", "--grid", "16", "9"], capsys
    )
    assert code in (0, 3), err
    summary = json.loads(stdout)
    assert summary["alignment"] is None
    assert _relaxed_error(c, out2) > 20.0  # the identity on D is a rotated map


@pytest.mark.parametrize("kind", ["vertices", "points"])
def test_relax_with_landmarks(kind, pair, tmp_path, capsys):
    c, ref, dfm, pairs = pair
    path = tmp_path / "landmarks.txt"
    if kind == "vertices":
        path.write_text("# reference deformed\n" + "\n".join(f"{i} {j}" for i, j in pairs) + "\n")
    else:
        P = np.asarray(c["ref"][0])[pairs[:, 0]]
        Q = c["home"].away(c["truth"][pairs[:, 0]])
        path.write_text("\n".join(" ".join(f"{x:.17g}" for x in np.r_[p, q]) for p, q in zip(P, Q, strict=True)))
    out = tmp_path / "r.npz"
    code, stdout, err = _run(
        ["relax", ref, dfm, "-o", out, "--json", "--no-figure", "--landmarks", path], capsys
    )
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary["landmarks"] == 3 and summary["alignment"]["n_landmarks"] == 3
    assert summary["alignment"]["landmark_max"] < 0.1
    assert _relaxed_error(c, out) < 2.5


def test_landmark_file_errors_name_the_line(pair, tmp_path, capsys):
    c, ref, dfm, pairs = pair
    cases = {
        "format": ("0 1\n2 3 4\n", "line 2: expected 'i j'"),
        "mixed": ("0 1\n1 2 3 4 5 6\n", "line 2: 6 numbers, but line 1 has 2"),
        "float index": ("0 1\n# comment\n2.5 3\n", "line 3: expected two integer vertex indices"),
        "empty": ("# nothing\n", "no landmarks found"),
        "range": ("0 1\n\n5000 2\n", "line 3: landmark 1: reference vertex 5000 is out of range"),
        "nan point": ("1 2 3 4 5 6\nnan 0 0 1 1 1\n", "line 2: NaN or inf"),
    }
    for name, (text, match) in cases.items():
        path = tmp_path / f"{name.replace(' ', '_')}.txt"
        path.write_text(text)
        code, _, err = _run(["relax", ref, dfm, "-o", tmp_path / "x.npz", "--no-figure", "--landmarks", path], capsys)
        line = _error_line(err)
        assert code == 2 and str(path) in line and match in line, (name, line)
    # a landmark paired with a point on the far side of the tube: named by its line
    bad = pairs.copy()
    bad[2, 1] = true_pairs(c, np.array([int(np.argmax(np.linalg.norm(c["truth"] - c["truth"][bad[2, 0]], axis=1)))]))[0, 1]
    path = tmp_path / "contradict.txt"
    path.write_text("\n".join(f"{i} {j}" for i, j in bad))
    code, _, err = _run(["relax", ref, dfm, "-o", tmp_path / "x.npz", "--no-figure", "--landmarks", path], capsys)
    line = _error_line(err)
    assert code == 2 and "line 3: the landmarks contradict every candidate" in line and "landmark 2" in line
    with pytest.raises(InputError, match="no such file"):
        load_landmarks(tmp_path / "missing.txt")


def test_strain_and_similarity_report_the_alignment(pair, tmp_path, capsys):
    c, ref, dfm, pairs = pair
    out = tmp_path / "s.vtk"
    code, stdout, err = _run(["strain", ref, dfm, "-o", out, "--json"], capsys)
    assert code == 0, err
    auto = json.loads(stdout)
    assert auto["method"] == "domain" and auto["alignment"]["domain"] == "tube"
    code, stdout, err = _run(["strain", ref, dfm, "-o", out, "--json", "--overwrite", "--align", "none"], capsys)
    assert code == 0, err
    none = json.loads(stdout)
    assert none["alignment"] is None and auto["E1"] != none["E1"]
    path = tmp_path / "lm.txt"
    path.write_text("\n".join(f"{i} {j}" for i, j in pairs))
    code, stdout, err = _run(["similarity", ref, dfm, "--json", "--landmarks", path], capsys)
    assert code == 0, err
    sim = json.loads(stdout)
    assert sim["alignment"][0] is None and sim["alignment"][1]["n_landmarks"] == 3  # fixed by them
    code, stdout, err = _run(["similarity", ref, dfm, "--json"], capsys)
    assert code == 0, err
    sim_auto = json.loads(stdout)
    assert sim_auto["alignment"][0] is None and sim_auto["alignment"][1]["domain"] == "tube"
    np.testing.assert_allclose(sim["matrix"], sim_auto["matrix"], rtol=0.3)
    code, _, err = _run(["similarity", ref, dfm, ref, "--landmarks", path], capsys)
    assert code == 2 and "needs exactly two shapes" in _error_line(err)


def test_ambiguous_alignment_warns_in_one_line(tmp_path, capsys):
    c = cylinder_case(asym=False)
    ref = _write_obj(tmp_path / "ref.obj", *c["ref"])
    dfm = _write_obj(tmp_path / "def.obj", *c["dfm"])
    code, _, err = _run(["strain", ref, dfm, "-o", tmp_path / "s.vtk"], capsys)
    assert code == 0, err
    lines = [line for line in err.splitlines() if "ambiguous" in line]
    assert len(lines) == 1 and lines[0].startswith("jaxstrain: warning: the alignment") and "landmarks" in lines[0]
