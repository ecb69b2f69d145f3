"""Closed-form small linear algebra: values against NumPy, finite gradients at the identity."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from jaxstrain._util import linalg as la
from tests.conftest import tol


def _rng():
    return np.random.default_rng(0)


def test_safe_functions_are_finite_at_zero():
    assert float(la.safe_sqrt(0.0)) == 0.0
    assert float(jax.grad(la.safe_sqrt)(0.0)) == 0.0
    g = jax.grad(lambda v: la.safe_norm(v))(jnp.zeros(3))
    assert np.all(np.isfinite(g))
    assert np.all(np.asarray(la.normalize(jnp.zeros(3))) == 0.0)
    ga = jax.grad(lambda x: la.safe_atan2(x[0], x[1]))(jnp.zeros(2))
    assert np.all(np.isfinite(ga))
    np.testing.assert_allclose(la.safe_atan2(1.0, -1.0), np.arctan2(1.0, -1.0), rtol=1e-6)


def test_det_inv_adj_match_numpy(precision):
    rng = _rng()
    A2 = rng.normal(size=(50, 2, 2)) + 3 * np.eye(2)
    A3 = rng.normal(size=(50, 3, 3)) + 3 * np.eye(3)
    t = tol(precision, 1e-4, 1e-11)
    np.testing.assert_allclose(la.det2(jnp.asarray(A2)), np.linalg.det(A2), rtol=t)
    np.testing.assert_allclose(la.inv2(jnp.asarray(A2)), np.linalg.inv(A2), rtol=t, atol=t)
    np.testing.assert_allclose(la.det3(jnp.asarray(A3)), np.linalg.det(A3), rtol=t)
    np.testing.assert_allclose(la.inv3(jnp.asarray(A3)), np.linalg.inv(A3), rtol=t, atol=t)
    np.testing.assert_allclose(
        np.asarray(la.adj3(jnp.asarray(A3))) @ A3,
        np.linalg.det(A3)[:, None, None] * np.eye(3),
        atol=t * 100,
    )


def test_polar2_matches_svd(precision):
    rng = _rng()
    F = rng.normal(size=(100, 2, 2)) * 0.3 + np.eye(2)
    F = F[np.linalg.det(F) > 0.05]
    R, U = la.polar2(jnp.asarray(F))
    u, s, vt = np.linalg.svd(F)
    t = tol(precision, 1e-4, 1e-10)
    np.testing.assert_allclose(R, u @ vt, atol=t)
    np.testing.assert_allclose(U, np.swapaxes(vt, 1, 2) @ (s[:, :, None] * vt), atol=t)
    np.testing.assert_allclose(np.asarray(R) @ np.asarray(U), F, atol=t)


def test_sym_eig2_sorted_and_correct(precision):
    rng = _rng()
    M = rng.normal(size=(200, 2, 2))
    M = 0.5 * (M + np.swapaxes(M, 1, 2))
    w1, w2, v1 = la.sym_eig2(jnp.asarray(M))
    w = np.linalg.eigvalsh(M)
    t = tol(precision, 1e-5, 1e-12)
    assert np.all(np.asarray(w1) >= np.asarray(w2))
    np.testing.assert_allclose(w1, w[:, 1], atol=t)
    np.testing.assert_allclose(w2, w[:, 0], atol=t)
    v1 = np.asarray(v1)
    np.testing.assert_allclose(np.linalg.norm(v1, axis=-1), 1.0, atol=t)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", M, v1), np.asarray(w1)[:, None] * v1, atol=10 * t)


def test_sym_eig2_repeated_eigenvalue_has_finite_gradient():
    def f(x):
        M = jnp.array([[1.0 + x[0], x[1]], [x[1], 1.0 + x[2]]])
        w1, w2, v1 = la.sym_eig2(M)
        return w1 * w1 + w2 * w2 + jnp.sum(v1)

    g = jax.grad(f)(jnp.zeros(3))
    assert np.all(np.isfinite(g))


def test_polar3_rotation(precision):
    rng = _rng()
    H = rng.normal(size=(100, 3, 3)) * 0.4 + np.eye(3)
    H = H[np.linalg.det(H) > 0.05]
    R = np.asarray(la.polar3(jnp.asarray(H), iterations=10))
    u, _, vt = np.linalg.svd(H)
    t = tol(precision, 1e-4, 1e-10)
    np.testing.assert_allclose(R, u @ vt, atol=t)
    np.testing.assert_allclose(np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=t)


def test_polar3_gradient_finite_at_identity_and_matches_fd():
    with jax.enable_x64(True):
        g = jax.grad(lambda H: jnp.sum(la.polar3(H) * jnp.arange(9.0).reshape(3, 3)))(jnp.eye(3))
        assert np.all(np.isfinite(g))
        H0 = jnp.asarray(np.eye(3) + 0.2 * _rng().normal(size=(3, 3)))
        check_grads(lambda H: la.polar3(H, iterations=12), (H0,), order=1, modes=["rev"], atol=1e-5)


def test_lstsq_map2_recovers_map(precision):
    rng = _rng()
    Fm = rng.normal(size=(10, 2, 2)) + np.eye(2)
    X = rng.normal(size=(10, 8, 2))
    Y = np.einsum("nij,nkj->nki", Fm, X)
    t = tol(precision, 1e-4, 1e-10)
    np.testing.assert_allclose(la.lstsq_map2(jnp.asarray(X), jnp.asarray(Y)), Fm, atol=t)
    w = rng.uniform(0.5, 2, size=(10, 8))
    np.testing.assert_allclose(la.lstsq_map2(jnp.asarray(X), jnp.asarray(Y), jnp.asarray(w)), Fm, atol=t)


@pytest.mark.parametrize("fn", [la.det2, la.inv2, lambda A: la.polar2(A)[1]])
def test_batch_shapes(fn):
    A = jnp.broadcast_to(jnp.eye(2) * 2.0, (4, 5, 2, 2))
    out = fn(A)
    assert out.shape[:2] == (4, 5)
