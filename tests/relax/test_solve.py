"""Block-Jacobi PCG on fields, projected CG, dense assembly."""

import jax.numpy as jnp
import numpy as np

from jaxstrain._relax._pcg import dense_matrix, invert_blocks, pcg


def _spd(n, seed=0):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def test_pcg_matches_numpy_solve():
    A = _spd(24)
    b = np.random.default_rng(1).normal(size=(3, 4, 2))
    Aj = jnp.asarray(A, jnp.float32)

    def mv(x):
        return (Aj @ x.reshape(-1)).reshape(x.shape)

    D = A.reshape(12, 2, 12, 2)[np.arange(12), :, np.arange(12), :].reshape(3, 4, 2, 2)
    x, steps, rel = pcg(mv, jnp.asarray(b, jnp.float32), invert_blocks(jnp.asarray(D, jnp.float32)), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(x).ravel(), np.linalg.solve(A, b.ravel()), rtol=1e-4, atol=1e-5)
    assert 0 < int(steps) <= 24 and float(rel) < 1e-5


def test_projected_pcg_solves_constrained_problem():
    A = _spd(8, seed=3)
    b = np.random.default_rng(4).normal(size=(2, 2, 2))
    # constraint: the sum of the s-components is zero
    Z = np.zeros(8)
    Z[0::2] = 1 / 2
    P = np.eye(8) - np.outer(Z, Z)

    def proj(x):
        return (jnp.asarray(P, x.dtype) @ x.reshape(-1)).reshape(x.shape)

    def mv(x):
        return (jnp.asarray(A, x.dtype) @ x.reshape(-1)).reshape(x.shape)

    eye = jnp.broadcast_to(jnp.eye(2), (2, 2, 2, 2))
    x, _, _ = pcg(mv, jnp.asarray(b), eye, rtol=1e-8, project=proj)
    x = np.asarray(x).ravel()
    assert abs(x[0::2].sum()) < 1e-5
    # optimality: P (A x - b) = 0
    np.testing.assert_allclose(P @ (A @ x - b.ravel()), 0, atol=1e-4)


def test_dense_matrix_of_linear_map():
    M = np.arange(12.0).reshape(6, 2) - 3

    A = np.asarray(dense_matrix(lambda d: jnp.asarray(M) @ d.reshape(-1), (1, 1, 2), jnp.float32))
    np.testing.assert_allclose(A, M)
