"""Figures: strain fields on the 3D surface and on the parameter domain (matplotlib, Agg).

Conventions in every figure: principal Green strains `E1 >= E2` are
dimensionless and drawn with a diverging colormap centred at 0 (red =
stretch, blue = compression); the strain energy `E1^2 + E2^2` with a
sequential one starting at 0. The 3D view shows the *deformed* surface at the
corresponding points, so the drawn grid is the correspondence itself.
"""

from __future__ import annotations

import numpy as np

from ._figures.base import (
    CAP_COLOR,
    CAP_HATCH,
    CAP_LABEL,
    DIVERGING,
    LABELS,
    SEQUENTIAL,
    colorbar,
    field_norm,
    figure_fingerprint,
    plot_polys_3d,
    plt,
    read_fingerprint,
    save_figure,
)
from ._figures.sequence import track_curves_figure, track_strip_figure
from ._figures.sphere import cap_legend, plot_sphere_domain, sphere_relax_figure

__all__ = [
    "CAP_COLOR",
    "CAP_HATCH",
    "CAP_LABEL",
    "DIVERGING",
    "LABELS",
    "SEQUENTIAL",
    "cap_legend",
    "colorbar",
    "field_norm",
    "figure_fingerprint",
    "grid_cell_values",
    "grid_quads",
    "mesh_strain_figure",
    "plot_domain",
    "plot_polys_3d",
    "plot_sphere_domain",
    "read_fingerprint",
    "relax_figure",
    "save_figure",
    "sphere_relax_figure",
    "surface_strain_figure",
    "track_curves_figure",
    "track_strip_figure",
]


def grid_quads(points, periodic_s: bool) -> np.ndarray:
    """Quads (#quads, 4, 3) of a grid of points (ns, nt, 3); the seam is closed if periodic."""
    P = np.asarray(points, float)
    if periodic_s:
        P = np.concatenate([P, P[:1]], axis=0)
    a, b = P[:-1, :-1], P[1:, :-1]
    c, d = P[1:, 1:], P[:-1, 1:]
    return np.stack([a, b, c, d], axis=2).reshape(-1, 4, 3)


def grid_cell_values(values, periodic_s: bool) -> np.ndarray:
    """Per-cell means (#quads,) of per-node values (ns, nt), matching `grid_quads`."""
    v = np.asarray(values, float)
    if periodic_s:
        v = np.concatenate([v, v[:1]], axis=0)
    return (0.25 * (v[:-1, :-1] + v[1:, :-1] + v[1:, 1:] + v[:-1, 1:])).reshape(-1)


def plot_domain(ax, st, values, norm, cmap, *, phi=None, periodic_s: bool = False):
    """Per-node `values` (ns, nt) on the parameter domain, optionally with the map `phi` as a grid.

    `st` (ns, nt, 2) are the grid parameters; `phi` (ns, nt, 2) the
    corresponding deformed parameters, drawn as grid lines (the paper's
    lower-half panels).
    """
    st = np.asarray(st, float)
    v = np.asarray(values, float)
    if periodic_s:  # close the seam: the column s = 1 repeats s = 0
        st = np.concatenate([st, st[:1] + np.array([1.0, 0.0])], axis=0)
        v = np.concatenate([v, v[:1]], axis=0)
    mesh = ax.pcolormesh(st[..., 0], st[..., 1], v, norm=norm, cmap=cmap, shading="gouraud")
    if phi is not None:
        p = np.array(phi, float)
        if periodic_s:  # unwrap s relative to the grid, then close the seam
            base = st[:-1, :, 0]
            p[..., 0] = base + (p[..., 0] - base + 0.5) % 1.0 - 0.5
            p = np.concatenate([p, p[:1] + np.array([1.0, 0.0])], axis=0)
        kw = dict(color="k", lw=0.3, alpha=0.6)
        for i in range(p.shape[0]):
            ax.plot(p[i, :, 0], p[i, :, 1], **kw)
        for j in range(p.shape[1]):
            ax.plot(p[:, j, 0], p[:, j, 1], **kw)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")
    ax.set_xlabel("s")
    ax.set_ylabel("t")
    return mesh


def relax_figure(
    st,
    points_before,
    points_after,
    fields_before: dict,
    fields_after: dict,
    *,
    phi_before=None,
    phi_after=None,
    periodic_s: bool = False,
    title: str = "",
    pins=None,
    pin_points=None,
    compare: dict | None = None,
):
    """Strain before and after relaxation: 3D energy, and E1, E2 on the parameter domain.

    **Arguments:**

    - `st` (ns, nt, 2): reference grid parameters.
    - `points_before`, `points_after` (ns, nt, 3): corresponding deformed points.
    - `fields_before`, `fields_after`: dicts with per-node `"E1"`, `"E2"`,
      `"energy"` (ns, nt).
    - `phi_before`, `phi_after` (ns, nt, 2): correspondence in the parameter
      domain, drawn as grid lines over the energy map.
    - `pins` (k, 2): pinned parameter points, marked (black crosses) on the "after" panels and
      the difference row; `pin_points` (k, 3) the same points on the deformed surface.
    - `compare`: a third row, "after minus another relaxation", e.g. without the pins: a dict
      with `"fields"` (per-node `"E1"`, `"E2"`, `"energy"`), `"phi"` (ns, nt, 2) and `"label"`
      (what it is, e.g. `"without the pinned ring"`): the parameter motion |Δφ| and ΔE,
      Δenergy on (s, t).

    E1 and E2 share one colour range (symmetric about 0), before and after.

    **Returns:** the matplotlib `Figure` (2 rows: before, after; 3 with `compare`).
    """
    n_rows = 2 if compare is None else 3
    fig = plt.figure(figsize=(15, 3.6 * n_rows))
    norms = {
        "energy": field_norm(fields_before["energy"], fields_after["energy"], kind="sequential"),
        "E1": field_norm(
            *(f[k] for f in (fields_before, fields_after) for k in ("E1", "E2")), kind="diverging"
        ),
    }
    norms["E2"] = norms["E1"]  # one range for E1 and E2: the same value is the same colour
    cmaps = {"energy": SEQUENTIAL, "E1": DIVERGING, "E2": DIVERGING}
    rows = [
        ("before", points_before, fields_before, phi_before),
        ("after", points_after, fields_after, phi_after),
    ]
    for r, (name, pts, fields, phi) in enumerate(rows):
        ax = fig.add_subplot(n_rows, 4, 4 * r + 1, projection="3d")
        m = plot_polys_3d(
            ax,
            grid_quads(pts, periodic_s),
            grid_cell_values(fields["energy"], periodic_s),
            norms["energy"],
            cmaps["energy"],
        )
        if pin_points is not None and name == "after":
            q = np.asarray(pin_points, float).reshape(-1, 3)
            ax.plot(q[:, 0], q[:, 1], q[:, 2], "kx", ms=4, mew=1.0, label="pinned", zorder=10)
        ax.set_title(f"{name}: deformed surface", fontsize=9)
        colorbar(fig, m, ax, LABELS["energy"])
        for c, key in enumerate(["energy", "E1", "E2"]):
            ax = fig.add_subplot(n_rows, 4, 4 * r + 2 + c)
            m = plot_domain(
                ax,
                st,
                fields[key],
                norms[key],
                cmaps[key],
                phi=phi if key == "energy" else None,
                periodic_s=periodic_s,
            )
            sub = " and map φ" if key == "energy" and phi is not None else ""
            ax.set_title(f"{name}: {key}{sub} on (s, t)", fontsize=9)
            colorbar(fig, m, ax, LABELS[key])
            if name == "after":
                _mark_pins(ax, pins)
    if compare is not None:
        _difference_row(fig, st, phi_after, fields_after, compare, periodic_s, pins)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig


def _mark_pins(ax, pins):
    if pins is not None:
        q = np.asarray(pins, float).reshape(-1, 2)
        ax.plot(q[:, 0], q[:, 1], "kx", ms=4, mew=1.0, label="pinned", clip_on=False)


def _difference_row(fig, st, phi, fields, compare, periodic_s, pins):
    """Row 3 of `relax_figure`: this relaxation minus `compare`'s, on (s, t)."""
    label = compare.get("label", "the other relaxation")
    d = np.asarray(phi, float) - np.asarray(compare["phi"], float)
    if periodic_s:
        d[..., 0] = (d[..., 0] + 0.5) % 1.0 - 0.5
    motion = np.linalg.norm(d, axis=-1)
    ax = fig.add_subplot(3, 4, 9)
    m = plot_domain(ax, st, motion, field_norm(motion, kind="sequential"), SEQUENTIAL, periodic_s=periodic_s)
    ax.set_title(f"|Δφ|: after minus {label}", fontsize=9)
    colorbar(fig, m, ax, "parameter motion |Δφ| (units of s, t)")
    _mark_pins(ax, pins)
    delta = {k: np.asarray(fields[k], float) - np.asarray(compare["fields"][k], float) for k in LABELS if k in fields}
    norms = {"energy": field_norm(delta["energy"], kind="diverging")}
    norms["E1"] = norms["E2"] = field_norm(delta["E1"], delta["E2"], kind="diverging")
    for c, key in enumerate(["energy", "E1", "E2"]):
        ax = fig.add_subplot(3, 4, 10 + c)
        m = plot_domain(ax, st, delta[key], norms[key], DIVERGING, periodic_s=periodic_s)
        ax.set_title(f"Δ{key}: after minus {label}", fontsize=9)
        colorbar(fig, m, ax, f"Δ{key} (dimensionless)")
        _mark_pins(ax, pins)


def surface_strain_figure(
    st, points, fields: dict, *, periodic_s: bool = False, title: str = "", view=(35, -60)
):
    """E1 and E2 on a 3D grid surface (top) and on the parameter domain (bottom)."""
    fig = plt.figure(figsize=(10, 8))
    for c, key in enumerate(["E1", "E2"]):
        norm = field_norm(fields["E1"], fields["E2"], kind="diverging")
        ax = fig.add_subplot(2, 2, 1 + c, projection="3d")
        m = plot_polys_3d(
            ax,
            grid_quads(points, periodic_s),
            grid_cell_values(fields[key], periodic_s),
            norm,
            DIVERGING,
            edges=False,
            view=view,
        )
        ax.set_title(f"{key} on the deformed surface", fontsize=9)
        colorbar(fig, m, ax, LABELS[key])
        ax = fig.add_subplot(2, 2, 3 + c)
        m = plot_domain(ax, st, fields[key], norm, DIVERGING, periodic_s=periodic_s)
        ax.set_title(f"{key} on the parameter domain", fontsize=9)
        colorbar(fig, m, ax, LABELS[key])
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig


def mesh_strain_figure(
    V,
    F,
    fields: dict,
    *,
    uv=None,
    title: str = "",
    view=(15, -60),
    surface: str = "deformed",
    percentile: float = 99.0,
    landmarks: dict | None = None,
    axis_labels: tuple[str, str] = ("s", "t"),
):
    """Per-face E1, E2 on a triangle mesh (top) and, given `uv`, on the parameter domain (bottom).

    E1 and E2 share one symmetric colour range, the `percentile` of |E| over both (a few
    extreme faces do not wash out the rest); when values lie outside it the colour bars get
    extend arrows and their labels name the percentile and the largest |E|.

    `V` (#V, 3) are the vertices drawn (named by `surface`), `F` (#F, 3)
    the triangles, `fields` per-face `"E1"`, `"E2"` (#F,). `uv` (#V, 2) are
    parameter coordinates; triangles crossing a periodic seam (an `s` span over 1/2) are drawn
    unwrapped on both sides of it, so no cell is left blank. `landmarks` {name: vertex index}
    are marked and named on every panel (e.g. the apex); `axis_labels` name what `s` and `t` are
    (e.g. anatomically).
    """
    V = np.asarray(V, float)
    F = np.asarray(F)
    rows = 2 if uv is not None else 1
    fig = plt.figure(figsize=(10, 4.6 * rows))
    norm = field_norm(fields["E1"], fields["E2"], kind="diverging", percentile=percentile)
    both = np.concatenate([np.ravel(fields["E1"]), np.ravel(fields["E2"])])
    clip = dict(values=both, percentile=percentile)  # both bars say the shared range's clipping
    for c, key in enumerate(["E1", "E2"]):
        ax = fig.add_subplot(rows, 2, 1 + c, projection="3d")
        m = plot_polys_3d(ax, V[F], fields[key], norm, DIVERGING, edges=False, view=view)
        ax.set_title(f"{key} per face ({surface} mesh)", fontsize=9)
        colorbar(fig, m, ax, LABELS[key], **clip)
        for name, k in (landmarks or {}).items():
            ax.scatter(*V[k], c="k", s=14, depthshade=False, zorder=10)
            ax.text(*V[k], f"  {name}", fontsize=8, zorder=10)
        if uv is not None:
            uv = np.asarray(uv, float)
            tri, values = _unwrapped_triangles(uv[F], np.asarray(fields[key]))
            ax = fig.add_subplot(rows, 2, 3 + c)
            m = ax.tripcolor(
                tri[..., 0].ravel(),
                tri[..., 1].ravel(),
                np.arange(3 * len(tri)).reshape(-1, 3),
                facecolors=values,
                norm=norm,
                cmap=DIVERGING,
            )
            for name, k in (landmarks or {}).items():
                ax.plot(*uv[k], "ko", ms=4)
                ax.annotate(name, uv[k], xytext=(4, 4), textcoords="offset points", fontsize=8)
            ax.set_xlim(0, 1)
            ax.set_ylim(0, 1)
            ax.set_aspect("equal")
            ax.set_xlabel(axis_labels[0], fontsize=8)
            ax.set_ylabel(axis_labels[1], fontsize=8)
            ax.set_title(f"{key} on the parameter domain", fontsize=9)
            colorbar(fig, m, ax, LABELS[key], **clip)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig


def _unwrapped_triangles(tri, values):
    """Triangles (#F, 3, 2) of a parameter domain and their values, those crossing the periodic
    seam (`s` span over 1/2) unwrapped and drawn twice, at `s` and `s - 1`."""
    s = tri[..., 0]
    cross = np.ptp(s, axis=1) > 0.5
    if not cross.any():
        return tri, values
    wrapped = tri[cross].copy()
    wrapped[..., 0] = np.where(wrapped[..., 0] < 0.5, wrapped[..., 0] + 1.0, wrapped[..., 0])
    shifted = wrapped - np.array([1.0, 0.0])
    keep = ~cross
    out = np.concatenate([tri[keep], wrapped, shifted])
    return out, np.concatenate([values[keep], values[cross], values[cross]])

