"""Landmarks between two `MeshSurface`s: validation, snapping 3D points to a mesh, and the
`relax(features=...)` rows that attract each landmark to its partner."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._align_score import circ, mesh_arrays

# Landmark 3D points farther than this fraction of the mesh's bounding-box diagonal from the mesh
# are refused (a point given in the wrong coordinate frame).
SNAP_TOL = 0.1
# Weight of a landmark's feature row in `relax` (relative to an edge row; both in 3D units).
# Measured on the LV tube 000 -> 008 (re-meshed, 4 true vertex pairs, 2 levels of 24x16): median
# error 1.74 mm with weight 10 (1.93 mm without landmarks).
LANDMARK_WEIGHT = 10.0


@dataclass(frozen=True)
class Landmarks:
    """Landmarks located on both meshes: reference parameters, deformed vertex triples and
    barycentric coordinates (a vertex pair is the triple `(j, j, j)`, `(1, 0, 0)`)."""

    st_ref: np.ndarray  # k, 2
    def_vertices: np.ndarray  # k, 3 vertex indices into the deformed mesh
    def_bary: np.ndarray  # k, 3

    def __len__(self):
        return len(self.st_ref)


def interp_uv(uv, idx, bary, periodic):
    """Parameters of points given by vertex triples `idx` (k, 3) and barycentrics (k, 3)."""
    c = uv[idx]  # k, 3, 2
    if periodic:
        s = c[..., 0]
        c = np.stack([s[:, :1] + circ(s - s[:, :1]), c[..., 1]], axis=-1)
    st = np.einsum("kc,kcd->kd", bary, c)
    if periodic:
        st[:, 0] = np.mod(st[:, 0], 1.0)
    return st


def snap_points(mesh, points, name: str = "point"):
    """Closest points on a `MeshSurface`: `(st (k, 2), vertices (k, 3), bary (k, 3), distance
    (k,))`, the uv of the closest points by barycentric interpolation.

    **Raises:** `ValueError` naming the landmark for NaN/inf, or a point farther than `SNAP_TOL` x
    the mesh's bounding-box diagonal from it.
    """
    import igl

    V, F, uv = mesh_arrays(mesh)
    P = np.asarray(points, dtype=np.float64)
    bad = np.flatnonzero(~np.all(np.isfinite(P), axis=1))
    if bad.size:
        raise ValueError(
            f"landmark {int(bad[0])}: the {name} has NaN or inf ({P[bad[0]].tolist()})"
        )
    origin = getattr(mesh, "origin", None)
    if origin is not None:  # the points are in the input's coordinates, V relative to `origin`
        P = P - np.asarray(origin, np.float64)
    d2, face, C = igl.point_mesh_squared_distance(P, V, F)
    diag = float(np.linalg.norm(V.max(0) - V.min(0)))
    dist = np.sqrt(np.maximum(np.asarray(d2, float), 0.0))
    far = np.flatnonzero(dist > SNAP_TOL * diag)
    if far.size:
        k = int(far[0])
        raise ValueError(
            f"landmark {k}: the {name} lies {dist[k]:.4g} from its mesh (more than {SNAP_TOL} x its "
            f"bounding-box diagonal {diag:.4g}); is it in that mesh's coordinates?"
        )
    idx = F[np.asarray(face, np.int64)]
    bary = igl.barycentric_coordinates(C, V[idx[:, 0]], V[idx[:, 1]], V[idx[:, 2]])
    bary = np.clip(np.nan_to_num(np.asarray(bary, float), nan=1 / 3), 0.0, None)
    bary /= bary.sum(1, keepdims=True)
    return interp_uv(uv, idx, bary, mesh.periodic_s), idx, bary, dist


def _point_pair(landmarks):
    """`(points_ref, points_def)` when `landmarks` is a pair of (k, 3) arrays, else `None`."""
    if isinstance(landmarks, (tuple, list)) and len(landmarks) == 2:
        try:
            a, b = (np.asarray(x) for x in landmarks)
        except ValueError:
            return None
        if a.ndim == 2 and a.shape[-1] == 3 and b.ndim == 2 and b.shape[-1] == 3:
            return a, b
    return None


def parse_landmarks(reference, deformed, landmarks) -> Landmarks | None:
    """Validate `landmarks` (vertex pairs (k, 2) or a pair of 3D point arrays) and locate them on
    both meshes; `ValueError` naming the landmark for a bad one."""
    if landmarks is None:
        return None
    pts = _point_pair(landmarks)
    if pts is not None:
        a, b = pts
        if a.shape != b.shape or not len(a):
            raise ValueError(
                "landmarks: the reference and deformed point arrays must both be (k, 3) with the "
                f"same k >= 1, got {a.shape} and {b.shape}"
            )
        if not (np.issubdtype(a.dtype, np.number) and np.issubdtype(b.dtype, np.number)):
            raise ValueError("landmarks: 3D points must be numbers")
        st_ref = snap_points(reference, a, "reference point")[0]
        _, idx, bary, _ = snap_points(deformed, b, "deformed point")
        return Landmarks(st_ref, idx, bary)
    try:
        L = np.asarray(landmarks)
    except ValueError:
        L = np.asarray([], dtype=object)
    if L.shape == (2,):
        L = L[None]
    if L.ndim != 2 or L.shape[1] != 2 or L.shape[0] < 1:
        raise ValueError(
            "landmarks must be an integer array (k, 2) of (reference vertex, deformed vertex) pairs "
            f"or a pair of 3D point arrays ((k, 3), (k, 3)); got shape {L.shape}"
        )
    if not np.issubdtype(L.dtype, np.integer):
        if not np.issubdtype(L.dtype, np.number) or np.issubdtype(L.dtype, np.complexfloating):
            raise ValueError(f"landmarks must be vertex indices (integers), got dtype {L.dtype}")
        bad = np.flatnonzero(~np.all(np.isfinite(L), axis=1))
        if bad.size:
            raise ValueError(f"landmark {int(bad[0])} has NaN or inf: {L[bad[0]].tolist()}")
        frac = np.flatnonzero(np.any(L != np.round(L), axis=1))
        if frac.size:
            raise ValueError(
                f"landmark {int(frac[0])}: vertex indices must be integers, got {L[frac[0]].tolist()}"
            )
        L = L.astype(np.int64)
    L = L.copy()
    for col, (who, mesh) in enumerate((("reference", reference), ("deformed", deformed))):
        # indices are in the numbering of the vertices given to MeshSurface (before any repair)
        vmap = _input_vertex_map(mesh)
        n = len(vmap)
        bad = np.flatnonzero((L[:, col] < 0) | (L[:, col] >= n))
        if bad.size:
            k = int(bad[0])
            raise ValueError(
                f"landmark {k}: {who} vertex {int(L[k, col])} is out of range [0, {n - 1}]"
            )
        mapped = vmap[L[:, col]]
        bad = np.flatnonzero(mapped < 0)
        if bad.size:
            k = int(bad[0])
            raise ValueError(
                f"landmark {k}: {who} vertex {int(L[k, col])} is in no face of its mesh"
            )
        L[:, col] = mapped
    st_ref = np.asarray(reference.uv, np.float64)[L[:, 0]]
    return Landmarks(st_ref, np.repeat(L[:, 1:2], 3, axis=1), np.tile([1.0, 0.0, 0.0], (len(L), 1)))


def _input_vertex_map(mesh) -> np.ndarray:
    """(#V_input,) the mesh vertex of each vertex given to `MeshSurface` (`-1`: dropped)."""
    repair = getattr(mesh, "repair", None)
    vmap = None if repair is None else np.asarray(repair.vertex_map, np.int64)
    if vmap is None or not vmap.size:
        return np.arange(int(mesh.V.shape[0]))
    return vmap


def reverse_landmarks(landmarks):
    """The same landmarks seen from the other mesh (deformed -> reference), for `b -> a`."""
    if landmarks is None:
        return None
    pts = _point_pair(landmarks)
    if pts is not None:
        return pts[1], pts[0]
    L = np.asarray(landmarks)
    return L[..., ::-1]


def landmark_features(reference, deformed, landmarks, weight=LANDMARK_WEIGHT, grid=None):
    """Landmarks as `relax(..., features=...)` rows, so that they attract during the relaxation.

    `relax` snaps each feature's `st_ref` to the nearest grid point and pulls that grid point's
    deformed point towards `deformed(st_def)`. Given `grid=(ns, nt)`, `st_ref` is snapped here and
    `st_def` moved by the same offset in D (first order: after `align` the initial map is near
    the identity), so that the pull is not off by up to half a grid cell.

    **Arguments:** `reference`, `deformed` (`MeshSurface`s, the deformed one as `align` returned
    it), `landmarks` as for `align`, `weight` (scalar or (k,), >= 0), `grid` or `None`.

    **Returns:** `(st_ref (k, 2), st_def (k, 2), weight (k,))`.
    """
    lm = parse_landmarks(reference, deformed, landmarks)
    if lm is None:
        raise ValueError("landmark_features needs landmarks, got None")
    periodic = bool(reference.periodic_s)
    st_ref = lm.st_ref.copy()
    st_def = interp_uv(np.asarray(deformed.uv, np.float64), lm.def_vertices, lm.def_bary, periodic)
    w = np.broadcast_to(np.asarray(weight, np.float64), (len(st_ref),)).copy()
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise ValueError(f"weight must be finite and >= 0, got {weight!r}")
    if grid is not None:
        ns, nt = (int(x) for x in grid)
        if periodic:
            gs = np.mod(np.rint(np.mod(st_ref[:, 0], 1.0) * ns), ns) / ns
        else:
            gs = np.rint(st_ref[:, 0] * (ns - 1)) / (ns - 1)
        snapped = np.stack([gs, np.rint(st_ref[:, 1] * (nt - 1)) / (nt - 1)], 1)
        off = snapped - st_ref
        if periodic:
            off[:, 0] = circ(off[:, 0])
        st_def, st_ref = st_def + off, snapped
    if periodic:
        st_def[:, 0] = np.mod(st_def[:, 0], 1.0)
        st_def[:, 1] = np.clip(st_def[:, 1], 0.0, 1.0)
    else:
        st_def = np.clip(st_def, 0.0, 1.0)
    return st_ref, st_def, w
