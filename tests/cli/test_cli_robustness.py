"""CLI and file robustness (issue 9): malformed inputs give one error line, outputs are atomic, never clobbered."""

from __future__ import annotations

import numpy as np
import pytest

import jaxstrain as js
from jaxstrain._cli._main import main
from jaxstrain._cli._parts import heart_frame
from jaxstrain._mesh._io import atomic_output


def _plane(n: int = 5):
    s, t = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    V = np.stack([s.ravel(), t.ravel(), np.zeros(n * n)], 1)
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel(), i[:-1, 1:].ravel()
    return V, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def _obj(path, V, F):
    lines = [f"v {x} {y} {z}" for x, y, z in V] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    path.write_text("\n".join(lines) + "\n")
    return path


def _one_error(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("jaxstrain: error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def files(tmp_path):
    V, F = _plane()
    good = _obj(tmp_path / "good.obj", V, F)
    out = {"good": good, "stretched": _obj(tmp_path / "stretched.obj", V * 1.1, F)}
    text = good.read_bytes()
    out["truncated_obj"] = tmp_path / "truncated.obj"
    out["truncated_obj"].write_bytes(text[: len(text) // 2 - 7])  # cut inside a face line
    js.write_mesh(tmp_path / "good.ply", V, F)
    ply = (tmp_path / "good.ply").read_bytes()
    out["truncated_ply"] = tmp_path / "truncated.ply"
    out["truncated_ply"].write_bytes(ply[: len(ply) // 2])
    rng = np.random.default_rng(1)
    for ext in ("obj", "ply", "stl", "off", "vtk"):
        p = tmp_path / f"garbage.{ext}"
        p.write_bytes(bytes(rng.integers(0, 256, 2048, dtype=np.uint8)))
        out[f"garbage_{ext}"] = p
    out["header_only_ply"] = tmp_path / "header.ply"
    out["header_only_ply"].write_text("ply\nformat ascii 1.0\nelement vertex 3\nend_header\n")
    out["bad_index"] = tmp_path / "bad_index.obj"
    out["bad_index"].write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    out["degenerate"] = tmp_path / "degenerate.obj"
    out["degenerate"].write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    return out


BAD = [
    "truncated_obj",
    "truncated_ply",
    "garbage_obj",
    "garbage_ply",
    "garbage_stl",
    "garbage_off",
    "garbage_vtk",
    "header_only_ply",
    "bad_index",
    "degenerate",
]


@pytest.mark.parametrize("kind", BAD)
def test_read_mesh_malformed_is_value_error_or_valid(files, kind):
    """read_mesh either raises ValueError naming the file or returns a valid (V, F) — never anything else."""
    path = files[kind]
    try:
        V, F = js.read_mesh(path)
    except ValueError as err:
        assert str(path) in str(err)
        return
    assert V.ndim == 2 and V.shape[1] == 3 and np.all(np.isfinite(V))
    assert F.ndim == 2 and F.shape[1] == 3 and F.min() >= 0 and F.max() < len(V)


# inputs that cannot be a valid mesh (a truncated file may still be a valid shorter mesh)
CLI_BAD = ["garbage_obj", "garbage_off", "header_only_ply", "bad_index", "degenerate"]


@pytest.mark.parametrize("kind", CLI_BAD)
def test_cli_strain_malformed_inputs_one_line(files, kind, tmp_path, capsys):
    out = tmp_path / "out.ply"
    code = main(["strain", str(files[kind]), str(files["good"]), "-o", str(out)])
    _, err = capsys.readouterr()
    assert code == 2
    assert str(files[kind]) in _one_error(err)
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]  # no temp leftovers


def test_cli_strain_keeps_existing_output(files, tmp_path, capsys):
    out = tmp_path / "out.ply"
    out.write_bytes(b"precious")
    code = main(["strain", str(files["good"]), str(files["stretched"]), "-o", str(out)])
    assert code == 2 and "overwrite" in _one_error(capsys.readouterr()[1])
    assert out.read_bytes() == b"precious"
    assert (
        main(["strain", str(files["good"]), str(files["stretched"]), "-o", str(out), "--overwrite"])
        == 0
    )
    V, F = js.read_mesh(out)
    assert len(F) == 32


def test_cli_failure_during_write_leaves_nothing(files, tmp_path, capsys, monkeypatch):
    """An error (or interrupt) while writing removes the temporary file and leaves no output."""
    import jaxstrain._cli._commands as cli

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "write_mesh_fields", boom)
    out = tmp_path / "out.vtk"
    code = main(["strain", str(files["good"]), str(files["stretched"]), "-o", str(out)])
    assert code == 130
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_atomic_output_interrupted(tmp_path):
    out = tmp_path / "x.ply"
    with pytest.raises(KeyboardInterrupt), atomic_output(out) as tmp:
        with open(tmp, "w") as fh:
            fh.write("partial")
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []
    out.write_text("old")
    with pytest.raises(FileExistsError):
        with atomic_output(out):
            pass
    assert out.read_text() == "old"


@pytest.mark.parametrize(
    "argv",
    [
        ["strain"],
        ["strain", "a.obj"],
        ["relax", "--grid", "x", "y", "a.obj", "b.obj", "-o", "o.npz"],
        ["similarity"],
        ["nosuchcommand"],
        ["strain", "a.obj", "b.obj", "-o", "o.ply", "--method", "bogus"],
    ],
)
def test_cli_usage_errors_exit_2(argv, capsys):
    assert main(argv) == 2
    assert "Traceback" not in capsys.readouterr()[1]


@pytest.mark.parametrize("grid", [["2", "2"], ["0", "5"], ["-3", "5"]])
def test_cli_relax_small_grid_one_line(files, tmp_path, capsys, grid):
    out = tmp_path / "r.npz"
    code = main(
        ["relax", str(files["good"]), str(files["stretched"]), "--grid", *grid, "-o", str(out)]
    )
    _, err = capsys.readouterr()
    assert code == 2, err
    _one_error(err)
    assert not out.exists()


@pytest.mark.parametrize("content", ["0.5\n", "a b\n", "0.5 1.5\n", "nan 0.5\n", "", "\xff\xfe"])
def test_cli_relax_bad_pins_one_line(files, tmp_path, capsys, content):
    pins = tmp_path / "pins.txt"
    pins.write_bytes(content.encode("latin-1"))
    out = tmp_path / "r.npz"
    code = main(
        ["relax", str(files["good"]), str(files["stretched"]), "--pins", str(pins), "-o", str(out)]
    )
    _, err = capsys.readouterr()
    assert code == 2, err
    assert str(pins) in _one_error(err)
    assert not out.exists()


def test_cli_similarity_bad_file_one_line(files, capsys):
    code = main(["similarity", str(files["good"]), str(files["garbage_obj"])])
    _, err = capsys.readouterr()
    assert code == 2 and str(files["garbage_obj"]) in _one_error(err)


def test_cli_similarity_single_shape_one_line(files, capsys):
    code = main(["similarity", str(files["good"])])
    assert code == 2
    _one_error(capsys.readouterr()[1])


def test_cli_strain_heart_to_folded_copy_is_finite(tmp_path, capsys):
    """Folded deformed mesh (mirror in x of part of the heart): per-face values finite, result written."""
    V, F = js.read_mesh(heart_frame(0))
    Vd = V.copy()
    Vd[:, 0] = np.abs(Vd[:, 0] - np.median(Vd[:, 0]))
    ref, dfm = _obj(tmp_path / "r.obj", V, F), _obj(tmp_path / "d.obj", Vd, F)
    out = tmp_path / "o.vtk"
    code = main(["strain", str(ref), str(dfm), "-o", str(out), "--json"])
    o, err = capsys.readouterr()
    if code != 0:  # a degenerate folded face is rejected with one line
        assert code == 2 and str(dfm) in _one_error(err)
        return
    import json

    res = json.loads(o)
    assert np.isfinite(res["E1"]["max"]) and np.isfinite(res["J"]["min"])


def test_warnings_print_as_one_line_without_the_source(capsys):
    import warnings

    from jaxstrain._cli._main import _one_line_warnings

    with _one_line_warnings():
        warnings.warn("the reference parameterisation is very uneven: cell (1, 2)\nsecond line", stacklevel=1)
    err = capsys.readouterr().err
    assert err == "jaxstrain: warning: the reference parameterisation is very uneven: cell (1, 2)\n"
