"""Strain-based distance matrices: the left-ventricle endocardium over the cardiac cycle, and a tube family.

Run: `python examples/similarity_heart.py [figure.png] [--numbers FILE.md]` (about 40 s on 2
CPU cores).

- Heart: the LV endocardium frames shipped in `jaxstrain/data/heart-bivme`
  (biv-me, Apache-2.0, same connectivity in every frame). Frame 000's mesh is cut
  into a tube along the long axis (`jaxstrain.ventricle_tube`: both valve rings
  joined into one base loop, a small apical cap cut out) and parameterised once
  (periodic strip: `s` around, `t` from base to apex); every frame reuses those
  `uv` (vertex i is the same material point) and is sampled onto one `GridSurface`.
  `D[i, j]` is the symmetric strain distance, relaxed on a 24x16 grid.
- Tubes: cylinders bent more and more (bend radius 16 .. 4 radii), each with a
  different skewed parameterisation: the distance grows with the difference in bend,
  not with the parameterisation.

Entries whose relaxation did not converge are marked with an x: their value is the
last iterate. The script prints how many entries were accepted (`counts`); with `--numbers FILE`
it also writes them, and the largest distances, as Markdown: `docs/generated/similarity_heart.md`
is that file, included by docs/similarity.md and docs/relaxation.md and checked against a fresh
run by `tests/docs/test_doc_numbers.py` (`-m slow`). Regenerate it with `python examples/similarity_heart.py
similarity_heart.png --numbers docs/generated/similarity_heart.md`.
The heart distances follow the cycle (see that file for the largest pair). Without the cut
(the two-valve strip, `MeshSurface(V, F, holes="keep")`) the relaxation diverges on these
frames: the strip squeezes the apex into a few cells of the domain
(`tests/relax/test_relax_heart.py`); `MeshSurface(V, F)` caps that tube by default and relaxes
it on the sphere instead.
"""

from __future__ import annotations

import sys
from importlib.resources import files
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jaxstrain  # noqa: E402
from jaxstrain import GridSurface, MeshSurface, shapes  # noqa: E402

GRID = (16, 11)
HEART_GRID = (24, 16)  # at 16x11 a few entries diverge (result 5) near the apical ring
SAMPLES = (48, 25)


def heart_frames():
    """The LV frames as `GridSurface`s on one parameterisation: frame 000 cut into a tube along
    the long axis (`ventricle_tube`: the aorto-mitral bridge removed so both valves form the
    base loop, a 15 mm apical cap cut out), its strip uv reused by every frame."""
    folder = files("jaxstrain") / "data" / "heart-bivme"
    paths = sorted(p for p in folder.iterdir() if p.name.startswith("patient1_LV_ENDOCARDIAL_"))
    meshes = [jaxstrain.read_mesh(p) for p in paths]
    V0, F = (np.asarray(x) for x in meshes[0])
    keep, Ft = jaxstrain.ventricle_tube(V0, F)
    uv0 = np.asarray(MeshSurface(V0[keep], Ft).uv)  # periodic strip, from frame 000
    grids = [
        GridSurface.from_surface(MeshSurface(np.asarray(V)[keep], Ft, uv=uv0, periodic_s=True), SAMPLES)
        for V, _ in meshes
    ]
    labels = [p.name.rsplit("_", 1)[-1].split(".")[0] for p in paths]
    return grids, labels


def tube_family():
    bends = [16.0, 10.0, 7.0, 5.0, 4.0]
    tubes = [
        shapes.skewed(shapes.bent_cylinder(1.0, 2.0, b), 0.03 * (k % 3), 0.02 * ((k + 1) % 3))
        for k, b in enumerate(bends)
    ]
    return tubes, [f"R={b:g}" for b in bends]


def show(ax, D, labels, title, result):
    im = ax.imshow(D, cmap="magma")
    ax.set_xticks(range(len(labels)), labels, rotation=45)
    ax.set_yticks(range(len(labels)), labels)
    # entries whose relaxation did not converge (result 1: max iterations, 2: stalled on a fold,
    # 5 diverged; 0 converged and 4 stagnated -- the least-variation map -- are accepted)
    bad = np.argwhere((result > 0) & (result != 4))
    ax.plot(bad[:, 1], bad[:, 0], "x", color="tab:cyan", markersize=6, linestyle="none")
    off = int(np.sum(result >= 0))
    ax.set_title(f"{title}\n{off - len(bad)} of {off} converged (x: not converged)", fontsize=10)
    plt.colorbar(im, ax=ax, fraction=0.046, label="mean strain energy (E1² + E2²)")


def tally(result) -> dict:
    """Counts of the off-diagonal result codes: entries, accepted, converged (0), stagnated (4),
    and {code: count} of the others."""
    r = np.asarray(result)[np.asarray(result) >= 0]
    bad = r[(r != 0) & (r != 4)]
    return {
        "entries": int(r.size),
        "accepted": int(np.sum(r == 0) + np.sum(r == 4)),
        "converged": int(np.sum(r == 0)),
        "stagnated": int(np.sum(r == 4)),
        "other": {int(c): int(np.sum(bad == c)) for c in np.unique(bad)},
    }


def counts(result) -> str:
    """'N of M entries accepted (a converged, b stagnated; c not converged: codes)' of the
    off-diagonal result codes (-1 on the diagonal)."""
    t = tally(result)
    line = (f"{t['accepted']} of {t['entries']} entries accepted "
            f"({t['converged']} converged, {t['stagnated']} stagnated")
    if t["other"]:
        codes = ", ".join(f"{n} with result {c}" for c, n in t["other"].items())
        line += f"; not converged: {codes}"
    return line + ")"


def _largest(D, labels, row=None):
    """(value, label i, label j) of the largest entry of `D` (of row `row` if given)."""
    D = np.asarray(D)
    if row is not None:
        j = int(np.argmax(D[row]))
        return float(D[row, j]), labels[row], labels[j]
    i, j = np.unravel_index(int(np.argmax(D)), D.shape)
    return float(D[i, j]), labels[i], labels[j]


def numbers_markdown(D_heart, info_heart, heart_labels, D_tubes, info_tubes, tube_labels) -> str:
    """The counts and largest distances of one run as a Markdown list (the file the docs
    include)."""

    def codes(t):
        line = f"{t['converged']} converged (result 0), {t['stagnated']} stagnated (result 4)"
        if t["other"]:
            line += "; not accepted: " + ", ".join(
                f"{n} with result {c}" for c, n in t["other"].items()
            )
        return line

    h, t = tally(info_heart["result"]), tally(info_tubes["result"])
    v0, a0, b0 = _largest(D_heart, heart_labels, row=0)
    v, a, b = _largest(D_heart, heart_labels)
    row = ", ".join(f"{x:.2g}" for x in np.asarray(D_tubes)[0, 1:])
    return (
        "<!-- written by `python examples/similarity_heart.py FIG --numbers "
        "docs/generated/similarity_heart.md`; tests/docs/test_doc_numbers.py reruns it -->\n"
        f"- Heart, {len(heart_labels)} frames ({heart_labels[0]} to {heart_labels[-1]}), "
        f"{HEART_GRID[0]} x {HEART_GRID[1]}: **{h['accepted']} of {h['entries']}** entries "
        f"accepted ({codes(h)}).\n"
        f"- Largest heart distance from frame {a0}: {v0:.2g} (to frame {b0}); "
        f"largest of all: {v:.2g} ({a} - {b}).\n"
        f"- Tubes, {len(tube_labels)} bends, {GRID[0]} x {GRID[1]}: **{t['accepted']} of "
        f"{t['entries']}** entries accepted ({codes(t)}); row {tube_labels[0]}: {row}.\n"
    )


def main(out="similarity_heart.png", numbers=None):
    grids, heart_labels = heart_frames()
    kw = dict(grid=GRID, symmetric=True, throw=False, return_info=True, progress=True)
    D_heart, info_heart = jaxstrain.similarity_matrix(grids, **dict(kw, grid=HEART_GRID))
    tubes, tube_labels = tube_family()
    D_tubes, info_tubes = jaxstrain.similarity_matrix(tubes, **kw)
    np.set_printoptions(precision=4, suppress=True)
    print("heart frames", heart_labels)
    print(D_heart)
    print("result codes (0 converged, 4 stagnated: accepted; 1 max iterations, 2 stalled on fold-over, 5 diverged)")
    print(info_heart["result"])
    print("heart:", counts(info_heart["result"]))
    print("tubes", tube_labels)
    print(D_tubes)
    print(info_tubes["result"])
    print("tubes:", counts(info_tubes["result"]))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True)
    show(axes[0], D_heart, heart_labels, "LV endocardium, frame vs frame", info_heart["result"])
    show(axes[1], D_tubes, tube_labels, "bent tubes (bend radius / tube radius)", info_tubes["result"])
    fig.savefig(out, dpi=120)
    print("wrote", out)
    if numbers:
        text = numbers_markdown(D_heart, info_heart, heart_labels, D_tubes, info_tubes, tube_labels)
        Path(numbers).write_text(text)
        print("wrote", numbers)
    return D_heart, D_tubes


if __name__ == "__main__":
    args = sys.argv[1:]
    numbers = None
    if "--numbers" in args:
        k = args.index("--numbers")
        numbers = args[k + 1]
        del args[k : k + 2]
    main(*args[:1], numbers=numbers)
