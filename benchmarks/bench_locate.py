"""Point location in the parameter domain: MeshSurface's bucket grid (jitted) vs matplotlib's trifinder."""

from __future__ import annotations

import time

import numpy as np

from benchmarks._timing import measure, row

NAME = "locate"
FACES_FULL = (1_000, 10_000, 100_000)
FACES_QUICK = (1_000, 10_000)
QUERIES = {"full": 1_000_000, "quick": 100_000, "tiny": 1_000}


def unavailable():
    import jaxstrain

    return None if hasattr(jaxstrain, "MeshSurface") else "jaxstrain.MeshSurface has not landed"


def jittered_square_mesh(n_faces: int, seed: int = 0):
    """Delaunay triangulation of a jittered grid on `[0,1]^2` (about `n_faces` triangles) and a wavy 3D lift."""
    from scipy.spatial import Delaunay

    n = max(int(round(np.sqrt(n_faces / 2.0))) + 1, 3)
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    uv = np.stack([u, v], -1).reshape(-1, 2)
    inner = (uv > 0).all(1) & (uv < 1).all(1)
    uv[inner] += rng.uniform(-0.3, 0.3, (inner.sum(), 2)) / (n - 1)
    F = Delaunay(uv).simplices.astype(np.int32)
    e1, e2 = uv[F[:, 1]] - uv[F[:, 0]], uv[F[:, 2]] - uv[F[:, 0]]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    F[area < 0] = F[area < 0][:, [0, 2, 1]]
    V = np.column_stack([uv, 0.1 * np.sin(3 * uv[:, 0]) * np.cos(2 * uv[:, 1])])
    return V, F, uv


def run(mode: str = "full", repeats: int = 7) -> list[dict]:
    import equinox as eqx
    import jax.numpy as jnp
    import matplotlib.tri as mtri

    import jaxstrain
    from jaxstrain._mesh._locate import locate_points

    faces = {"full": FACES_FULL, "quick": FACES_QUICK, "tiny": (200,)}[mode]
    nq = QUERIES[mode]
    q = np.random.default_rng(1).uniform(0, 1, (nq, 2)).astype(np.float32)
    q_dev = jnp.asarray(q)
    locate = eqx.filter_jit(locate_points)
    rows = []
    for nf in faces:
        V, F, uv = jittered_square_mesh(nf)
        t0 = time.perf_counter()
        mesh = jaxstrain.MeshSurface(V, F, uv=uv)
        build_jax = time.perf_counter() - t0
        t0 = time.perf_counter()
        finder = mtri.Triangulation(uv[:, 0], uv[:, 1], F).get_trifinder()
        build_mpl = time.perf_counter() - t0
        t_jax = measure(locate, mesh.grid, q_dev, repeats=repeats)
        t_mpl = measure(finder, q[:, 0], q[:, 1], repeats=repeats)
        tri, _, inside = locate(mesh.grid, q_dev)
        face = np.asarray(mesh.grid.tri_id)[np.asarray(tri)]
        mpl_face = finder(q[:, 0], q[:, 1])
        ok = mpl_face >= 0
        agree = float(np.mean(face[ok] == mpl_face[ok]))
        extra = {"faces": int(F.shape[0]), "x": int(F.shape[0]), "x_label": "faces"}
        r_jax = row(NAME, "MeshSurface bucket grid (jit, device arrays)", nq, t_jax, unit="points/s",
                    build_s=build_jax, agreement_with_trifinder=agree,
                    bucket_candidates=int(mesh.grid.bucket_size), **extra)
        r_mpl = row(NAME, "matplotlib trifinder", nq, t_mpl, unit="points/s", baseline=True,
                    build_s=build_mpl, **extra)
        r_jax["speedup"] = {"trifinder": t_mpl["median_s"] / t_jax["median_s"]}
        rows += [r_jax, r_mpl]
    return rows
