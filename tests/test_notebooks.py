"""Execute the notebooks (stored without outputs) with nbclient on this interpreter's kernel."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

import jaxstrain

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
NEEDS = {"02_relaxation_figs_8_to_10.ipynb": "relax", "05_closed_surfaces.ipynb": "relax"}
OWN = sorted(p.name for p in NOTEBOOKS.glob("*.ipynb") if "similarity" not in p.name)


def test_there_are_at_least_three_notebooks():
    assert len(OWN) >= 3, OWN


@pytest.mark.parametrize("name", OWN)
def test_stored_without_outputs(name):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{name} has outputs"


@pytest.mark.parametrize("name", OWN)
def test_notebook_runs(name, tmp_path, monkeypatch):
    need = NEEDS.get(name)
    if need and not hasattr(jaxstrain, need):
        pytest.skip(f"needs jaxstrain.{need}")
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    # the kernel must be this interpreter (the venv with jaxstrain installed):
    # jupyter_client replaces a kernelspec argv of "python" with sys.executable;
    # putting its folder first on PATH covers kernelspecs that name python3.
    monkeypatch.setenv("PATH", str(Path(sys.executable).parent) + os.pathsep + os.environ["PATH"])
    monkeypatch.setenv("MPLBACKEND", "Agg")
    client = nbclient.NotebookClient(
        nb,
        kernel_name="python3",
        timeout=180,
        resources={"metadata": {"path": str(tmp_path)}},
    )
    client.execute()
    errors = [
        out
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.outputs
        if out.output_type == "error"
    ]
    assert not errors
