"""Meshes shared by the mesh tests: two triangulations of one cylinder, the LV endocardium, a
curved square patch."""

from importlib.resources import files

import numpy as np
from scipy.spatial import Delaunay

from jaxstrain._mesh._contours import tube_mesh_from_contours

HEART = files("jaxstrain") / "data" / "heart-bivme"


def cylinder_xyz(uv, radius=1.0, length=2.0):
    a = 2 * np.pi * uv[:, 0]
    return np.stack([radius * np.cos(a), radius * np.sin(a), length * uv[:, 1]], 1)


def regular_cylinder(n_s=48, n_t=17, radius=1.0, length=2.0):
    """Regular grid in uv (quads split), periodic in s: `(V, F, uv)`."""
    s = np.arange(n_s) / n_s
    t = np.linspace(0, 1, n_t)
    rings = np.stack([cylinder_xyz(np.stack([s, np.full_like(s, tk)], 1)) for tk in t])
    _, F, uv = tube_mesh_from_contours(rings)
    return cylinder_xyz(uv, radius, length), F, uv


def jittered_cylinder(n_s=37, n_t=13, seed=0, radius=1.0, length=2.0):
    """Periodic Delaunay triangulation of jittered uv points: `(V, F, uv)`."""
    rng = np.random.default_rng(seed)
    s, t = np.meshgrid(np.arange(n_s) / n_s, np.linspace(0, 1, n_t), indexing="xy")
    s = s + rng.uniform(-0.3, 0.3, s.shape) / n_s
    t = t.copy()
    t[1:-1] += rng.uniform(-0.3, 0.3, t[1:-1].shape) / (n_t - 1)
    uv = np.stack([np.mod(s, 1.0), t], -1).reshape(-1, 2)
    n = len(uv)
    ext = np.concatenate([uv - [1, 0], uv, uv + [1, 0]])
    tri = Delaunay(ext).simplices
    cen = ext[tri].mean(1)[:, 0]
    tri = tri[(cen >= 0) & (cen < 1)]
    e1 = ext[tri[:, 1]] - ext[tri[:, 0]]
    e2 = ext[tri[:, 2]] - ext[tri[:, 0]]
    neg = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    tri[neg] = tri[neg][:, [0, 2, 1]]
    F = tri % n
    return cylinder_xyz(uv, radius, length), F, uv


def stretch(V, radial=1.2, axial=0.9):
    return V * np.array([radial, radial, axial])


def heart(frame: int):
    import trimesh

    m = trimesh.load(
        str(HEART / f"patient1_LV_ENDOCARDIAL_{frame:03d}.obj"), process=False, force="mesh"
    )
    return np.asarray(m.vertices), np.asarray(m.faces)


def grid_patch(n, height, flip=False):
    """A curved square patch `(V, F)` over the n x n grid of [0, 1]^2 (z = `height(x, y)`), every
    cell cut along one diagonal (`flip`: the other one); the cells at two corners are boundary
    ears, which `MeshSurface` keeps at its corners."""
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    P = np.c_[x.ravel(), y.ravel()]
    F = []
    for j in range(n - 1):
        for i in range(n - 1):
            a, b, c, d = j * n + i, j * n + i + 1, (j + 1) * n + i, (j + 1) * n + i + 1
            F += [[a, b, c], [b, d, c]] if flip else [[a, b, d], [a, d, c]]
    return np.c_[P, height(P[:, 0], P[:, 1])], np.asarray(F)
