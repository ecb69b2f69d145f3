"""Mesh pairs that share no parameterisation, with a known truth (tests of `align`, issue 16).

Each case is a dict with

- `ref`: `(V, F)` of the reference mesh;
- `dfm`: `(V, F)` of the deformed mesh as a user would have it: re-meshed (another
  triangulation), vertices permuted, moved rigidly (a random rotation, a 100 mm translation);
- `dfm_home`: the same deformed mesh before the rigid motion (for the closest-point baseline);
- `truth`: (#V_ref, 3) where each reference vertex truly lies on the deformed surface, in the
  `dfm_home` frame;
- `home(X)`: maps points of `dfm` back to the `dfm_home` frame (`home.away` is the motion).
"""

from __future__ import annotations

import numpy as np

from tests.mesh_fixtures import heart


def compact(V, F):
    """Drop vertices in no face. **Returns:** `(V', F', used)`."""
    used = np.unique(F)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F], used


def _ears(F):
    """Faces whose three vertices all lie on one boundary loop."""
    import igl

    out = np.zeros(len(F), bool)
    for loop in igl.boundary_loop_all(F):
        on = np.zeros(F.max() + 1, bool)
        on[np.asarray(loop)] = True
        out |= on[F].all(axis=1)
    return np.flatnonzero(out)


def remove_ears(V, F, max_rounds=20):
    """Remove boundary ears (faces with all three vertices on one boundary loop), repeatedly
    (`MeshSurface` refuses them: they become zero-area uv triangles)."""
    for _ in range(max_rounds):
        V, F, _ = compact(V, F)
        ears = _ears(F)
        if not ears.size:
            return V, F
        F = np.delete(F, ears, axis=0)
    raise RuntimeError("ears kept appearing")


def remesh(V, F, n_faces=None):
    """Another triangulation of the same surface: loop-upsample once (vertices kept, edge
    midpoints added), then edge-collapse decimate back to about `n_faces` (default: as many as
    before); boundary ears removed."""
    import igl

    n_faces = len(F) if n_faces is None else int(n_faces)
    U, G = igl.upsample(np.asarray(V, float), np.asarray(F, np.int64))
    Ud, Gd, _, _ = igl.decimate(U, G.astype(np.int32), n_faces)
    V2, F2, _ = compact(np.asarray(Ud, float), np.asarray(Gd, np.int64))
    return remove_ears(V2, F2)


def random_rigid(rng, translation=100.0):
    """A random rotation (3, 3) and a translation of length `translation`."""
    q = rng.normal(size=4)
    a, b, c, d = q / np.linalg.norm(q)
    R = np.array(
        [
            [a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
            [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
            [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d],
        ]
    )
    t = rng.normal(size=3)
    return R, translation * t / np.linalg.norm(t)


def scramble(V, F, rng, translation=100.0):
    """Permute vertices and faces, rotate each face's corner order, move rigidly.

    **Returns:** `(V_moved, F_new, V_home, home)`; `home(X) = (X - t) @ R` undoes the motion.
    """
    perm = rng.permutation(len(V))  # new vertex k is old vertex perm[k]
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(V))
    Vh = V[perm]
    Fn = inv[F][rng.permutation(len(F))]
    roll = rng.integers(0, 3, len(Fn))
    Fn = np.stack([np.roll(f, -r) for f, r in zip(Fn, roll, strict=True)])
    R, t = random_rigid(rng, translation)

    def home(X):
        return (np.asarray(X) - t) @ R

    home.away = lambda X: np.asarray(X) @ R.T + t
    return Vh @ R.T + t, Fn, Vh, home


def _lv_tube(ref_frame, def_frame):
    import jaxstrain

    V0, F = heart(ref_frame)
    V1, _ = heart(def_frame)
    keep, Ft = jaxstrain.ventricle_tube(V0, F)
    return V0[keep], V1[keep], np.asarray(Ft, np.int64)


def lv_tube_case(ref_frame=0, def_frame=8, seed=0):
    """Two LV endocardium frames cut into the same tube (`ventricle_tube` of the reference
    frame), the deformed one re-meshed, permuted and moved. Truth: reference vertex i <->
    deformed-frame vertex i (before re-meshing)."""
    A, B, Ft = _lv_tube(ref_frame, def_frame)
    Vd, Fd = remesh(B, Ft)
    Vm, Fm, Vh, home = scramble(Vd, Fd, np.random.default_rng(seed))
    return dict(name=f"LV tube {ref_frame:03d}->{def_frame:03d}", ref=(A, Ft), dfm=(Vm, Fm),
                dfm_home=(Vh, Fm), truth=B, home=home)


def lv_disk_case(ref_frame=0, def_frame=8, seed=0, radius=28.0):
    """A disk patch of the LV wall: the faces of the reference frame's tube whose vertices all lie
    within `radius` (mm) of a mid-wall vertex (the component holding it, ears removed), the same
    faces in the deformed frame, which is then re-meshed, permuted and moved."""
    import scipy.sparse as sp
    from scipy.sparse import csgraph

    import jaxstrain

    A, B, Ft = _lv_tube(ref_frame, def_frame)
    uv = np.asarray(jaxstrain.MeshSurface(A, Ft).uv)
    ds = uv[:, 0] - 0.3
    c = int(np.argmin(np.hypot(ds - np.round(ds), uv[:, 1] - 0.5)))
    near = np.linalg.norm(A - A[c], axis=1) < radius
    Fp = Ft[near[Ft].all(1)]
    E = np.concatenate([Fp[:, [0, 1]], Fp[:, [1, 2]]])
    G = sp.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(len(A),) * 2)
    _, lab = csgraph.connected_components(G, directed=False)
    Fp = Fp[lab[Fp[:, 0]] == lab[c]]
    # remove the ears on the patch's own indices, then recover the original vertex ids
    Ap, Fp2, used = compact(A, Fp)
    marker = np.column_stack([Ap, used.astype(float)])
    M, Fp3 = remove_ears(marker, Fp2)
    Ap, used = M[:, :3], M[:, 3].astype(np.int64)
    Vd, Fd = remesh(B[used], Fp3)
    Vm, Fm, Vh, home = scramble(Vd, Fd, np.random.default_rng(seed))
    return dict(name=f"LV disk {ref_frame:03d}->{def_frame:03d}", ref=(Ap, Fp3), dfm=(Vm, Fm),
                dfm_home=(Vh, Fm), truth=B[used], home=home)


# --- cylinders with an analytic truth -------------------------------------------------------

RADIUS, LENGTH = 25.0, 60.0


def cylinder_point(s, t, asym=True, deformed=False):
    """The cylinder at material coordinates `(s, t)`: its cross-section has no rotational or
    mirror symmetry when `asym`; `deformed`: radial 1.15, axial 0.9, a bend and a little twist."""
    th = 2 * np.pi * s
    r = RADIUS * (1.0 + 0.15 * np.cos(2 * th) + 0.12 * np.sin(3 * th + 0.5) if asym else 1.0)
    x, y, z = r * np.cos(th), r * np.sin(th), LENGTH * t
    if deformed:
        th2 = th + 0.15 * t
        x, y, z = 1.15 * r * np.cos(th2), 1.15 * r * np.sin(th2), 0.9 * z
        x = x + 0.25 * LENGTH * t * t
    return np.stack(np.broadcast_arrays(x, y, z), -1)


def periodic_grid_mesh(n_s, n_t, jitter=0.0, seed=0):
    """Triangulated periodic grid on [0,1) x [0,1]: `(st (#V, 2), F)`; jitter in cell units."""
    from scipy.spatial import Delaunay

    rng = np.random.default_rng(seed)
    s, t = np.meshgrid(np.arange(n_s) / n_s, np.linspace(0, 1, n_t), indexing="xy")
    s = s + rng.uniform(-jitter, jitter, s.shape) / n_s
    t = t.copy()
    t[1:-1] += rng.uniform(-jitter, jitter, t[1:-1].shape) / (n_t - 1)
    st = np.stack([np.mod(s, 1.0), t], -1).reshape(-1, 2)
    ext = np.concatenate([st - [1, 0], st, st + [1, 0]])
    tri = Delaunay(ext).simplices
    cen = ext[tri].mean(1)[:, 0]
    tri = tri[(cen >= 0) & (cen < 1)]
    e1, e2 = ext[tri[:, 1]] - ext[tri[:, 0]], ext[tri[:, 2]] - ext[tri[:, 0]]
    neg = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    tri[neg] = tri[neg][:, [0, 2, 1]]
    return st, tri % len(st)


def cylinder_case(seed=0, asym=True, s_shift=0.3, reflect=False):
    """Reference: regular 48 x 17 triangulation of the (asymmetric) cylinder; deformed: a jittered
    37 x 13 Delaunay triangulation of the deformed cylinder whose material coordinates are
    rotated by `s_shift` (and reflected on request), permuted and moved.
    Truth: the reference vertex with material `(s, t)` <-> `cylinder_point(s, t, deformed=True)`."""
    st_r, F_r = periodic_grid_mesh(48, 17)
    st_d, F_d = periodic_grid_mesh(37, 13, jitter=0.3, seed=seed + 1)
    ms = st_d[:, 0] + s_shift
    if reflect:
        ms = -ms  # faces kept: the winding now disagrees with the reference's (as from another tool)
    V_d = cylinder_point(np.mod(ms, 1.0), st_d[:, 1], asym, deformed=True)
    Vm, Fm, Vh, home = scramble(V_d, F_d, np.random.default_rng(seed))
    return dict(name="cylinder" + ("" if asym else " (symmetric)"),
                ref=(cylinder_point(st_r[:, 0], st_r[:, 1], asym), F_r), dfm=(Vm, Fm),
                dfm_home=(Vh, Fm), truth=cylinder_point(st_r[:, 0], st_r[:, 1], asym, deformed=True),
                home=home)


def closest_point_error(case):
    """Median distance (mm) from each reference vertex's closest point on the deformed mesh (in
    its home frame: the baseline at its best) to its true partner."""
    import igl

    Vh, Fh = case["dfm_home"]
    _, _, C = igl.point_mesh_squared_distance(np.asarray(case["ref"][0], float), Vh, Fh)
    return float(np.median(np.linalg.norm(C - case["truth"], axis=1)))


def median_error(case, ref, deformed, correspondence=None):
    """Median distance (mm) of the transferred reference vertices from their true partners."""
    import jaxstrain

    X = np.asarray(jaxstrain.transfer_correspondence(ref, deformed, correspondence).xyz)
    return float(np.median(np.linalg.norm(case["home"](X) - case["truth"], axis=1)))


def true_pairs(case, ref_vertices):
    """(reference vertex, deformed vertex nearest its true partner) pairs."""
    Vh = case["dfm_home"][0]
    d = np.linalg.norm(Vh[None] - case["truth"][ref_vertices][:, None], axis=-1)
    return np.stack([np.asarray(ref_vertices), d.argmin(1)], 1)
