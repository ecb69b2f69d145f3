"""Point location on the sphere (`_mesh._sphere_locate`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxstrain._mesh._sphere_param import sphere_parameterization
from jaxstrain._surfaces._sphere_locate import (
    brute_force_locate,
    build_sphere_locator,
    interpolate,
    locate_sphere,
)
from tests.sphere_fixtures import capped_lv, icosphere, random_directions, star


@pytest.fixture(scope="module")
def lv_map():
    V, F = capped_lv(1)
    return V, F, sphere_parameterization(V, F)


@pytest.fixture(scope="module")
def star_map():
    V, F = star(4)
    return V, F, sphere_parameterization(V, F)


@pytest.mark.parametrize("which", ["lv", "star"])
def test_agrees_with_brute_force(which, lv_map, star_map):
    V, F, X = lv_map if which == "lv" else star_map
    loc = build_sphere_locator(X, F)
    P = random_directions(1500)
    face, bary, inside = (np.asarray(a) for a in locate_sphere(loc, P))
    f_ref, b_ref = brute_force_locate(X, F, P)
    assert inside.all()
    assert np.mean(face == f_ref) == 1.0
    assert np.abs(bary - b_ref).max() < 5e-5  # float32 queries against a float64 search
    assert np.all(bary > -1e-5)
    # the barycentric point is the central projection of P onto the chord plane
    q = np.einsum("nk,nkj->nj", bary, X[F[face]])
    assert np.abs(np.cross(q, P)).max() < 1e-5


def test_interpolation_is_continuous_across_edges(lv_map):
    V, F, X = lv_map
    loc = build_sphere_locator(X, F)
    rng = np.random.default_rng(1)
    e = F[rng.integers(0, len(F), 1000)][:, :2]
    t = rng.uniform(0.05, 0.95, size=(len(e), 1))
    # points on the geodesic edges: the chord points, normalised
    P = (1 - t) * X[e[:, 0]] + t * X[e[:, 1]]
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    face, bary, inside = locate_sphere(loc, P)
    got = np.asarray(interpolate(F, V, face, bary))
    # on the chord either adjacent triangle gives the same point: linear along the 3D edge
    want = (1 - t) * V[e[:, 0]] + t * V[e[:, 1]]
    assert np.asarray(inside).all()
    scale = np.ptp(V, axis=0).max()
    assert np.abs(got - want).max() < 1e-5 * scale
    # at the vertices: the vertex itself
    face, bary, _ = locate_sphere(loc, X)
    assert np.abs(np.asarray(interpolate(F, V, face, bary)) - V).max() < 1e-5 * scale


def test_jit_vmap_and_batch_shapes(star_map):
    V, F, X = star_map
    loc = build_sphere_locator(X, F)
    P = random_directions(64, seed=2)
    face, bary, inside = locate_sphere(loc, P)
    f1, b1, i1 = jax.vmap(lambda p: locate_sphere(loc, p))(jnp.asarray(P, jnp.float32))
    assert np.array_equal(np.asarray(f1), np.asarray(face))
    assert np.allclose(np.asarray(b1), np.asarray(bary), atol=1e-6)
    f2, b2, _ = locate_sphere(loc, P.reshape(4, 16, 3))
    assert f2.shape == (4, 16) and b2.shape == (4, 16, 3)
    assert np.array_equal(np.asarray(f2).ravel(), np.asarray(face))
    # a point off the sphere is located by its direction
    f3, _, _ = locate_sphere(loc, 3.0 * P)
    assert np.array_equal(np.asarray(f3), np.asarray(face))


def _fan_sphere(valence=90):
    """An icosphere with one face split into a fan around an added vertex, then that vertex
    joined to a ring: a vertex of high valence (every incident triangle a candidate)."""
    import trimesh

    m = trimesh.creation.uv_sphere(count=[valence, 12])
    return np.asarray(m.vertices), np.asarray(m.faces, np.int64)


def test_high_valence_vertex_overflow_path():
    V, F = _fan_sphere(90)  # UV sphere: poles of valence 90
    X = V / np.linalg.norm(V, axis=1, keepdims=True)
    loc = build_sphere_locator(X, F)
    assert loc.max_bucket_size > loc.bucket_size  # the pole leaves overflow
    pole = X[np.argmax(X[:, 2])]
    rng = np.random.default_rng(3)
    # (a) a few points near the pole among many others: the compacted second pass
    near = pole + 0.01 * rng.normal(size=(50, 3))
    P = np.vstack([random_directions(1000, seed=4), near])
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    face, bary, inside = (np.asarray(a) for a in locate_sphere(loc, P))
    f_ref, _ = brute_force_locate(X, F, P)
    assert inside.all() and np.array_equal(face, f_ref)
    # (b) every point near the pole: more than the compacted batch holds, the full pass
    near = pole + 0.01 * rng.normal(size=(200, 3))
    near /= np.linalg.norm(near, axis=1, keepdims=True)
    face, _, inside = (np.asarray(a) for a in locate_sphere(loc, near))
    f_ref, _ = brute_force_locate(X, F, near)
    assert inside.all() and np.array_equal(face, f_ref)


def test_large_triangles_spanning_cube_faces():
    V, F = icosphere(0)  # 20 triangles of ~0.6 sr, each across cube faces
    X = V / np.linalg.norm(V, axis=1, keepdims=True)
    loc = build_sphere_locator(X, F)
    P = random_directions(3000, seed=5)
    face, _, inside = (np.asarray(a) for a in locate_sphere(loc, P))
    f_ref, _ = brute_force_locate(X, F, P)
    assert inside.all() and np.array_equal(face, f_ref)


def test_flipped_map_is_refused():
    V, F = icosphere(2)
    X = V.copy()
    X[0] = -X[0]
    with pytest.raises(ValueError, match="flipped"):
        build_sphere_locator(X, F)
    with pytest.raises(ValueError, match="unit vectors"):
        build_sphere_locator(2 * V, F)


def test_frames_of_one_template_share_shapes():
    # the locator's candidate lists depend on the map; padded, the bundled LV frames (one
    # template) give one shape each, so a compiled program taking a mesh is reused across frames
    # (unpadded, frame 0 had 6789 leaves and frame 8 more than 6889)
    shapes = set()
    for frame in (0, 8):
        V, F = capped_lv(frame=frame)
        loc = build_sphere_locator(sphere_parameterization(V, F), F)
        shapes.add(tuple(leaf.shape for leaf in jax.tree.leaves(loc)))
    assert len(shapes) == 1
