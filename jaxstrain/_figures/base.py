"""What every figure shares: the Agg backend, colour maps and labels, colour ranges and bars, the
3D view of coloured polygons, and saving (`jaxstrain.plot` re-exports the public names)."""

from __future__ import annotations

import os

import matplotlib

if os.environ.get("MPLBACKEND") is None:
    matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LightSource, Normalize, to_rgba  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

DIVERGING = "RdBu_r"
SEQUENTIAL = "viridis"
CAP_COLOR, CAP_HATCH = "0.78", "////"  # capped holes: grey, hatched on the maps
CAP_LABEL = "grey, hatched: caps (closed holes, not tissue)"

LABELS = {
    "E1": "E1 (Green strain, dimensionless)",
    "E2": "E2 (Green strain, dimensionless)",
    "energy": "strain energy E1² + E2² (dimensionless)",
    "J": "area ratio J = λ1 λ2 (dimensionless)",
}


def field_norm(*arrays, kind: str, percentile: float = 100.0) -> Normalize:
    """A colour normalisation shared by several arrays.

    `kind="diverging"`: symmetric about 0 (`[-m, m]`, `m` the largest
    magnitude, or its `percentile`); `kind="sequential"`: `[0, m]`. A field
    that is all zero gets a tiny range so the colour bar still draws.
    """
    finite = [np.asarray(a, float)[np.isfinite(a)] for a in arrays]
    values = np.concatenate([f.ravel() for f in finite]) if finite else np.zeros(1)
    m = float(np.percentile(np.abs(values), percentile)) if values.size else 0.0
    m = m if m > 0 else 1e-12
    if kind == "diverging":
        return Normalize(-m, m)
    if kind == "sequential":
        return Normalize(0.0, m)
    raise ValueError(f"kind must be 'diverging' or 'sequential', got {kind!r}")


def _set_equal_3d(ax, pts):
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) or 1.0
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


def plot_polys_3d(
    ax, polys, face_values, norm, cmap, *, edges: bool = True, view=(20, -60), grey=None
):
    """Draw polygons (#P, k, 3) coloured per face (`grey` (#P,) bool: those drawn in the caps'
    grey instead); returns a mappable for the colour bar."""
    polys = np.asarray(polys, float)
    cmap = plt.get_cmap(cmap)
    colors = cmap(norm(np.asarray(face_values, float)))
    if grey is not None:
        colors[np.asarray(grey, bool)] = to_rgba(CAP_COLOR)
    edge = np.broadcast_to(np.array([0.0, 0.0, 0.0, 0.3]), colors.shape) if edges else colors
    coll = Poly3DCollection(
        polys,
        facecolors=colors,
        edgecolors=edge,
        linewidths=0.25 if edges else 0.1,
        shade=True,
        lightsource=LightSource(azdeg=300, altdeg=35),
    )
    ax.add_collection3d(coll)
    _set_equal_3d(ax, polys.reshape(-1, 3))
    ax.view_init(*view)
    ax.set_axis_off()
    mappable = plt.cm.ScalarMappable(norm=norm, cmap=cmap)
    mappable.set_array(np.asarray(face_values, float))
    return mappable


def _ordinal(p: float) -> str:
    n = f"{p:g}"
    if not n.isdigit():
        return f"{n}th"
    k = int(n)
    suffix = "th" if 10 <= k % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(k % 10, "th")
    return f"{n}{suffix}"


def colorbar(fig, mappable, ax, label: str, *, values=None, percentile: float | None = None):
    """A labelled colour bar beside `ax`.

    Given the `values` drawn and the `percentile` of |values| the range was set to
    (`field_norm`): when values lie outside the range, the bar gets extend arrows on those sides
    and the label says so, e.g. "E1 ... (colours clipped at the 99th percentile of |E|, 0.37;
    max |E| 0.72)".
    """
    extend = "neither"
    if values is not None:
        v = np.asarray(values, float)
        v = v[np.isfinite(v)]
        norm = mappable.norm
        over, under = bool(np.any(v > norm.vmax)), bool(np.any(v < norm.vmin))
        extend = {(True, True): "both", (True, False): "max", (False, True): "min"}.get(
            (over, under), "neither"
        )
        if extend != "neither":
            what = f"the {_ordinal(percentile)} percentile of |E|" if percentile else "the range"
            label += (
                f"\n(colours clipped at {what}, {norm.vmax:.2g}; max |E| {np.abs(v).max():.2g})"
            )
    cb = fig.colorbar(mappable, ax=ax, shrink=0.7, pad=0.04, extend=extend)
    cb.set_label(label, fontsize=8)
    cb.ax.tick_params(labelsize=7)
    return cb


FINGERPRINT_KEY = "jaxstrain-figure"  # the PNG text chunk that `save_figure` writes


def figure_fingerprint(fig, data: dict | None = None) -> dict:
    """What a figure shows, independent of how matplotlib renders it: its texts (suptitle, panel
    titles, axis and colour-bar labels) and, per array of `data`, its shape and summary numbers
    (min, max, mean, std, 5/50/95th percentiles of the finite values, 6 significant digits)."""
    texts = [fig._suptitle.get_text()] if getattr(fig, "_suptitle", None) else []
    for ax in fig.axes:
        texts += [t for t in (ax.get_title(), ax.get_xlabel(), ax.get_ylabel()) if t]
    arrays = {}
    for key, value in (data or {}).items():
        a = np.asarray(value, float)
        f = a[np.isfinite(a)]
        numbers = [f.min(), f.max(), f.mean(), f.std(), *np.percentile(f, [5, 50, 95])] if f.size else []
        arrays[key] = {"shape": list(a.shape), "summary": [float(f"{x:.6g}") for x in numbers]}
    return {"texts": texts, "arrays": arrays}


def read_fingerprint(path) -> dict | None:
    """The fingerprint a PNG written by `save_figure` carries (None if it has none)."""
    import json

    from PIL import Image

    with Image.open(path) as im:
        text = getattr(im, "text", {}).get(FINGERPRINT_KEY)
    return None if text is None else json.loads(text)


def save_figure(fig, path, *, dpi: int = 110, data: dict | None = None) -> None:
    """Save `fig` as PNG at `path` (atomically: temp file then rename) and close it. The PNG
    carries the figure's fingerprint (`figure_fingerprint(fig, data)`, a text chunk), so that a
    committed figure can be checked against the code without comparing pixels."""
    import json

    from .._util.atomic import atomic_path

    meta = {FINGERPRINT_KEY: json.dumps(figure_fingerprint(fig, data), ensure_ascii=False)}
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png", metadata=meta)
    plt.close(fig)
