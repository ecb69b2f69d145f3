"""`jaxstrain.align` warm on independently parameterised meshes of about 3k faces (issue 16: at
most 0.5 s): the LV endocardium tube (frame 000 against frame 008, its vertices permuted and the
mesh moved rigidly) and a wavy disk (two jittered triangulations)."""

from __future__ import annotations

import warnings

import numpy as np

from benchmarks._timing import measure, row

NAME = "align"
TARGET_S = 0.5


def _scramble(V, F, seed):
    """Vertices and faces permuted, the mesh rotated and moved 100 mm: another file's order."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(V))
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(V))
    q = rng.normal(size=4)
    a, b, c, d = q / np.linalg.norm(q)
    R = np.array([
        [a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
        [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
        [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d],
    ])
    return V[perm] @ R.T + 100.0, inv[F][rng.permutation(len(F))]


def lv_tube_pair():
    """LV tube 000 and 008 (`ventricle_tube`, 2805 faces each), the second scrambled."""
    from importlib.resources import files

    import trimesh

    import jaxstrain

    heart = files("jaxstrain") / "data" / "heart-bivme"

    def load(k):
        m = trimesh.load(str(heart / f"patient1_LV_ENDOCARDIAL_{k:03d}.obj"), process=False, force="mesh")
        return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)

    V0, F = load(0)
    V8, _ = load(8)
    keep, Ft = jaxstrain.ventricle_tube(V0, F)
    return (V0[keep], Ft), _scramble(V8[keep], np.asarray(Ft), 1)


def tube_pair(n_s=24, n_t=8):
    """A small bumpy tube (regular ring grid) against a scrambled, stretched copy (tiny mode)."""
    th = 2 * np.pi * np.arange(n_s) / n_s
    r = 1.0 + 0.15 * np.cos(2 * th) + 0.1 * np.sin(3 * th + 0.5)
    z = np.linspace(0, 2, n_t)[:, None] * np.ones(n_s)
    V = np.stack([np.broadcast_to(r * np.cos(th), z.shape), np.broadcast_to(r * np.sin(th), z.shape), z], -1)
    V = V.reshape(-1, 3)
    idx = np.arange(n_s * n_t).reshape(n_t, n_s)
    a, b = idx[:-1], np.roll(idx[:-1], -1, axis=1)
    c, d = np.roll(idx[1:], -1, axis=1), idx[1:]
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return (V, F), _scramble(V * [1.2, 1.2, 0.9], F, 1)


def _drop_ears(V, F):
    """Faces with all three vertices on the boundary removed (repeatedly), unused vertices too:
    `MeshSurface` refuses such ears (a Delaunay square has them at its corners)."""
    for _ in range(10):
        E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        uniq, cnt = np.unique(E, axis=0, return_counts=True)
        on = np.zeros(len(V), bool)
        on[uniq[cnt == 1].ravel()] = True
        ears = on[F].all(axis=1)
        if not ears.any():
            break
        F = F[~ears]
    used = np.unique(F)
    remap = np.full(len(V), -1)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


def disk_pair(n_faces):
    """Two jittered triangulations of a wavy square patch (about `n_faces` and 0.97 x as many),
    the second stretched and scrambled."""
    from benchmarks.bench_locate import jittered_square_mesh

    Vr, Fr = _drop_ears(*jittered_square_mesh(n_faces, seed=0)[:2])
    Vd, Fd = _drop_ears(*jittered_square_mesh(int(0.97 * n_faces), seed=1)[:2])
    Vd = Vd * [1.1, 0.95, 1.0] + [0.0, 0.0, 0.05] * Vd[:, :1] ** 2
    return (Vr, Fr), _scramble(Vd, Fd, 2)


def run(mode: str = "full", repeats: int = 7) -> list[dict]:
    import jaxstrain

    cases = [("disk", disk_pair(300 if mode == "tiny" else 3000))]
    cases.insert(0, ("tube", tube_pair() if mode == "tiny" else lv_tube_pair()))
    rows = []
    for kind, (ref, dfm) in cases:
        a, b = jaxstrain.MeshSurface(*ref), jaxstrain.MeshSurface(*dfm)

        def align(a=a, b=b):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return jaxstrain.align(a, b)[1]

        al = align()
        timing = measure(align, repeats=repeats)
        faces = f"{len(ref[1])}/{len(dfm[1])} faces"
        case = f"align {kind} ({'LV tube 000 -> 008 scrambled, ' if kind == 'tube' and mode != 'tiny' else ''}{faces})"
        rows.append(row(NAME, case, len(ref[1]) + len(dfm[1]), timing, unit="faces/s", baseline=True, target=TARGET_S, target_kind="max_s", faces=len(ref[1]),
                        x=len(ref[1]), x_label="faces", first_call_s=timing["warmup_s"],
                        alignment=al.describe()))
    return rows
