"""`jaxstrain track`: outputs, CSV, refusal to overwrite, a frame that fails to read, --strict."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import jaxstrain._sequence
from jaxstrain._cli._main import main
from tests.sphere_fixtures import icosphere

SCALES = (1.0, 1.2, 0.9)


def _write_obj(path: Path, V, F) -> Path:
    lines = [f"v {x} {y} {z}" for x, y, z in V] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def frames(tmp_path):
    V, F = icosphere(1)
    return [str(_write_obj(tmp_path / f"f{k}.obj", s * V, F)) for k, s in enumerate(SCALES)]


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_track_writes_npz_csv_figure(frames, tmp_path, capsys):
    out, table, fig = tmp_path / "t.npz", tmp_path / "c.csv", tmp_path / "c.png"
    code, stdout, err = _run(["track", *frames, "-o", out, "--csv", table, "--figure", fig, "--periodic",
                              "--times", 0, 0.1, 0.2, "--period", 0.3, "--axis", 0, 0, -1, 0, 0, 1, "--json"], capsys)
    assert code == 0, err
    result = json.loads(stdout)
    assert result["closure"] is not None and result["closure"] < 2e-3
    with np.load(out) as z:
        assert z["vertex_xyz"].shape[0] == 3
        np.testing.assert_allclose(z["mean_E1"], (np.square(SCALES) - 1) / 2, atol=3e-3)
        assert list(z["frames"]) == frames
    rows = list(csv.DictReader(table.open()))
    assert [r["file"] for r in rows] == frames
    assert [float(r["time"]) for r in rows] == [0, 0.1, 0.2]
    np.testing.assert_allclose([float(r["mean_E_ll"]) for r in rows], (np.square(SCALES) - 1) / 2, atol=3e-3)
    assert fig.stat().st_size > 1000


def test_track_blend_needs_periodic_and_reports_smoothness(frames, tmp_path, capsys):
    code, _, err = _run(["track", *frames, "-o", tmp_path / "a.npz", "--method", "blend"], capsys)
    assert code == 2 and "needs periodic=True" in err and not (tmp_path / "a.npz").exists()
    out = tmp_path / "b.npz"
    code, stdout, err = _run(["track", *frames, "-o", out, "--method", "blend", "--periodic", "--json"], capsys)
    assert code == 0, err
    result = json.loads(stdout)
    assert result["method"] == "blend" and result["closure"] < 2e-3
    # three frames scaled 1.0, 1.2, 0.9 around the cycle: every vertex's second difference is
    # (s_prev - 2 s + s_next) |V| at each frame, and the icosphere's vertices are unit vectors
    scale = np.asarray(SCALES)
    d2 = np.abs(np.roll(scale, 1) - 2 * scale + np.roll(scale, -1))
    assert result["smoothness"] == pytest.approx(np.sqrt(np.mean(d2**2)), abs=3e-3)
    with np.load(out) as z:
        assert float(z["smoothness"]) == pytest.approx(result["smoothness"])


def test_track_refuses_to_overwrite(frames, tmp_path, capsys):
    out = tmp_path / "t.npz"
    out.write_bytes(b"keep")
    code, _, err = _run(["track", *frames, "-o", out], capsys)
    assert code == 2 and "overwrite" in err
    assert out.read_bytes() == b"keep"
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".npz") == ["t.npz"]


def test_a_frame_that_fails_to_read_is_named(frames, tmp_path, capsys):
    bad = tmp_path / "bad.obj"
    bad.write_text("not a mesh\n")
    code, _, err = _run(["track", frames[0], str(bad), frames[2], "-o", tmp_path / "t.npz"], capsys)
    assert code == 2
    assert "frame 1" in err and "bad.obj" in err
    assert not (tmp_path / "t.npz").exists()


def test_a_frame_that_does_not_converge_exits_3_unless_no_strict(frames, tmp_path, capsys, monkeypatch):
    V, F = icosphere(1)
    frames[1] = str(_write_obj(tmp_path / "bent.obj", V * [1.6, 0.8, 1.0] + 0.3 * V[:, :1] ** 2, F))
    real = jaxstrain._sequence.track
    monkeypatch.setattr(jaxstrain._sequence, "track", lambda *a, **k: real(*a, max_iterations=2, **k))
    code, _, err = _run(["track", *frames, "-o", tmp_path / "t.npz", "--strict"], capsys)
    assert code == 3 and "did not converge" in err and "bent.obj" in err
    code, _, err = _run(["track", *frames, "-o", tmp_path / "d.npz"], capsys)  # the default
    assert code == 3 and "exit status 3 (--no-strict: 0)" in err and (tmp_path / "d.npz").exists()
    assert "did not converge (frame" not in err  # the library's warning: said once, by file
    code, _, err = _run(["track", *frames, "-o", tmp_path / "u.npz", "--no-strict"], capsys)
    assert code == 0 and "did not converge" in err and "exit status" not in err
