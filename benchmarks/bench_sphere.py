"""Closed surfaces on the sphere: the spherical parameterisation of a 40k-face mesh (target <= 5 s)
and a default `relax` of two independently meshed 40k-face closed surfaces (target <= 30 s warm).

The relaxed pair is one asymmetric shape (an ellipsoid-like potato) meshed as a Fibonacci hull and
as a UV sphere, the second with permuted vertices and moved rigidly; the truth is that rigid
motion, so the rows also report the correspondence error against it (fraction of the diameter).

A real pair (issue 26: at most 0.5 s warm, parameterisation excluded): the shipped LV endocardium,
valve holes capped, frame 000 against frame 008 re-meshed (Loop-upsampled, decimated back to its
face count), vertices permuted and moved rigidly; `align_sphere` alone, and the default `relax`
with its median distance from the template correspondence (vertex i of both frames); and the
same over the whole shipped cycle, every pair 000 -> k re-meshed that way, each timed warm (its
own warm-up call first): the median and the largest of the pairs' times.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks._timing import block, measure, row

NAME = "sphere"
PARAM_FACES = {"full": (10_000, 40_000), "quick": (40_000,), "tiny": (2_000,)}
RELAX_POINTS = {"full": 20_002, "quick": 20_002, "tiny": 1_002}  # Fibonacci points (2n - 4 faces)
UV_COUNT = {"full": (142, 71), "quick": (142, 71), "tiny": (32, 16)}  # about the same face count


def potato(U):
    """An asymmetric closed shape on unit vectors `U` (N, 3): no rotation or mirror maps it to itself."""
    x, y, z = U[:, [0]], U[:, [1]], U[:, [2]]
    return U * [1.0, 1.5, 2.5] * (1 + 0.15 * x * y + 0.1 * z**3 + 0.1 * x)


def fibonacci_mesh(n_points: int):
    import trimesh

    i = np.arange(n_points) + 0.5
    z = 1 - 2 * i / n_points
    r = np.sqrt(1 - z * z)
    th = np.pi * (1 + 5**0.5) * i
    m = trimesh.convex.convex_hull(np.stack([r * np.cos(th), r * np.sin(th), z], axis=1))
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def uv_mesh(count):
    import trimesh

    m = trimesh.creation.uv_sphere(count=list(count))
    V = np.asarray(m.vertices, float)
    return V / np.linalg.norm(V, axis=1, keepdims=True), np.asarray(m.faces, np.int64)


def _param_rows(mode, repeats):
    from jaxstrain._mesh._sphere_param import sphere_parameterization

    rows = []
    for nf in PARAM_FACES[mode]:
        V, F = fibonacci_mesh(nf // 2 + 2)
        V = potato(V)
        cpu0 = time.process_time()
        t = measure(sphere_parameterization, V, F, repeats=min(repeats, 3), budget=30.0)
        cpu = (time.process_time() - cpu0) / (len(t["times_s"]) + 1)
        _, info = sphere_parameterization(V, F, return_info=True)
        rows.append(row(
            NAME, "sphere_parameterization (conformal + area balancing), Fibonacci-hull potato",
            len(F), t, unit="faces/s", precision="float64", target=5.0 if nf >= 40_000 else None,
            target_kind="max_s", cpu_s_per_call=cpu, balance_iterations=int(info["balance"]["iterations"]),
            weights=info["weights"], x=len(F), x_label="faces",
        ))
    return rows


def _relax_rows(mode, repeats):
    import jaxstrain as js

    Va, Fa = fibonacci_mesh(RELAX_POINTS[mode])
    Vb, Fb = uv_mesh(UV_COUNT[mode])
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    A, B = potato(Va), potato(Vb)
    perm = rng.permutation(len(B))
    B, Fb = B[perm] @ Q.T + [3.0, -1.0, 2.0], np.argsort(perm)[Fb]
    t0 = time.perf_counter()
    ref, dfm = js.MeshSurface(A, Fa), js.MeshSurface(B, Fb)
    build = time.perf_counter() - t0

    def run():
        return js.relax(ref, dfm, throw=False)

    cpu0 = time.process_time()
    t = measure(run, repeats=min(repeats, 2), min_calls=2, budget=60.0)
    cpu = (time.process_time() - cpu0) / (len(t["times_s"]) + 1)
    res = block(run())
    P, D = np.asarray(res.ref_points), np.asarray(res.def_points)
    diam = float(np.ptp(A, axis=0).max())
    err = np.linalg.norm(D - P @ Q.T - [3.0, -1.0, 2.0], axis=1) / diam
    n_faces = len(Fa) + len(Fb)
    return [row(
        NAME, f"relax default, two closed meshes ({len(Fa)} + {len(Fb)} faces), warm", n_faces, t,
        unit="faces/s", target=30.0 if mode != "tiny" else None, target_kind="max_s",
        cpu_s_per_call=cpu, first_call_s=t["warmup_s"], two_mesh_surfaces_s=build, grid_n=res.grid_n,
        iterations=list(res.iterations), result=res.result,
        alignment=res.alignment.describe() + f" ({res.alignment.decided_by})",
        error_median_of_diameter=float(np.median(err)), error_max_of_diameter=float(err.max()),
        median_abs_E1_after=float(np.median(np.abs(np.asarray(res.strain_after.E1)))),
        median_abs_E1_before=float(np.median(np.abs(np.asarray(res.strain_before.E1)))),
        x=n_faces, x_label="faces",
    )]


def remeshed_lv_pair(frame: int = 8, seed: int = 1):
    """`(V0, F0), (V, F), truth`: the capped LV at frame 000, frame `frame` re-meshed, its vertices
    and faces permuted and the mesh moved rigidly, and where each original reference vertex truly
    lies (its own vertex in frame `frame`, moved too)."""
    from importlib.resources import files

    import igl
    import trimesh

    from jaxstrain._mesh._closed import cap_holes

    heart = files("jaxstrain") / "data" / "heart-bivme"

    def load(k):
        m = trimesh.load(str(heart / f"patient1_LV_ENDOCARDIAL_{k:03d}.obj"), process=False, force="mesh")
        return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)

    nv = len(load(0)[0])
    (V0, F0), (V1, F1) = cap_holes(*load(0)), cap_holes(*load(frame))
    U, G = igl.upsample(V1, F1)
    Vd, Fd = (np.asarray(a) for a in igl.decimate(U, G.astype(np.int32), len(F1))[:2])
    used = np.unique(Fd)
    remap = np.full(len(Vd), -1)
    remap[used] = np.arange(len(used))
    Vd, Fd = Vd[used].astype(float), remap[Fd]
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(Vd))
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    return (V0, F0), (Vd[perm] @ Q.T + 100.0, np.argsort(perm)[Fd]), V1[:nv] @ Q.T + 100.0


def shipped_frames() -> list[int]:
    """The frames k > 0 of the shipped LV endocardium cycle."""
    from importlib.resources import files

    heart = files("jaxstrain") / "data" / "heart-bivme"
    names = [p.name for p in heart.iterdir() if p.name.startswith("patient1_LV_ENDOCARDIAL_")]
    return sorted(k for k in (int(n.rsplit("_", 1)[1].split(".")[0]) for n in names) if k > 0)


def _pair_surfaces(frame):
    """`(ref, dfm, truth)`: `remeshed_lv_pair(frame)` as two `MeshSurface`s (parameterised here)."""
    import warnings

    import jaxstrain as js

    (V0, F0), (V, F), truth = remeshed_lv_pair(frame)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return js.MeshSurface(V0, F0), js.MeshSurface(V, F), truth


def _relaxer(ref, dfm):
    """A default `relax` of the pair, its warnings silenced (the capping's, the alignment's)."""
    import warnings

    import jaxstrain as js

    def relax():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return js.relax(ref, dfm, throw=False)

    return relax


def _template_distance(ref, dfm, res, truth):
    """Distances (mm) of the relaxed correspondence of the reference's vertices from `truth`."""
    import jaxstrain as js

    xyz = np.asarray(js.transfer_correspondence(ref, dfm, res).xyz, float)[: len(truth)]
    return np.linalg.norm(xyz - truth, axis=1)


def _real_pair_rows(repeats):
    from jaxstrain._mesh._sphere_align import align_sphere

    ref, dfm, truth = _pair_surfaces(8)

    def align():
        return align_sphere(ref, dfm, warn=False)[1]

    relax = _relaxer(ref, dfm)
    n_faces = len(ref.F) + len(dfm.F)
    t_align = measure(align, repeats=repeats, min_calls=2, budget=30.0)
    al = align()
    t_relax = measure(relax, repeats=repeats, min_calls=2, budget=60.0)
    res = block(relax())
    dist = _template_distance(ref, dfm, res, truth)
    common = dict(unit="faces/s", target_kind="max_s", x=n_faces, x_label="faces")
    pair = f"re-meshed capped LV pair 000 -> 008 ({len(ref.F)} + {len(dfm.F)} faces)"
    return [
        row(NAME, f"align_sphere, {pair}, warm", n_faces, t_align, first_call_s=t_align["warmup_s"],
            alignment=al.describe(), **common),
        row(NAME, f"relax default, {pair}, warm", n_faces, t_relax, target=0.5,
            first_call_s=t_relax["warmup_s"], iterations=list(res.iterations), result=res.result,
            alignment=res.alignment.describe() + f" ({res.alignment.decided_by})",
            distance_from_template_median=float(np.median(dist)),
            distance_from_template_p90=float(np.percentile(dist, 90)), **common),
    ]


def _cycle_rows(repeats):
    """One row over the shipped cycle: each pair 000 -> k re-meshed (`remeshed_lv_pair`), its
    default `relax` timed warm (`repeats` calls after one warm-up; the pair's median); the row's
    times are the median and the largest over the pairs."""
    per = []
    for k in shipped_frames():
        ref, dfm, truth = _pair_surfaces(k)
        relax = _relaxer(ref, dfm)
        t = measure(relax, repeats=repeats, min_calls=1, min_time=0.0, budget=10.0)
        res = block(relax())
        dist = _template_distance(ref, dfm, res, truth)
        per.append(dict(frame=k, warm_s=t["median_s"], first_s=t["warmup_s"], result=int(res.result),
                        iterations=int(res.iterations[-1]), faces=len(ref.F) + len(dfm.F),
                        distance_from_template_median=float(np.median(dist))))
    times = [p["warm_s"] for p in per]
    timing = dict(median_s=float(np.median(times)), min_s=min(times), times_s=times,
                  warmup_s=max(p["first_s"] for p in per))
    medians = [p["distance_from_template_median"] for p in per]
    n_faces = int(np.median([p["faces"] for p in per]))
    return [row(
        NAME, f"relax default, the shipped cycle 000 -> k re-meshed ({len(per)} pairs, ~{n_faces} faces), "
        "warm, median over the pairs", n_faces, timing, unit="faces/s", target=0.5, target_kind="max_s",
        max_s=max(times), results=[p["result"] for p in per], pairs=per,
        distance_from_template_median_of_pairs=float(np.median(medians)),
        distance_from_template_worst_pair=float(max(medians)), x=n_faces, x_label="faces",
    )]


def run(mode: str = "full", repeats: int = 3) -> list[dict]:
    real = [] if mode == "tiny" else _real_pair_rows(repeats) + _cycle_rows(1 if mode == "quick" else repeats)
    return _param_rows(mode, repeats) + _relax_rows(mode, repeats) + real
