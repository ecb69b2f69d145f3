"""Point location in the parameter domain: adaptive bucket grid vs matplotlib's trifinder."""

import jax
import jax.numpy as jnp
import matplotlib.tri as mtri
import numpy as np
import pytest
from scipy.spatial import Delaunay

from jaxstrain._mesh._locate import _point_triangle_distance, build_grid, locate_points


def jittered_square(n=20, seed=0, jitter=0.3):
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    uv = np.stack([u, v], -1).reshape(-1, 2)
    inner = (uv > 0).all(1) & (uv < 1).all(1)
    uv[inner] += rng.uniform(-jitter, jitter, (inner.sum(), 2)) / (n - 1)
    F = Delaunay(uv).simplices
    e1, e2 = uv[F[:, 1]] - uv[F[:, 0]], uv[F[:, 2]] - uv[F[:, 0]]
    neg = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    F[neg] = F[neg][:, [0, 2, 1]]
    return uv, F


def _check_against_trifinder(uv, F, q, grid):
    tri, bary, inside = locate_points(grid, q)
    tri, bary, inside = np.asarray(tri), np.asarray(bary), np.asarray(inside)
    ref = mtri.Triangulation(uv[:, 0], uv[:, 1], F).get_trifinder()(q[:, 0], q[:, 1])
    assert np.all(inside == (ref >= 0))
    # same triangle, or (on a shared edge) another one that also contains the point
    same = tri[inside] == ref[inside]
    assert same.mean() > 0.999
    assert bary[inside].min() > -1e-5
    np.testing.assert_allclose(bary.sum(-1), 1.0, atol=1e-5)
    rebuilt = np.einsum("qk,qkd->qd", bary, uv[F[tri]])
    np.testing.assert_allclose(rebuilt, q, atol=1e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_matches_trifinder_random_queries(seed):
    uv, F = jittered_square(24, seed)
    grid = build_grid(uv[F])
    q = np.random.default_rng(10 + seed).uniform(0, 1, (4000, 2))
    _check_against_trifinder(uv, F, q, grid)


def test_crowded_triangles_refined_leaves():
    """A cluster of tiny triangles (like a harmonic map's LV apex) stays cheap to query."""
    uv, F = jittered_square(12, 0)
    rng = np.random.default_rng(3)
    dense = 0.4 + 0.02 * rng.uniform(size=(600, 2))
    uv = np.concatenate([uv, dense])
    F = Delaunay(uv).simplices
    e1, e2 = uv[F[:, 1]] - uv[F[:, 0]], uv[F[:, 2]] - uv[F[:, 0]]
    neg = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    F[neg] = F[neg][:, [0, 2, 1]]
    grid = build_grid(uv[F])
    assert grid.bucket_size < 60  # a flat sqrt(#F) grid would put ~all 1200 in one bucket
    q = np.concatenate([rng.uniform(size=(2000, 2)), 0.4 + 0.02 * rng.uniform(size=(2000, 2))])
    _check_against_trifinder(uv, F, q, grid)


def test_outside_cover_is_flagged_and_nearest():
    """A disk-shaped cover inside the square: outside queries get the nearest triangle."""
    ang = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    ring = 0.5 + 0.3 * np.stack([np.cos(ang), np.sin(ang)], 1)
    uv = np.concatenate([[[0.5, 0.5]], ring])
    F = np.stack([np.zeros(40, int), 1 + np.arange(40), 1 + (np.arange(40) + 1) % 40], 1)
    grid = build_grid(uv[F])
    q = np.random.default_rng(0).uniform(-0.2, 1.2, (3000, 2))
    tri, bary, inside = (np.asarray(a) for a in locate_points(grid, q))
    r = np.linalg.norm(q - 0.5, axis=1)
    inner_poly = 0.3 * np.cos(np.pi / 40)
    assert np.all(inside[r < inner_poly - 1e-4])
    assert not np.any(inside[r > 0.3 + 1e-4])
    # outside: the chosen triangle is a nearest one (brute force over all triangles)
    D = np.asarray(
        jax.vmap(lambda p: _point_triangle_distance(p, jnp.asarray(uv[F])))(jnp.asarray(q))
    )
    got = D[np.arange(len(q)), tri]
    excess = (got - D.min(1))[~inside]
    # the nearest candidate of the query's leaf: nearest up to about one leaf size
    assert np.mean(excess < 1e-6) > 0.97 and excess.max() < 1.0 / grid.resolution
    # linear extrapolation reproduces the query point
    np.testing.assert_allclose(np.einsum("qk,qkd->qd", bary, uv[F[tri]]), q, atol=1e-5)


def test_resolution_argument_and_errors():
    uv, F = jittered_square(10, 0)
    grid = build_grid(uv[F], resolution=3)
    assert grid.resolution == 3
    q = np.random.default_rng(0).uniform(size=(500, 2))
    _check_against_trifinder(uv, F, q, grid)
    with pytest.raises(ValueError, match="resolution"):
        build_grid(uv[F], resolution=0)


def test_jit_and_batch_shapes():
    import equinox as eqx

    uv, F = jittered_square(8, 0)
    grid = build_grid(uv[F])
    q = jnp.asarray(np.random.default_rng(0).uniform(size=(3, 5, 2)))
    tri, bary, inside = eqx.filter_jit(locate_points)(grid, q)
    assert tri.shape == (3, 5) and bary.shape == (3, 5, 3) and inside.shape == (3, 5)
