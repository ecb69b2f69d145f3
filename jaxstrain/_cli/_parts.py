"""The demo's parts: the paper's figures on analytic surfaces and the real heart."""

from __future__ import annotations

import importlib.resources
import time
from pathlib import Path

import numpy as np

from .. import shapes
from .._mesh._checks import face_areas
from .._mesh._io import read_mesh
from .._strain._evaluate import strain
from .._strain._mesh_strain import mesh_strain
from .._util.arrays import device_array
from ._common import stats


def heart_path(name: str) -> Path:
    """Path of a shipped heart mesh, e.g. `heart_path("patient1_LV_ENDOCARDIAL_000.obj")`."""
    return Path(str(importlib.resources.files("jaxstrain") / "data" / "heart-bivme" / name))


def heart_frame(frame: int, surface: str = "LV_ENDOCARDIAL") -> Path:
    """Path of the shipped LV endocardium (or `"EPICARDIAL"`) mesh at a frame number."""
    return heart_path(f"patient1_{surface}_{frame:03d}.obj")


def _fields(field) -> dict:
    return {k: np.asarray(getattr(field, k)) for k in ("E1", "E2", "energy")}


def _grid(ns: int, nt: int, periodic_s: bool, t_margin: float = 0.0) -> np.ndarray:
    s = np.arange(ns) / (ns if periodic_s else ns - 1)
    t = np.linspace(t_margin, 1.0 - t_margin, nt)
    return np.stack(np.meshgrid(s, t, indexing="ij"), axis=-1)


def part_fig1(out: Path, quick: bool, progress: bool) -> dict:
    """Sphere -> star-shaped sphere: analytic E1, E2 on a longitude/colatitude grid."""
    from ..plot import save_figure, surface_strain_figure

    ns, nt = (48, 24) if quick else (120, 60)
    reference, deformed = shapes.sphere(1.0), shapes.star_sphere(1.0, amplitude=0.2, lobes=6)
    st = _grid(ns, nt, periodic_s=True, t_margin=0.01)  # the poles are singular points of (s, t)
    field = strain(reference, deformed, device_array(st))
    fields = _fields(field)
    eq = int(np.argmin(np.abs(st[0, :, 1] - 0.5)))
    ridge = 0  # cos(6 * 2 pi s) = 1 at s = 0: radius 1.2
    crease = int(np.argmin(np.abs(st[:, 0, 0] - 1.0 / 12.0)))  # radius 0.8
    fig = surface_strain_figure(
        st,
        np.asarray(deformed(device_array(st))),
        fields,
        periodic_s=True,
        title="Fig. 1: sphere (radius 1) -> star shape (6 lobes, amplitude 0.2), analytic strain",
    )
    path = out / FIGURES["fig1"]
    save_figure(fig, path)
    return {
        "grid": [ns, nt],
        "E1": stats(fields["E1"]),
        "E2": stats(fields["E2"]),
        "equator_ridge": {
            "E1": float(fields["E1"][ridge, eq]),
            "E2": float(fields["E2"][ridge, eq]),
        },
        "equator_crease": {
            "E1": float(fields["E1"][crease, eq]),
            "E2": float(fields["E2"][crease, eq]),
        },
        "expected_ridge_circumferential": (1.2**2 - 1) / 2,
        "expected_crease_circumferential": (0.8**2 - 1) / 2,
        "figures": [str(path)],
    }


def part_heart(out: Path, quick: bool, progress: bool) -> dict:
    """LV endocardium 000 -> 008: exact per-face strain, same connectivity."""
    from ..plot import mesh_strain_figure, save_figure

    V0, F = read_mesh(heart_frame(0))
    V8, F8 = read_mesh(heart_frame(8))
    if not np.array_equal(F, F8):
        raise ValueError("heart frames 000 and 008 do not share connectivity")
    field = mesh_strain(V0, V8, F)
    area0 = face_areas(V0, F)
    E1, E2, J = (np.asarray(x) for x in (field.E1, field.E2, field.J))
    uv = _heart_uv(V0, F)
    anatomy = heart_anatomy(V0, F, uv)
    fig = mesh_strain_figure(
        V8,
        F,
        {"E1": E1, "E2": E2},
        uv=uv,
        title="LV endocardium, end-diastole (frame 000) -> end-systole (frame 008), per-face "
        "Green strain\n(s runs around the ventricle; t from the "
        f"{anatomy['t0']} over the apex to the {anatomy['t1']})",
        landmarks={"apex": anatomy["apex"]},
        axis_labels=anatomy["axis_labels"],
    )
    path = out / FIGURES["heart"]
    data = {"E1": E1, "E2": E2, "V": V8} | ({} if uv is None else {"uv": uv})
    save_figure(fig, path, data=data)
    return {
        "vertices": int(V0.shape[0]),
        "faces": int(F.shape[0]),
        "units_input": "mm",
        "E1": stats(E1),
        "E2": stats(E2),
        "area_weighted_mean_J": float(np.sum(area0 * J) / np.sum(area0)),
        "total_area_ratio": float(face_areas(V8, F).sum() / area0.sum()),
        "fraction_faces_E2_negative": float(np.mean(E2 < 0)),
        "parameter_domain_view": uv is not None,
        "parameter_directions": {"s": anatomy["axis_labels"][0], "t": anatomy["axis_labels"][1]},
        "apex_vertex": anatomy["apex"],
        "figures": [str(path)],
    }


def heart_anatomy(V, F, uv) -> dict:
    """Where the LV endocardium's parameters run anatomically: its two boundary loops are the
    mitral annulus (the larger) and the aortic annulus (the smaller), at `t = 0` and `t = 1`;
    the apex is the vertex farthest from the loops' vertices' centroid. Returns the names of
    the loops at `t = 0` and `t = 1`, the apex's vertex index, and labels for the `s` and `t`
    axes."""
    F = np.asarray(F)
    edges = np.sort(F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    unique, count = np.unique(edges, axis=0, return_counts=True)
    b = np.unique(unique[count == 1])  # the boundary loops' vertices
    apex = int(np.argmax(np.linalg.norm(V - V[b].mean(axis=0), axis=1)))
    if uv is None:
        return {"t0": "valves", "t1": "valves", "apex": apex, "axis_labels": ("s", "t")}
    uv = np.asarray(uv)
    low, high = b[uv[b, 1] < 0.5], b[uv[b, 1] >= 0.5]
    size = [np.ptp(V[loop], axis=0).max() if len(loop) else 0.0 for loop in (low, high)]
    t0, t1 = ("mitral annulus", "aortic annulus") if size[0] >= size[1] else ("aortic annulus", "mitral annulus")
    labels = (
        "s: around the LV (periodic)",
        f"t: {t0.split()[0]} (0) -> apex ({uv[apex, 1]:.2f}) -> {t1.split()[0]} (1)",
    )
    return {"t0": t0, "t1": t1, "apex": apex, "axis_labels": labels}


def _heart_uv(V, F):
    """Periodic-strip parameterisation of the tube, when `MeshSurface` is available."""
    import jaxstrain

    if not hasattr(jaxstrain, "MeshSurface"):
        return None
    surface = jaxstrain.MeshSurface(V, F, holes="keep")  # the strip, for the figure's panels
    uv = getattr(surface, "uv", None)
    return None if uv is None else np.asarray(uv)


def _relax_part(
    out: Path,
    key: str,
    reference,
    deformed,
    grid,
    *,
    boundary: str,
    pins=None,
    levels=None,
    align="auto",
    progress: bool,
    title: str,
    figure_extra=None,
) -> tuple[dict, object]:
    """Run `relax`, draw before/after, and return (numbers, result); `figure_extra(result)`
    gives more `relax_figure` arguments (pins marked, a difference row)."""
    import jaxstrain

    from ..plot import relax_figure, save_figure

    kwargs = {"grid": tuple(grid), "boundary": boundary, "align": align, "progress": progress, "throw": False}
    if pins is not None:
        kwargs["pins"] = pins
    if levels is not None:
        kwargs["levels"] = levels
    t0 = time.perf_counter()
    result = jaxstrain.relax(reference, deformed, **kwargs)
    seconds = time.perf_counter() - t0
    st = np.asarray(result.st)
    before, after = _fields(result.strain_before), _fields(result.strain_after)
    fig = relax_figure(
        st,
        np.asarray(deformed(device_array(st))),
        np.asarray(result.def_points),
        before,
        after,
        phi_before=st,
        phi_after=np.asarray(result.phi),
        periodic_s=reference.periodic_s,
        title=title,
        **(figure_extra(result) if figure_extra else {}),
    )
    path = out / FIGURES[key]
    save_figure(fig, path)
    iterations = np.asarray(result.iterations).tolist()
    numbers = {
        "grid": list(grid),
        "boundary": boundary,
        "relax_seconds": seconds,
        "iterations": iterations,
        "converged": bool(np.asarray(result.converged)),
        "energy_before": stats(before["energy"]),
        "energy_after": stats(after["energy"]),
        "E1_after": stats(after["E1"]),
        "E2_after": stats(after["E2"]),
        "variation_ratio_before_over_after": _variation(before) / max(_variation(after), 1e-300),
        "figures": [str(path)],
    }
    return numbers, result


def _variation(fields) -> float:
    """Spread of the principal strains over the grid: std(E1) + std(E2) (dimensionless)."""
    return float(np.std(fields["E1"]) + np.std(fields["E2"]))


def part_fig8(out: Path, quick: bool, progress: bool) -> dict:
    """Cylinder to itself through a skewed grid, rings fixed: relaxes back to the identity."""
    radius = 1.0
    reference = shapes.cylinder(radius, 2.0)
    deformed = shapes.skewed(reference, 0.08, 0.05)
    grid = (16, 12) if quick else (24, 20)
    numbers, result = _relax_part(
        out,
        "fig8",
        reference,
        deformed,
        grid,
        boundary="fixed",
        progress=progress,
        title="Fig. 8: cylinder mapped to itself through a skewed grid; relaxed, rings fixed",
    )
    err = np.linalg.norm(np.asarray(result.def_points) - np.asarray(result.ref_points), axis=-1)
    numbers["max_point_error_over_radius"] = float(err.max() / radius)
    return numbers


def _bent_twisted():
    """Reference cylinder and the bent + twisted one through a wrong (skewed) parameterisation."""
    from .._surfaces._surface import reparameterize

    deformed = shapes.bent_twisted_cylinder(1.0, 2.0, 3.0, 0.6)
    return shapes.cylinder(1.0, 2.0), reparameterize(deformed, shapes.double_skew())


def _outer_inner(result, bend_radius: float = 3.0) -> dict:
    """Mean strain energy on the outer and inner halves of the bend (after relaxation)."""
    p = np.asarray(result.def_points)
    rho = np.hypot(p[..., 0] + bend_radius, p[..., 2])  # distance from the bend axis
    energy = np.asarray(result.strain_after.energy)
    return {
        "mean_energy_outer": float(energy[rho > bend_radius].mean()),
        "mean_energy_inner": float(energy[rho < bend_radius].mean()),
    }


def part_fig9(out: Path, quick: bool, progress: bool) -> dict:
    """Bent + twisted cylinder, rings sliding: strain spreads, outer side of the bend carries more."""
    reference, deformed = _bent_twisted()
    grid = (24, 20)  # also in quick mode: coarser grids fold here (relax engine)
    numbers, result = _relax_part(
        out,
        "fig9",
        reference,
        deformed,
        grid,
        boundary="slide",
        progress=progress,
        title="Fig. 9: bent (radius 3) and twisted (0.6 rad) cylinder; relaxed, end rings sliding",
    )
    numbers.update(_outer_inner(result))
    return numbers


def part_fig10(out: Path, quick: bool, progress: bool) -> dict:
    """As Fig. 9 with the middle ring pinned: the ring stays, both halves relax."""
    import jaxstrain

    reference, deformed = _bent_twisted()
    grid = (24, 21)  # odd nt: a grid ring at t = 0.5; coarser grids fold here
    ns = grid[0]
    pins = np.stack([np.arange(ns) / ns, np.full(ns, 0.5)], axis=-1)
    # the same relaxation without the pins, on the same grid: what the pinned ring changed
    free = jaxstrain.relax(
        reference, deformed, grid=grid, boundary="slide", align="auto", progress=progress, throw=False
    )

    def figure_extra(result) -> dict:
        mid = int(np.argmin(np.abs(np.asarray(result.st)[0, :, 1] - 0.5)))
        return {
            "pins": pins,
            "pin_points": np.asarray(result.def_points)[:, mid],
            "compare": {
                "fields": _fields(free.strain_after),
                "phi": np.asarray(free.phi),
                "label": "without the pins",
            },
        }

    numbers, result = _relax_part(
        out,
        "fig10",
        reference,
        deformed,
        grid,
        boundary="slide",
        pins=pins,
        progress=progress,
        title="Fig. 10: as Fig. 9 with the middle ring (t = 0.5) pinned (black crosses); "
        "bottom row: the pinned relaxation minus the same one without the pins",
        figure_extra=figure_extra,
    )
    st, phi = np.asarray(result.st), np.asarray(result.phi)
    mid = int(np.argmin(np.abs(st[0, :, 1] - 0.5)))
    d = phi[:, mid] - st[:, mid]
    d[:, 0] = (d[:, 0] + 0.5) % 1.0 - 0.5
    numbers["pinned_ring_max_parameter_motion"] = float(np.abs(d).max())
    dphi = phi - np.asarray(free.phi)
    dphi[..., 0] = (dphi[..., 0] + 0.5) % 1.0 - 0.5
    numbers["max_parameter_change_by_the_pins"] = float(np.linalg.norm(dphi, axis=-1).max())
    numbers["mean_energy_without_pins"] = float(np.asarray(free.strain_after.energy).mean())
    numbers.update(_outer_inner(result))
    return numbers


def tube_contours(
    n_rings: int = 21, n_points: int = 48, *, closing: float = 0.0, uneven: float = 0.0
) -> np.ndarray:
    """Stacked closed contours (n_rings, n_points, 3) of an elliptic tube along z.

    The cross-section opens from a circle of radius 1 at `z = 0` to an ellipse
    1.3 x 0.8 at `z = 2`. `closing` narrows the minor axis in the middle
    (`b -> b (1 - closing sin(pi t))`, the major axis widening by 15% of
    that) — the outflow tract closing; `closing = 0` is the open state.
    `uneven` samples each contour unevenly in angle (`theta = 2 pi (k/n +
    uneven sin(4 pi k/n))`), as a contour-based segmentation would: the
    point-by-point correspondence then carries strain that is not in the shape.
    """
    t = np.linspace(0.0, 1.0, n_rings)[:, None]
    u = (np.arange(n_points) / n_points)[None, :]
    theta = 2.0 * np.pi * (u + uneven * np.sin(4.0 * np.pi * u) * (0.5 + t))
    bump = np.sin(np.pi * t)
    a = (1.0 + 0.3 * t) * (1.0 + 0.15 * closing * bump)
    b = (1.0 - 0.2 * t) * (1.0 - closing * bump)
    z = 2.0 * t * np.ones_like(u)
    return np.stack([a * np.cos(theta), b * np.sin(theta), z], axis=-1)


def part_fig12(out: Path, quick: bool, progress: bool) -> dict:
    """Tube meshes from contours, open -> closing with uneven sampling: hot spots removed.

    Paper Fig. 12 workflow: quad meshes built from stacked contours
    (`tube_from_contours`), the contour sampling as the initial correspondence.
    """
    from .._mesh._contours import tube_from_contours

    rings, points = (11, 24) if quick else (21, 48)
    reference = tube_from_contours(tube_contours(rings, points))
    deformed = tube_from_contours(tube_contours(rings, points, closing=0.5, uneven=0.04))
    grid = (20, 12) if quick else (32, 20)
    numbers, _ = _relax_part(
        out,
        "fig12",
        reference,
        deformed,
        grid,
        boundary="slide",
        align=None,  # the contour sampling is the initial correspondence (the paper's workflow)
        progress=progress,
        title="Fig. 12 analogue: tube from contours, open -> closing in the middle, "
        "uneven contour sampling; relaxed, rings sliding",
    )
    numbers["contours"] = [rings, points]
    return numbers


FIGURES = {
    "fig1": "fig1_star_sphere.png",
    "fig1_sphere": "fig1_sphere_relaxed.png",
    "fig8": "fig8_skewed_cylinder.png",
    "fig9": "fig9_bent_twisted_sliding.png",
    "fig10": "fig10_pinned_ring.png",
    "fig12": "fig12_tube_closing_opening.png",
    "heart": "heart_lv_strain.png",
    "track": "heart_track_curves.png",
}
