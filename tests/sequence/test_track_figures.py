"""The figures of a `Track`: strain-time curves (with regions) and the strip of per-frame maps."""

import numpy as np
import pytest

import jaxstrain
from jaxstrain import plot
from tests.sphere_fixtures import icosphere


@pytest.fixture(scope="module")
def track():
    V, F = icosphere(1)
    return jaxstrain.track([(s * V, F) for s in (1.0, 1.2, 0.9)], periodic=True)


def test_curves_figure_draws_each_curve_and_region(track, tmp_path):
    V = track.reference_V
    fig = plot.track_curves_figure(track, axis=[0, 0, 1], labels=(V[:, 2] > 0).astype(int), region_names=["a", "b"])
    axes = fig.axes
    assert len(axes) == 3
    lines = {ln.get_label(): ln for ln in axes[0].lines}
    np.testing.assert_allclose(lines["mean E1"].get_ydata(), np.asarray(track.curves()["E1"]), atol=1e-6)
    assert any(label.startswith("peak E_ll") for label in lines)
    assert [ln.get_label() for ln in axes[2].lines if not ln.get_label().startswith("_")] == ["a", "b"]
    plot.save_figure(fig, tmp_path / "curves.png")
    assert (tmp_path / "curves.png").stat().st_size > 1000


def test_strip_figure_one_panel_per_frame(track, tmp_path):
    fig = plot.track_strip_figure(track, field="E1")
    assert sum(ax.name == "3d" for ax in fig.axes) == track.n_frames
    assert "(reference)" in fig.axes[0].get_title()
    with pytest.raises(ValueError, match="needs axis"):
        plot.track_strip_figure(track, field="E_ll")
    plot.save_figure(fig, tmp_path / "strip.png")
