"""Figures of a `Track` (`jaxstrain.track`): strain-time curves and a strip of per-frame maps."""

from __future__ import annotations

import numpy as np

from .base import DIVERGING, colorbar, field_norm, plot_polys_3d, plt

NAMES = {
    "E1": "mean E1",
    "E2": "mean E2",
    "E_ll": "mean E_ll (longitudinal)",
    "E_cc": "mean E_cc (circumferential)",
    "E_lc": "mean E_lc (shear)",
}


def track_curves_figure(track, *, axis=None, labels=None, region_names=None, time_label: str = "frame",
                        title: str | None = None):
    """Strain-time curves of a `Track`: area-weighted means per frame.

    **Arguments:**

    - `track`: a `Track`.
    - `axis` (3,): adds the longitudinal and circumferential Green strains (`E_ll`, `E_cc`).
    - `labels`: per-face or per-vertex regions (`Track.curves`): a panel of regional curves of
      `E_ll` (with `axis`) or `E1`, one line per region.
    - `region_names`: a name per region for the legend (default `region 0`, ...).
    - `time_label`: the x axis's label (the unit of `track.times`).

    **Returns:** the matplotlib figure: the Green strain means (the peak of the main curve and its
    time marked: the most negative `E_ll` with `axis`, else the largest `E1`), the area ratio J, and the regions; the reference frame is the dotted line.
    """
    curves = {k: np.asarray(v) for k, v in track.curves(axis=axis, labels=labels).items()}
    t = np.asarray(track.times)
    panels = 2 + (labels is not None)
    fig, axes = plt.subplots(1, panels, figsize=(4.6 * panels, 4.4), squeeze=False)
    axes = axes[0]
    names = ["E1", "E2"] + (["E_ll", "E_cc"] if axis is not None else [])
    for name in names:
        axes[0].plot(t, curves[name], marker="o", ms=3, label=NAMES[name])
    main = "E_ll" if axis is not None else "E1"
    kind = "min" if axis is not None else "max"
    value, when = track.peak(curves[main], kind=kind)
    t_peak = float(when) + t[track.reference]
    axes[0].plot([t_peak], [float(value)], "k*", ms=10,
                 label=f"peak {main} {float(value):.3f}, {float(when):g} ({time_label}) after reference")
    _decorate(axes[0], t, track, time_label, "Green strain (dimensionless)")
    # below the panel: inside, it covers a contracting heart's dip whatever corner it takes
    axes[0].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2)
    axes[1].plot(t, curves["J"], marker="o", ms=3, color="C4")
    _decorate(axes[1], t, track, time_label, "mean area ratio J (dimensionless)", level=1.0)
    if labels is not None:
        regional = curves[f"{main}_regions"]
        for j in range(regional.shape[1]):
            name = region_names[j] if region_names is not None else f"region {j}"
            axes[2].plot(t, regional[:, j], marker=".", ms=3, label=name)
        _decorate(axes[2], t, track, time_label, f"regional mean {main} (Green)")
        axes[2].legend(fontsize=6, ncol=2, loc="lower right")
    closure = "" if track.closure is None else f"; cycle closure {track.closure:.2f} (median, surface units)"
    fig.suptitle(title or f"{track.n_frames} frames, method {track.method}{closure}", fontsize=9)
    fig.tight_layout()
    return fig


def _decorate(ax, t, track, time_label, ylabel, level=0.0):
    ax.axhline(level, color="0.6", lw=0.6)  # the reference frame's value
    ax.axvline(t[track.reference], color="0.4", lw=0.8, ls=":")
    ax.set_xlabel(time_label, fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


def track_strip_figure(track, *, field: str = "E1", axis=None, frames=None, count: int = 8,
                       view=(20, -60), time_label: str = "frame", percentile: float = 95.0):
    """Small multiples: the tracked reference mesh at several frames, coloured by per-face strain.

    **Arguments:**

    - `track`: a `Track`.
    - `field`: `"E1"`, `"E2"`, `"J"`, or with `axis` `"E_ll"`, `"E_cc"`, `"E_lc"`.
    - `frames`: the frame indices to draw (default `count` spread evenly over the sequence).
    - `view`: `(elevation, azimuth)` of every panel; `percentile`: the colour range (shared by
      all panels, centred at 0 for strains, at 1 for J).

    **Returns:** the matplotlib figure, one panel per frame (each frame's own shape: the tracked
    positions of the reference's vertices) and one colour bar.
    """
    if frames is None:
        frames = np.unique(np.linspace(0, track.n_frames - 1, min(count, track.n_frames)).round().astype(int))
    frames = [int(k) for k in frames]
    if field in ("E_ll", "E_cc", "E_lc"):
        if axis is None:
            raise ValueError(f"field {field!r} needs axis")
        values = np.asarray(getattr(track.axis_strain(axis), field))
    else:
        values = np.asarray(getattr(track.strain, field))
    shown = values[frames]
    if field == "J":
        norm = field_norm(shown - 1.0, kind="diverging", percentile=percentile)
        norm.vmin, norm.vmax = norm.vmin + 1.0, norm.vmax + 1.0
    else:
        norm = field_norm(shown, kind="diverging", percentile=percentile)
    cols = min(4, len(frames))
    rows = -(-len(frames) // cols)
    fig = plt.figure(figsize=(2.4 * cols + 1.2, 2.6 * rows))
    fig.subplots_adjust(left=0.0, right=0.86, bottom=0.0, top=0.9, wspace=0.0, hspace=0.05)
    F = track.reference_F
    mappable = None
    for i, k in enumerate(frames):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        polys = track.vertex_xyz[k][F]
        mappable = plot_polys_3d(ax, polys, np.nan_to_num(values[k]), norm, DIVERGING, edges=False, view=view)
        ax.set_title(f"{time_label} {track.times[k]:g}" + (" (reference)" if k == track.reference else ""), fontsize=8)
    label = f"{field} (Green strain, dimensionless)" if field != "J" else "area ratio J (dimensionless)"
    colorbar(fig, mappable, fig.axes, label, values=shown, percentile=percentile)
    fig.suptitle(f"per-face {field} on the tracked reference mesh, relative to the reference frame", fontsize=9)
    return fig
