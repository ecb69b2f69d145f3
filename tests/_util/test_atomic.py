"""Atomic outputs: the mode a plain open() gives (issue 18), one missing-folder rule, all-or-nothing
output sets, strict JSON (issue 19)."""

from __future__ import annotations

import contextlib
import json
import os
import stat

import numpy as np
import pytest

import jaxstrain as js
from jaxstrain._util import atomic
from tests.mesh_fixtures import heart


@contextlib.contextmanager
def _umask(mask):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def _plain_mode(tmp_path, mask) -> int:
    with _umask(mask):
        probe = tmp_path / f"plain-{mask:o}.txt"
        with open(probe, "w") as fh:
            fh.write("x")
    return _mode(probe)


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_every_writer_gives_the_mode_of_a_plain_open(tmp_path, mask):
    """`-rw-------` (mkstemp's 0600) under umask 022 was issue 18's finding."""
    import matplotlib.pyplot as plt

    from jaxstrain.plot import save_figure

    V, F = heart(0)
    want = _plain_mode(tmp_path, mask)
    field = js.mesh_strain(V, V * 1.1, F)
    with _umask(mask):
        written = [
            js.write_mesh(tmp_path / "m.vtk", V, F),
            js.write_mesh(tmp_path / "m.ply", V, F),
            js.write_mesh(tmp_path / "m.obj", V, F),
            js.write_strain(tmp_path / "s.vtu", V, F, field),
        ]
        fig = plt.figure()
        save_figure(fig, tmp_path / "f.png")
        atomic.write_json(tmp_path / "d.json", {"a": 1})
        atomic.write_text(tmp_path / "t.csv", "a,b\n")
        written += [tmp_path / "f.png", tmp_path / "d.json", tmp_path / "t.csv"]
    for path in written:
        assert _mode(path) == want, (path, oct(_mode(path)), oct(want))
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_missing_folder_is_an_error_for_every_writer(tmp_path):
    """One rule: .npz, figures and CSV silently created missing folders, meshes did not."""
    import matplotlib.pyplot as plt

    from jaxstrain.plot import save_figure

    V, F = heart(0)
    missing = tmp_path / "nope"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        js.write_mesh(missing / "m.vtk", V, F)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        save_figure(plt.figure(), missing / "f.png")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        atomic.write_text(missing / "t.csv", "x")
    assert not missing.exists()


def test_a_directory_is_named_as_such(tmp_path):
    (tmp_path / "out.vtk").mkdir()
    with pytest.raises(IsADirectoryError, match="is a directory"):
        atomic.check_output(tmp_path / "out.vtk", overwrite=False)
    with pytest.raises(IsADirectoryError, match="is a directory"):
        atomic.check_output(tmp_path / "out.vtk", overwrite=True)


def test_output_set_is_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    b.write_text("old b")
    with atomic.OutputSet(overwrite=True) as outputs:
        outputs.reserve(a)
        outputs.reserve(b)
        assert len([p for p in tmp_path.iterdir() if p.name.startswith(".")]) == 2  # reserved
        atomic.write_text(a, "new a")
        with pytest.raises(RuntimeError):
            with atomic.atomic_output(b) as tmp:
                open(tmp, "w").write("half")
                raise RuntimeError("the second writer fails")
    assert not a.exists() and b.read_text() == "old b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.txt"]
    with atomic.OutputSet(overwrite=True) as outputs:
        atomic.write_text(a, "new a")
        atomic.write_text(b, "new b")
        assert not a.exists()  # nothing in place before the commit
        outputs.commit()
    assert a.read_text() == "new a" and b.read_text() == "new b"


def test_output_set_checks_before_anything_is_written(tmp_path):
    (tmp_path / "x.png").write_text("old")
    with atomic.OutputSet(overwrite=False) as outputs:
        outputs.reserve(tmp_path / "x.vtk")
        with pytest.raises(FileExistsError, match="overwrite"):
            outputs.reserve(tmp_path / "x.png")
        with pytest.raises(ValueError, match="same file"):
            outputs.reserve(tmp_path / "x.vtk")
        with pytest.raises(FileNotFoundError, match="does not exist"):
            outputs.reserve(tmp_path / "no" / "y.vtk")
        blocker = tmp_path / "file"
        blocker.write_text("")
        with pytest.raises(NotADirectoryError):
            outputs.reserve(blocker / "y.vtk")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "x.png"]


def test_discard_all_cancels_open_sets(tmp_path):
    with atomic.OutputSet() as outputs:
        outputs.reserve(tmp_path / "a.txt")
        assert atomic.discard_all() >= 1
        with pytest.raises(KeyboardInterrupt):
            outputs.commit()
    assert list(tmp_path.iterdir()) == []


def test_json_is_strict():
    """`--json` printed a bare NaN, which strict parsers reject."""
    text = atomic.json_text({"E1": {"max": float("nan"), "min": -float("inf")}, "x": np.float32(2), "v": np.array([1.0, np.nan])})

    def refuse(name):
        raise ValueError(name)

    data = json.loads(text, parse_constant=refuse)
    assert data == {"E1": {"max": None, "min": None}, "x": 2.0, "v": [1.0, None]}
