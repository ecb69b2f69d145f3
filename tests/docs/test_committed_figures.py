"""Committed figures under docs/ that `jaxstrain demo` writes match what it writes now.

Compared by fingerprint (`plot.figure_fingerprint`, stored in each PNG by `save_figure`): the
figure's texts and summaries of the arrays drawn, not pixels (robust to matplotlib versions).
Regenerate with `python -m jaxstrain demo --parts heart --out /tmp/d --overwrite` and copy.
"""

from pathlib import Path

import numpy as np
import pytest

from jaxstrain._cli._demo import FIGURES, RUNNERS
from jaxstrain.plot import read_fingerprint

DOCS = Path(__file__).resolve().parents[2] / "docs"
COMMITTED = [key for key, name in FIGURES.items() if (DOCS / name).exists()]
CHEAP = {"heart"}  # seconds; the relaxation parts take longer


def test_the_heart_figure_is_committed():
    assert "heart" in COMMITTED


@pytest.mark.parametrize(
    "key", [k if k in CHEAP else pytest.param(k, marks=pytest.mark.slow) for k in COMMITTED]
)
def test_committed_figure_matches_the_demo(key, tmp_path):
    committed = read_fingerprint(DOCS / FIGURES[key])
    assert committed is not None, f"docs/{FIGURES[key]} was not written by the demo's save_figure"
    RUNNERS[key](tmp_path, False, False)
    fresh = read_fingerprint(tmp_path / FIGURES[key])
    assert committed["texts"] == fresh["texts"], f"docs/{FIGURES[key]}: titles or labels differ"
    assert committed["arrays"].keys() == fresh["arrays"].keys()
    for name, want in fresh["arrays"].items():
        got = committed["arrays"][name]
        assert got["shape"] == want["shape"], name
        np.testing.assert_allclose(got["summary"], want["summary"], rtol=1e-4, atol=1e-6, err_msg=name)
