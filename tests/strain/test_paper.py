"""The paper's evaluator (Eq. 6–9): exact on planar data, an independent SVD-based NumPy
implementation of the same steps, the effect of the re-alignments, gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain import shapes
from jaxstrain._strain._paper import paper_F
from tests.conftest import tol


def _random_frames(rng, n):
    M = rng.normal(size=(n, 3, 3))
    Q, _ = np.linalg.qr(M)
    Q = Q * np.sign(np.linalg.det(Q))[:, None, None]
    return Q[:, :, :2]


def _random_F(rng, n):
    F = np.eye(2) + 0.3 * rng.normal(size=(n, 2, 2))
    F[np.linalg.det(F) < 0.2] = np.eye(2)
    return F


def _circle(K, r=0.1):
    ang = 2 * np.pi * np.arange(K) / K
    return r * np.stack([np.cos(ang), np.sin(ang)], -1)


def test_exact_on_planar_circle(precision):
    """Circle in one plane mapped linearly into another: paper_F returns F exactly."""
    rng = np.random.default_rng(0)
    n = 50
    B, Bt, F = _random_frames(rng, n), _random_frames(rng, n), _random_F(rng, n)
    x = np.broadcast_to(_circle(8), (n, 8, 2))
    a = np.einsum("nij,nkj->nki", B, x)
    b = np.einsum("nij,njl,nkl->nki", Bt, F, x)
    got = paper_F(*(jnp.asarray(v) for v in (a, b, B, Bt)))
    np.testing.assert_allclose(got, F, atol=tol(precision, 2e-5, 1e-12))


def _lift(v):
    return v[:2] * np.linalg.norm(v) / np.linalg.norm(v[:2])


def _numpy_paper(a, b, B, Bt, realignments=3):
    """Eq. 6–9 as the algorithm notes (docs, Sec. 2) state them, with NumPy SVDs (one point)."""
    n, nt = np.cross(B[:, 0], B[:, 1]), np.cross(Bt[:, 0], Bt[:, 1])
    Rxyz = np.stack([Bt[:, 0], Bt[:, 1], nt])
    Y = np.array([_lift(Rxyz @ bk) for bk in b])
    a_s = a
    for _ in range(1 + realignments):
        w = 0.5 * np.sum(a_s**2)
        H = b.T @ a_s + w * np.outer(nt, n)  # Kabsch cross-covariance, normals added (deviation 3)
        U, _, Vt = np.linalg.svd(H)
        Ra = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
        X = np.array([_lift(Rxyz @ Ra @ ak) for ak in a])
        rows = np.concatenate([np.stack([X[:, 0], X[:, 1], 0 * X[:, 0]], -1),
                               np.stack([0 * X[:, 0], X[:, 0], X[:, 1]], -1)])
        s = np.linalg.lstsq(rows, np.concatenate([Y[:, 0], Y[:, 1]]), rcond=None)[0]
        S = np.array([[s[0], s[1]], [s[1], s[2]]])
        S3 = np.eye(3)
        S3[:2, :2] = S
        Q = Rxyz @ Ra
        a_s = (Q.T @ S3 @ Q @ a.T).T  # Eq. 9
    u, _, vt = np.linalg.svd(Bt.T @ Ra @ B)
    return S @ (u @ vt)


@pytest.mark.parametrize("realignments", [0, 3])
def test_matches_independent_numpy_implementation(realignments):
    with jax.enable_x64(True):
        ref, de = shapes.sphere(1.0), shapes.star_sphere(1.0, 0.25, 5)
        st = jnp.asarray(np.random.default_rng(4).uniform(0.15, 0.85, (8, 2)))
        p, q, pt, qt, B, Bt = js.sample_circle(ref, de, st, radius=0.1)
        a, b = np.asarray(q - p[:, None]), np.asarray(qt - pt[:, None])
        got = np.asarray(paper_F(jnp.asarray(a), jnp.asarray(b), B, Bt, realignments=realignments))
        for i in range(8):
            want = _numpy_paper(a[i], b[i], np.asarray(B[i]), np.asarray(Bt[i]), realignments)
            np.testing.assert_allclose(got[i], want, atol=1e-10)


def test_realignments_reduce_the_bias_of_anisotropic_samples():
    """Paper §4: one Kabsch step is biased when the samples are not isotropic; re-aligning
    with pre-scaled points (Eq. 9) reduces the bias, monotonically but only linearly
    (measured: a factor 1.3-5 after 3 re-alignments on random 8-point clouds, not
    always the paper's order of magnitude). The least-squares evaluator is exact here."""
    from jaxstrain._strain._evaluate import neighbors_F

    with jax.enable_x64(True):
        rng = np.random.default_rng(1)
        n = 40
        B, Bt = _random_frames(rng, n), _random_frames(rng, n)
        R = np.array([[np.cos(0.6), -np.sin(0.6)], [np.sin(0.6), np.cos(0.6)]])
        F = np.broadcast_to(R @ np.diag([1.2, 0.9]), (n, 2, 2))
        x = rng.normal(size=(n, 8, 2)) * [0.1, 0.07]  # anisotropic point clouds
        a = np.einsum("nij,nkj->nki", B, x)
        b = np.einsum("nij,njl,nkl->nki", Bt, F, x)
        args = [jnp.asarray(v) for v in (a, b, B, Bt)]
        err = [np.abs(np.asarray(paper_F(*args, realignments=k)) - F).max() for k in range(4)]
        assert np.all(np.diff(err) < 0), err
        assert err[3] < 0.5 * err[0], err
        np.testing.assert_allclose(neighbors_F(*args), F, atol=1e-12)


@pytest.mark.slow  # 25-80 s on 2 shared cores (durations of a full run)
def test_gradient_finite_at_identity():
    with jax.enable_x64(True):
        rng = np.random.default_rng(2)
        B = jnp.asarray(_random_frames(rng, 1)[0])
        a = jnp.asarray(np.einsum("ij,kj->ki", np.asarray(B), _circle(8)))

        def energy(b):
            F = paper_F(a, b, B, B)
            E = 0.5 * (F.T @ F - jnp.eye(2))
            return jnp.sum(E * E)

        g = jax.grad(energy)(a)
        assert np.all(np.isfinite(g))
        np.testing.assert_allclose(g, 0.0, atol=1e-12)
        g = jax.grad(lambda b: jnp.sum(paper_F(a, b, B, B)))(a)
        assert np.all(np.isfinite(g))


def test_paper_and_neighbors_differ_by_order_radius_squared():
    with jax.enable_x64(True):
        ref, de = shapes.sphere(1.0), shapes.ellipsoid(1.3, 0.8, 1.1)
        st = jnp.asarray(np.random.default_rng(3).uniform(0.2, 0.8, (6, 2)))
        d = []
        radii = np.array([0.08, 0.04, 0.02])
        for r in radii:
            fp = js.strain(ref, de, st, "paper", radius=r)
            fn = js.strain(ref, de, st, "neighbors", radius=r)
            d.append(float(jnp.abs(fp.E1 - fn.E1).max() + jnp.abs(fp.E2 - fn.E2).max()))
        slope = np.polyfit(np.log(radii), np.log(d), 1)[0]
        assert 1.7 < slope < 2.3, (d, slope)


def test_polar_newton_converges_to_svd_rotation_at_stretch_ratio_12(precision):
    """The default Newton count gives the SVD rotation to rounding for stretch ratios up to 12."""
    from jaxstrain._strain._paper import NEWTON, _polar3

    rng = np.random.default_rng(3)
    n = 2000
    dtype = np.float32 if precision == "float32" else np.float64
    R = _random_frames(rng, n)
    R = np.concatenate([R, np.cross(R[:, :, 0], R[:, :, 1])[:, :, None]], -1)
    V = np.concatenate([_random_frames(rng, n), np.zeros((n, 3, 1))], -1)
    V[:, :, 2] = np.cross(V[:, :, 0], V[:, :, 1])
    sig = np.exp(rng.uniform(np.log(1 / 3.46), np.log(3.46), size=(n, 3)))
    H = (R @ (V * sig[:, None, :]) @ np.swapaxes(V, 1, 2)).astype(dtype)
    Ht = tuple(tuple(jnp.asarray(H[:, i, j]) for j in range(3)) for i in range(3))
    got = jax.jit(lambda H: _polar3(H, NEWTON[np.dtype(dtype).itemsize]))(Ht)
    got = np.stack([np.stack([np.asarray(got[i][j]) for j in range(3)], -1) for i in range(3)], -2)
    assert np.abs(got - R).max() < tol(precision, 1e-6, 1e-13)
