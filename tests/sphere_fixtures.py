"""Closed meshes shared by the sphere-domain tests: icospheres, an ellipsoid, a star, a Fibonacci
hull, the LV endocardium with its two valve holes capped."""

from __future__ import annotations

import numpy as np

from tests.mesh_fixtures import heart


def icosphere(subdivisions):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def star(subdivisions, amplitude=0.3, lobes=6):
    """Paper Fig. 1 style star: radius 1 + a cos(k theta) sin(polar angle) on an icosphere."""
    V, F = icosphere(subdivisions)
    th = np.arctan2(V[:, 1], V[:, 0])
    r = 1 + amplitude * np.cos(lobes * th) * np.sqrt(1 - V[:, 2] ** 2)
    return V * r[:, None], F


def ellipsoid(subdivisions, axes=(1.0, 2.0, 4.0)):
    V, F = icosphere(subdivisions)
    return V * np.asarray(axes), F


def uv_sphere(count=(32, 32)):
    import trimesh

    m = trimesh.creation.uv_sphere(count=list(count))
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def fibonacci_sphere(n_points):
    """A closed sphere mesh of `2 n - 4` faces: convex hull of a Fibonacci point set."""
    import trimesh

    i = np.arange(n_points) + 0.5
    z = 1 - 2 * i / n_points
    r = np.sqrt(1 - z * z)
    th = np.pi * (1 + 5**0.5) * i
    P = np.stack([r * np.cos(th), r * np.sin(th), z], axis=1)
    m = trimesh.convex.convex_hull(P)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def load_lv(frame=0):
    V, F = heart(frame)
    return np.asarray(V, float), np.asarray(F, np.int64)


def capped_lv(upsample=0, frame=0):
    import igl

    from jaxstrain._mesh._closed import cap_holes

    V, F = cap_holes(*load_lv(frame))
    if upsample:
        V, F = igl.upsample(V, F, upsample)
    return V, F


def torus(n=16, m=8):
    import trimesh

    t = trimesh.creation.torus(major_radius=2.0, minor_radius=0.5, major_sections=n, minor_sections=m)
    return np.asarray(t.vertices), np.asarray(t.faces, np.int64)


def random_directions(n, seed=0):
    P = np.random.default_rng(seed).normal(size=(n, 3))
    return P / np.linalg.norm(P, axis=1, keepdims=True)


def chiral(U, twist=1.2):
    """A shape with no symmetry and no mirror symmetry: an ellipsoid with an off-centre bump,
    its cross-sections turned by up to `twist` radians along its long axis (a twist)."""
    X = U * [1.0, 1.6, 2.6]
    X = X * (1 + 0.2 * np.exp(-4 * np.sum((U - [0.6, 0.5, 0.3]) ** 2, axis=1)))[:, None]
    a = twist * X[:, 2] / 2.6
    c, s = np.cos(a), np.sin(a)
    return np.c_[c * X[:, 0] - s * X[:, 1], s * X[:, 0] + c * X[:, 1], X[:, 2]]


def chiral_pair():
    """`((A, F), (B, F2))`: the chiral shape on an icosphere and on a UV sphere (another meshing)."""
    Vi, Fi = icosphere(3)
    Vu, Fu = uv_sphere((32, 24))
    A = chiral(Vi / np.linalg.norm(Vi, axis=1, keepdims=True))
    B = chiral(Vu / np.linalg.norm(Vu, axis=1, keepdims=True))
    return (A, Fi), (B, Fu)
