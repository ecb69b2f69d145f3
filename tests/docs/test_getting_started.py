"""The getting-started page runs as written: its Python blocks, in order, in one interpreter."""

import os
import re
import subprocess
import sys
from pathlib import Path

import meshio
import numpy as np

REPO = Path(__file__).resolve().parents[2]
PAGE = REPO / "docs" / "getting-started.md"


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, re.S | re.M)


def test_the_page_has_the_tutorial_steps():
    code = "\n".join(_python_blocks(PAGE.read_text()))
    for call in ("js.read_mesh(", "js.MeshSurface(", "js.relax(", "js.transfer_correspondence(",
                 "js.write_mesh(", "mesh_strain_figure("):
        assert call in code, call
    assert "..." not in code  # no placeholders
    assert "trimesh" not in code  # the public API only


def test_the_page_runs(tmp_path):
    blocks = _python_blocks(PAGE.read_text())
    script = tmp_path / "page.py"
    script.write_text("\n\n".join(blocks))
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(REPO))
    proc = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    m = meshio.read(tmp_path / "lv_strain.vtk")
    assert m.points.shape == (1572, 3) and len(m.cells[0].data) == 3072
    for key in ("E1_before", "E1_after", "J_after", "energy_after"):
        assert np.isfinite(m.cell_data[key][0]).all(), key
    assert not np.array_equal(m.cell_data["E1_before"][0], m.cell_data["E1_after"][0])
    assert (tmp_path / "lv_strain.png").read_bytes()[:4] == b"\x89PNG"
    assert "sphere" in proc.stdout
