"""Figures on the sphere domain: Mollweide maps of a field on the cubed sphere (every cell filled,
caps of closed holes grey and hatched) and the before/after figure of a relaxation on the sphere."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from .base import (
    CAP_COLOR,
    CAP_HATCH,
    CAP_LABEL,
    DIVERGING,
    LABELS,
    SEQUENTIAL,
    colorbar,
    field_norm,
    plot_polys_3d,
)


def plot_sphere_domain(ax, p, values, norm, cmap, *, triangles, caps=None, n_lat: int = 90):
    """Per-point `values` (N,) at unit vectors `p` (N, 3) on a Mollweide map of the sphere domain
    (longitude `atan2(y, x)`, latitude `asin(z)`); `ax` needs `projection="mollweide"`.

    The values are interpolated linearly on `triangles` (M, 3) of the points onto a
    longitude/latitude grid of `n_lat` x `2 n_lat` cells, so every cell is filled (across the
    antimeridian and at the poles). `caps` (K, 3, 3): spherical triangles (e.g. the cap faces of
    a capped mesh) drawn grey and hatched over their values. Returns the `QuadMesh`.
    """
    from .._util.sphere_map import inside_any, lonlat_grid, resample

    lon, lat, centres = lonlat_grid(n_lat)
    grid = resample(values, p, triangles, centres)
    m = ax.pcolormesh(lon, lat, grid, norm=norm, cmap=cmap, shading="flat", rasterized=True)
    if caps is not None and len(caps):
        on_cap = inside_any(centres, caps)
        cap = np.where(on_cap, 1.0, np.nan)
        ax.pcolormesh(lon, lat, cap, cmap=_grey(), vmin=0, vmax=1, shading="flat", rasterized=True)
        ax.contourf(
            0.5 * (lon[:-1, :-1] + lon[1:, 1:]), 0.5 * (lat[:-1, :-1] + lat[1:, 1:]),
            on_cap.astype(float), levels=[0.5, 1.5], colors="none", hatches=[CAP_HATCH],
        )
    ax.set_xticklabels([])
    ax.set_yticks(np.radians([-60, -30, 0, 30, 60]))
    ax.tick_params(axis="y", labelsize=7)
    ax.grid(True, lw=0.3, color="0.4", alpha=0.6)
    return m


def _grey():
    from matplotlib.colors import ListedColormap

    return ListedColormap([CAP_COLOR])


def cap_legend(fig):
    """A legend entry for the grey, hatched caps, at the figure's bottom."""
    from matplotlib.patches import Patch

    patch = Patch(facecolor=CAP_COLOR, edgecolor="0.3", hatch=CAP_HATCH, label=CAP_LABEL)
    fig.legend(handles=[patch], loc="lower center", fontsize=8, frameon=False)


def sphere_relax_figure(
    st, triangles, points_before, points_after, fields_before, fields_after, *, title="", caps=None
):
    """Strain before and after a relaxation on the sphere: the deformed surface coloured by the
    energy (3D), and energy, E1, E2 on a Mollweide map of the sphere domain (reference parameters).

    **Arguments:** `st` (N, 3) grid points, `triangles` (M, 3) a triangulation of them,
    `points_before`/`points_after` (N, 3) the deformed points, `fields_*` dicts of per-point
    `"E1"`, `"E2"`, `"energy"` (N,). E1 and E2 share one colour range. `caps` (K, 3, 3): the
    reference's cap faces on the sphere domain (capped holes), drawn grey and hatched on the
    maps and grey on the surfaces (their strain is not the tissue's), with a legend entry.
    **Returns:** the `Figure`.
    """
    fig = plt.figure(figsize=(16, 6.8))
    tri = np.asarray(triangles)
    st = np.asarray(st, float)
    grey_tri, tissue = None, np.ones(len(st), bool)
    if caps is not None and len(caps):
        from .._util.sphere_map import inside_any

        centroid = st[tri].mean(axis=1)
        grey_tri = inside_any(centroid / np.linalg.norm(centroid, axis=1, keepdims=True), caps)
        tissue = ~inside_any(st, caps)  # the colour ranges are the tissue's, off the caps

    def off_caps(*keys):
        return [np.asarray(f[k])[tissue] for f in (fields_before, fields_after) for k in keys]

    norms = {
        "energy": field_norm(*off_caps("energy"), kind="sequential"),
        "E1": field_norm(*off_caps("E1", "E2"), kind="diverging"),
    }
    norms["E2"] = norms["E1"]
    cmaps = {"energy": SEQUENTIAL, "E1": DIVERGING, "E2": DIVERGING}
    rows = [("before", points_before, fields_before), ("after", points_after, fields_after)]
    for r, (name, pts, fields) in enumerate(rows):
        ax = fig.add_subplot(2, 4, 4 * r + 1, projection="3d")
        energy = np.asarray(fields["energy"], float)
        m = plot_polys_3d(
            ax, np.asarray(pts, float)[tri], energy[tri].mean(axis=1), norms["energy"],
            cmaps["energy"], edges=False, grey=grey_tri,
        )
        ax.set_title(f"{name}: deformed surface", fontsize=9)
        colorbar(fig, m, ax, LABELS["energy"])
        for c, key in enumerate(["energy", "E1", "E2"]):
            ax = fig.add_subplot(2, 4, 4 * r + 2 + c, projection="mollweide")
            m = plot_sphere_domain(ax, st, fields[key], norms[key], cmaps[key], triangles=tri, caps=caps)
            ax.set_title(f"{name}: {key} on the sphere domain", fontsize=9, pad=14)
            colorbar(fig, m, ax, LABELS[key])
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.04 if grey_tri is not None else 0, 1, 1))
    if grey_tri is not None:
        cap_legend(fig)
    return fig
