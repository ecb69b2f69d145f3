"""Figures (`jaxstrain.plot`): what a reader sees is right — every cell of a map filled, E1 and E2
on one colour range, clipped ranges said, caps and pins marked."""

from __future__ import annotations

import numpy as np
import pytest

from jaxstrain import plot
from jaxstrain._figures.base import _ordinal
from jaxstrain._surfaces._cubed_sphere import cubed_sphere
from jaxstrain._util.sphere_map import inside_any, locate, lonlat_grid, resample


def _sphere_triangulation(n: int):
    cs = cubed_sphere(n)
    q = cs.dual_quads
    return cs.points, np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]], cs.dual_triangles])


@pytest.mark.parametrize("n", [4, 12])
def test_resampling_fills_every_cell_poles_and_antimeridian(n):
    """Every longitude/latitude cell lies in a face of the closed triangulation (the poles and the
    antimeridian included) and a linear field is interpolated to within the chord's sagitta."""
    points, tri = _sphere_triangulation(n)
    _, _, p = lonlat_grid(60)
    face, w = locate(p, points[tri])
    assert np.all(face >= 0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    for axis in range(3):
        got = resample(points[:, axis], points, tri, p)
        assert np.abs(got - p[..., axis]).max() < 4.0 / n**2


def _sphere_figure(**kwargs):
    points, tri = _sphere_triangulation(6)
    z = points[:, 2]
    before = {"E1": 0.7 * z, "E2": 0.2 * z - 0.05, "energy": 0.25 * (1 + z) ** 2}
    after = {"E1": np.full_like(z, 0.22), "E2": np.full_like(z, 0.22), "energy": np.full_like(z, 0.1)}
    fig = plot.sphere_relax_figure(points, tri, 1.2 * points, 1.2 * points, before, after, **kwargs)
    maps = [ax for ax in fig.axes if ax.name == "mollweide"]
    return fig, maps


def test_sphere_maps_are_filled_and_share_one_strain_range():
    import matplotlib.pyplot as plt

    fig, maps = _sphere_figure()
    try:
        assert len(maps) == 6
        clims = {}
        for ax in maps:
            mesh = ax.collections[0]
            values = np.ma.asarray(mesh.get_array())
            assert values.size == 90 * 180 and not np.ma.is_masked(values)
            assert np.all(np.isfinite(values.data))
            assert np.all(np.isfinite(mesh.get_facecolors()))
            clims[ax.get_title()] = mesh.get_clim()
        e1 = {v for k, v in clims.items() if ": E1 " in k}
        e2 = {v for k, v in clims.items() if ": E2 " in k}
        assert e1 == e2 and len(e1) == 1
        lo, hi = e1.pop()
        assert lo == -hi and hi == pytest.approx(0.7, rel=0.05)
        # latitude labels stay clear of the titles: none at +-75 degrees
        for ax in maps:
            assert np.degrees(ax.get_yticks()).max() <= 60 + 1e-9
    finally:
        plt.close(fig)


def test_relax_figure_shares_one_strain_range():
    import matplotlib.pyplot as plt

    s, t = np.meshgrid(np.linspace(0, 1, 6), np.linspace(0, 1, 5), indexing="ij")
    st = np.stack([s, t], -1)
    pts = np.concatenate([st, np.zeros_like(s)[..., None]], -1)
    before = {"E1": 1.6 * s, "E2": -0.4 * t, "energy": s**2}
    after = {"E1": 0.2 * s, "E2": -0.1 * t, "energy": 0.1 * s}
    fig = plot.relax_figure(st, pts, pts, before, after)
    try:
        clims = {
            ax.get_title(): ax.collections[0].get_clim()
            for ax in fig.axes
            if ax.name == "rectilinear" and ax.collections and ("E1" in ax.get_title() or "E2" in ax.get_title())
        }
        assert len(clims) == 4 and len(set(clims.values())) == 1
    finally:
        plt.close(fig)


def _colorbars(fig):
    return [ax._colorbar for ax in fig.axes if getattr(ax, "_colorbar", None) is not None]


def _mesh_figure(E1, E2, **kwargs):
    V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    F = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    return plot.mesh_strain_figure(V, F, {"E1": E1, "E2": E2}, **kwargs)


def test_clipped_colour_range_is_said_on_the_bar():
    """`strain --figure`: a range clipped at a percentile gets extend arrows and names it."""
    import matplotlib.pyplot as plt

    E1 = np.array([0.1, 0.2, 0.3, 0.1, 0.2, 0.3, 0.2, 0.72])  # one extreme face
    E2 = -np.array([0.1, 0.2, 0.3, 0.1, 0.2, 0.3, 0.2, 0.1])
    fig = _mesh_figure(E1, E2, percentile=50.0)
    try:
        bars = _colorbars(fig)
        assert len(bars) == 2
        for cb in bars:
            assert cb.extend == "both"
            label = cb.ax.get_ylabel()
            assert "clipped at the 50th percentile of |E|" in label and "0.72" in label
            assert cb.vmax < 0.72
    finally:
        plt.close(fig)
    fig = _mesh_figure(E1, E2, percentile=100.0)  # the whole range: nothing to say
    try:
        for cb in _colorbars(fig):
            assert cb.extend == "neither" and "clipped" not in cb.ax.get_ylabel()
            assert cb.vmax == pytest.approx(0.72)
    finally:
        plt.close(fig)
    assert _ordinal(99) == "99th" and _ordinal(98.5) == "98.5th"
    assert _ordinal(1) == "1st" and _ordinal(2) == "2nd" and _ordinal(12) == "12th"


def test_caps_are_drawn_grey_and_hatched_and_left_out_of_the_ranges():
    """Capped holes (relax --holes cap): the cap faces are grey on the surfaces, grey and hatched
    on the maps, named in a legend, and their (not tissue's) strain sets no colour range."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgba

    points, tri = _sphere_triangulation(6)
    z0, r0 = 0.8, 0.6  # a fan of 3 faces around the north pole, down to latitude asin(0.8)
    ring = [np.array([r0 * np.cos(a), r0 * np.sin(a), z0]) for a in (0.0, 2 * np.pi / 3, 4 * np.pi / 3)]
    pole = np.array([0.0, 0.0, 1.0])
    caps = np.array([[pole, ring[k], ring[(k + 1) % 3]] for k in range(3)])
    centroid = points[tri].mean(axis=1)
    n_cap_tri = int(inside_any(centroid / np.linalg.norm(centroid, axis=1, keepdims=True), caps).sum())
    assert 0 < n_cap_tri < len(tri)
    fig, maps = _sphere_figure(caps=caps)
    try:
        for ax in maps:
            hatched = [c for c in ax.collections if any(getattr(c, "hatches", None) or [c.get_hatch()])]
            assert hatched, ax.get_title()
            layer = ax.collections[1]  # the caps' cells, grey (NaN, transparent, elsewhere)
            drawn = np.isfinite(np.ma.filled(np.ma.asarray(layer.get_array(), float), np.nan))
            assert 0 < drawn.sum() < 0.2 * drawn.size
            assert np.allclose(layer.cmap(0.5), to_rgba(plot.CAP_COLOR))
        (legend,) = fig.legends
        assert [t.get_text() for t in legend.get_texts()] == [plot.CAP_LABEL]
        for ax in fig.axes:
            if ax.name != "3d":
                continue
            colours = ax.collections[0].get_facecolors()[:, :3]  # shaded, in drawing order
            assert np.count_nonzero(np.ptp(colours, axis=1) < 1e-6) == n_cap_tri
        # before: E1 = 0.7 z is largest on the north cap; off it z < 0.9 or so (the south pole
        # sets |E1| = 0.7 otherwise)
        lo, hi = next(ax.collections[0].get_clim() for ax in maps if "before: E1" in ax.get_title())
        assert hi == pytest.approx(0.7, rel=0.03)
        lo, hi = next(ax.collections[0].get_clim() for ax in maps if "energy" in ax.get_title())
        tissue = ~inside_any(points, caps)  # energy (1 + z)^2 / 4: largest on the north cap
        assert hi == pytest.approx((0.25 * (1 + points[tissue, 2]) ** 2).max()) and hi < 0.95
    finally:
        plt.close(fig)


def test_pinned_points_are_marked_and_the_difference_row_is_drawn():
    """fig10: the pins are marked on the "after" panels and a third row shows the pinned
    relaxation minus the one without pins (|Δφ|, Δenergy, ΔE1, ΔE2; ΔE1 and ΔE2 on one range)."""
    import matplotlib.pyplot as plt

    s, t = np.meshgrid(np.arange(8) / 8, np.linspace(0, 1, 5), indexing="ij")
    st = np.stack([s, t], -1)
    pts = np.stack([np.cos(2 * np.pi * s), np.sin(2 * np.pi * s), t], -1)
    after = {"E1": 0.2 + 0 * s, "E2": -0.1 + 0 * t, "energy": 0.05 + 0 * s}
    free = {"E1": 0.1 + 0 * s, "E2": -0.1 + 0.02 * t, "energy": 0.04 + 0 * s}
    phi_free = st + np.array([0.01, 0.0])
    pins = st[:, 2]
    fig = plot.relax_figure(
        st, pts, pts, after, after, phi_before=st, phi_after=st, periodic_s=True, pins=pins,
        pin_points=pts[:, 2], compare={"fields": free, "phi": phi_free, "label": "without the pins"},
    )
    try:
        panels = [ax for ax in fig.axes if ax.get_title()]
        assert len(panels) == 12
        marked = [ax.get_title() for ax in panels if any(line.get_label() == "pinned" for line in ax.lines)]
        assert all(t.startswith(("after", "|Δφ|", "Δ")) for t in marked) and len(marked) == 8
        diff = {ax.get_title().split(":")[0]: ax.collections[0] for ax in panels[8:]}
        assert set(diff) == {"|Δφ|", "Δenergy", "ΔE1", "ΔE2"}
        np.testing.assert_allclose(np.asarray(diff["|Δφ|"].get_array()).max(), 0.01, rtol=1e-6)
        np.testing.assert_allclose(np.asarray(diff["ΔE1"].get_array()), 0.1, rtol=1e-6)
        assert diff["ΔE1"].get_clim() == diff["ΔE2"].get_clim()
    finally:
        plt.close(fig)


def test_triangles_across_the_seam_are_drawn_on_both_sides():
    """The heart's parameter-domain panels: no blank column at the periodic seam."""
    from jaxstrain.plot import _unwrapped_triangles

    tri = np.array([[[0.95, 0.0], [0.05, 0.0], [0.95, 0.1]], [[0.2, 0.0], [0.3, 0.0], [0.2, 0.1]]])
    out, values = _unwrapped_triangles(tri, np.array([1.0, 2.0]))
    assert len(out) == 3 and list(values) == [2.0, 1.0, 1.0]
    np.testing.assert_allclose(out[1][:, 0], [0.95, 1.05, 0.95])
    np.testing.assert_allclose(out[2][:, 0], [-0.05, 0.05, -0.05])
