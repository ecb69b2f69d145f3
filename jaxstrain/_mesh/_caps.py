"""Open meshes closed for the sphere: `MeshSurface(..., holes=...)` caps boundary loops by fans,
records the caps in the `RepairReport`, and maps points on a cap back to the input's faces.

Why: a tube whose two boundary loops sit side by side (the left ventricle's mitral and aortic
rings) has a strip parameterisation with needle cells (on the raw LV the cells of the aorto-mitral
bridge are ~40:1, in shape ~1400-2500x apart over the mesh), which no strip grid can follow: the
relaxation folds or diverges there. Capped, the same surface maps to the sphere, where it relaxes.
A mesh with more than two loops (the epicardium's four valve openings) has no strip or square
parameterisation at all.
"""

from __future__ import annotations

import dataclasses

import numpy as np

HOLES = ("auto", "keep", "cap")

# Above this `strip_spread`, `holes="auto"` caps a tube. Measured: the raw two-valve LV frames
# 000-020 1370-2490, every one of which folds on the strip; tubes that relax on the strip:
# cylinders 1-1.1, the LV cut below the valves (`ventricle_tube`) 10.6, a torus section bent to
# 1.2x its tube radius 60, cones tapering 4x 13.6 and 33x 355 (they converge).
STRIP_SPREAD = 1000.0


def strip_spread(V, F, uv, periodic_s: bool = True) -> float:
    """How unevenly a strip parameterisation shapes its cells: over the faces, the ratio
    `|df/ds| / |df/dt|` of the 3D lengths per unit `s` and `t`, its 99th percentile over its 1st.
    A uniform grid in `(s, t)` has cells of that aspect ratio (up to a common factor), so a large
    spread means cells that are needles somewhere."""
    from ._distortion import face_jacobians

    J, _ = face_jacobians(np.asarray(V), np.asarray(F), np.asarray(uv), periodic_s)
    lengths = np.linalg.norm(J, axis=1)  # |df/ds|, |df/dt| per face
    ratio = lengths[:, 0] / lengths[:, 1]
    lo, hi = np.percentile(ratio, [1, 99])
    return float(hi / lo) if lo > 0 else float("inf")


# `holes="auto"` caps a single boundary loop shorter than this times sqrt(surface area), or one of
# at most PUNCTURE_EDGES edges shorter than PUNCTURE_SHORT_RATIO: a closed surface with a
# puncture (a missing face or vertex star), not a disk. Measured (loop length / sqrt(area)):
# one face removed from icospheres of 80-5120 faces 0.50, 0.25, 0.12, 0.06 (3 edges); one
# vertex star 0.93-0.11 (5 edges); real disks: flat >= 3.54 (the isoperimetric bound), a
# hemisphere 2.9, a sphere without its cap above z = 0.9 (a deep bag) 1.05-1.14 (12-48 edges).
PUNCTURE_RATIO = 0.3
PUNCTURE_EDGES = 6
PUNCTURE_SHORT_RATIO = 1.0


def puncture(V, F, loop) -> str:
    """Why the one boundary loop `loop` of `(V, F)` is a puncture (see `PUNCTURE_RATIO`), or ""."""
    V, F = np.asarray(V, float), np.asarray(F, np.int64)
    loop = np.asarray(loop, np.int64)
    e = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    area = 0.5 * float(np.linalg.norm(e, axis=1).sum())
    length = float(np.linalg.norm(V[loop] - V[np.roll(loop, -1)], axis=1).sum())
    ratio = length / np.sqrt(area) if area > 0 else float("inf")
    if ratio < PUNCTURE_RATIO or (len(loop) <= PUNCTURE_EDGES and ratio < PUNCTURE_SHORT_RATIO):
        return (
            f"holes='auto': its one boundary loop ({len(loop)} edges, {ratio:.2g} x sqrt(area) long) "
            "is a puncture in a closed surface, not a disk's rim"
        )
    return ""


def check_holes(holes) -> str:
    if holes not in HOLES:
        raise ValueError(f"holes must be one of {HOLES}, got {holes!r}")
    return holes


def boundary_loops(F) -> list:
    """The boundary loops of `F` (vertex index lists, `igl.boundary_loop_all`'s order)."""
    import igl

    return [list(map(int, loop)) for loop in igl.boundary_loop_all(np.asarray(F, np.int64))]


def cap_mesh(V, F, report, reason: str = ""):
    """`(V2, F2, report2)`: every boundary loop of the repaired mesh `(V, F)` closed by a fan
    around its centre (`cap_holes`: one vertex per loop, appended; fan faces appended), and
    `report` extended so that `apply` adds the centres for another frame and `to_input_faces`
    moves points on a cap to the boundary edge of the input face they border."""
    from ._closed import cap_holes

    loops = boundary_loops(F)
    V2, F2 = cap_holes(V, F)
    F = np.asarray(F, np.int64)
    owner = {}  # directed edge a -> b of a mesh face: (face, corner of a)
    for k in range(3):
        for f, (p, q) in enumerate(zip(F[:, k].tolist(), F[:, (k + 1) % 3].tolist(), strict=True)):
            owner[(p, q)] = (f, k)
    cap_faces = np.asarray(F2)[len(F):]  # rows (b, a, centre): the twin of edge a -> b
    cap_owner = np.asarray([owner[(a, b)] for b, a, _ in cap_faces.tolist()], np.int64).reshape(-1, 2)
    report = dataclasses.replace(
        report,
        n_vertices_out=len(V2),
        n_faces_out=len(F2),
        face_source=np.concatenate([report.face_source, report.face_source[cap_owner[:, 0]]]),
        face_bary=np.concatenate([report.face_bary, report.face_bary[cap_owner[:, 0]]]),
        cap_loops=tuple(tuple(loop) for loop in loops),
        cap_owner=cap_owner,
        cap_reason=reason,
    )
    return V2, np.asarray(F2, np.int64), report


def uncap_points(report, face, bary):
    """Points (face, barycentric) on a capped mesh as points on the mesh before capping: a point
    on a cap face `(b, a, centre)` moves to its boundary edge `a b` along the line from the centre
    (the ring is where the input surface ends). **Returns:** `(face, bary, on_cap)`."""
    face, bary = np.array(face, np.int64), np.array(bary, np.float64)
    n0 = report.n_faces_out - len(report.cap_owner)
    on_cap = face >= n0
    if on_cap.any():
        rows = np.flatnonzero(on_cap.ravel())
        f_flat, b_flat = face.reshape(-1), bary.reshape(-1, 3)
        f_own, k = report.cap_owner[f_flat[rows] - n0].T
        w = np.clip(b_flat[rows, :2], 0.0, None)
        w = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)  # (w_b, w_a)
        b_new = np.zeros((len(rows), 3))
        b_new[np.arange(len(rows)), k] = w[:, 1]
        b_new[np.arange(len(rows)), (k + 1) % 3] = w[:, 0]
        f_flat[rows], b_flat[rows] = f_own, b_new
    return face, bary, on_cap


def grid_on_cap(mesh, st) -> np.ndarray:
    """Which parameter points `st` (..., 3) of a capped `MeshSurface` (on the sphere) lie on a
    cap: strictly inside one of its fan faces on the sphere map (`det[p, x_i, x_j] > 0` over the
    three edges; a point on a cap's boundary ring is off the cap, the input's face there holds
    it too). Flat `(N,)` booleans, all `False` for a mesh without caps. Tested on the host
    against the few cap faces (the LV: 384 points x 72 faces, 2 ms): locating the points among
    all faces is one more program to compile for one call."""
    P = np.asarray(st, np.float64).reshape(-1, 3)
    X = cap_faces_uv(mesh)
    if not len(X):
        return np.zeros(len(P), bool)
    normals = np.cross(X[:, [1, 2, 0]], X[:, [2, 0, 1]])  # x1 x x2, x2 x x0, x0 x x1
    return np.all(np.einsum("pd,kcd->pkc", P, normals) > 0, axis=2).any(axis=1)


def cap_faces_uv(mesh) -> np.ndarray:
    """(K, 3, 3) the fan faces of a capped `MeshSurface` on its sphere map (its last K faces)."""
    n_caps = len(mesh.repair.cap_owner)
    return np.asarray(mesh.uv, np.float64)[np.asarray(mesh.F)[len(mesh.F) - n_caps:]]


MIXED_REASON = "holes='auto': capped as the other meshes' loops were"


def one_domain(surfaces) -> list:
    """The surfaces on one parameter domain where `holes="auto"` decided each mesh on its own:
    tubes it kept on the strip are capped (`MeshSurface.capped`) where another surface is a capped
    mesh with as many loops (e.g. frames of a ventricle meshed anew, some capped for cells too
    uneven for the strip and some not), so that every pair relaxes on the sphere. Anything else
    is returned as it is (the callers refuse a mixture); `ValueError` if a tube cannot be capped."""
    surfaces = list(surfaces)
    capped = {len(s.repair.cap_loops) for s in surfaces if getattr(s, "domain", None) == "sphere"
              and getattr(s, "repair", None) is not None and len(s.repair.cap_loops)}
    kept = [getattr(s, "holes", None) == "auto" and s.domain == "strip" for s in surfaces]
    if not any(kept) or capped != {2}:  # a tube has two loops
        return surfaces
    return [s.capped(MIXED_REASON) if keep else s for s, keep in zip(surfaces, kept, strict=True)]
