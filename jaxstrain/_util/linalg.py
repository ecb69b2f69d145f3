"""Closed-form small linear algebra with finite gradients everywhere.

Batched `jnp.linalg.svd` / `eigh` are slow on CPU for tiny matrices and their
vector outputs have NaN gradients at repeated singular/eigen values (the
identity map is the most common input). Everything here is closed form, works
over any leading batch shape and is safe to differentiate at the identity.
"""

from __future__ import annotations

import jax.numpy as jnp


def safe_sqrt(x):
    """`sqrt(max(x, 0))` whose gradient is 0 (not inf/NaN) at 0 ("double where").

    The inner guard is `max(x, tiny)`, not `where(x > 0, x, 1)`: XLA may compute `x` twice in
    two fusions with different roundings, and where the two tests of `x > 0` disagreed the old
    form returned `sqrt(1) = 1` for an `x` of 0 (measured at XLA optimisation level 0: principal
    strain E1 = 0.9999998 at an exactly isotropic grid point of an identity map, E2 ~ 1e-7).
    Now such a disagreement gives `sqrt(tiny)`, 1e-19 in float32."""
    tiny = jnp.finfo(jnp.result_type(x, float)).tiny
    return jnp.where(x > 0, jnp.sqrt(jnp.maximum(x, tiny)), 0.0)


def safe_norm(v, axis=-1, keepdims=False):
    """Euclidean norm with a finite (zero) gradient at the zero vector."""
    return safe_sqrt(jnp.sum(v * v, axis=axis, keepdims=keepdims))


def normalize(v, axis=-1):
    """Unit vector along `axis`; a zero vector stays zero (no NaN)."""
    n = safe_norm(v, axis=axis, keepdims=True)
    return v / jnp.where(n > 0, n, 1.0)


def safe_atan2(y, x):
    """`arctan2` with a finite gradient at (0, 0), where it returns 0."""
    zero = (x == 0) & (y == 0)
    return jnp.where(zero, 0.0, jnp.arctan2(jnp.where(zero, 0.0, y), jnp.where(zero, 1.0, x)))


def half_angle(y, x):
    """`(cos t, sin t)` with `t = atan2(y, x) / 2` in [-pi/2, pi/2], without trigonometry.

    The unit vector along `(r + x, y)` (`r = |(x, y)|`), or along
    `(|y|, sign(y) (r - x))` for `x < 0` (the same direction, without the
    cancellation): two square roots instead of `atan2`, `cos` and `sin`, which on
    XLA CPU are scalar library calls (measured: they were 90% of the time of
    `strain_from_F` at 10^6 points). `(1, 0)` at `(0, 0)`, with finite gradients.
    """
    r = safe_sqrt(x * x + y * y)
    right = x >= 0
    u = jnp.where(right, r + x, jnp.abs(y))
    v = jnp.where(right, y, jnp.where(y >= 0, r - x, x - r))
    n = safe_sqrt(u * u + v * v)
    nz = n > 0
    inv = 1.0 / jnp.where(nz, n, 1.0)
    return jnp.where(nz, u * inv, 1.0), jnp.where(nz, v * inv, 0.0)


def det2(A):
    """Determinant of (..., 2, 2)."""
    return A[..., 0, 0] * A[..., 1, 1] - A[..., 0, 1] * A[..., 1, 0]


def inv2(A):
    """Inverse of (..., 2, 2) by the adjugate (no pivoting; caller checks det)."""
    d = det2(A)
    adj = jnp.stack(
        [
            jnp.stack([A[..., 1, 1], -A[..., 0, 1]], axis=-1),
            jnp.stack([-A[..., 1, 0], A[..., 0, 0]], axis=-1),
        ],
        axis=-2,
    )
    return adj / d[..., None, None]


def det3(A):
    """Determinant of (..., 3, 3)."""
    return jnp.einsum("...i,...i->...", A[..., 0, :], jnp.cross(A[..., 1, :], A[..., 2, :]))


def adj3(A):
    """Adjugate (transpose of the cofactor matrix) of (..., 3, 3): `A @ adj3(A) = det(A) I`."""
    r0, r1, r2 = A[..., 0, :], A[..., 1, :], A[..., 2, :]
    cof = jnp.stack([jnp.cross(r1, r2), jnp.cross(r2, r0), jnp.cross(r0, r1)], axis=-2)
    return jnp.swapaxes(cof, -1, -2)


def inv3(A):
    """Inverse of (..., 3, 3) by the adjugate."""
    return adj3(A) / det3(A)[..., None, None]


def rotation2(angle):
    """2x2 rotation matrices (..., 2, 2) for angles (...)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([jnp.stack([c, -s], -1), jnp.stack([s, c], -1)], -2)


def polar_angle2(F):
    """Angle of the rotation factor R of the polar decomposition F = R U, for (..., 2, 2).

    Closed form: for det F > 0, R is the rotation by atan2(F10 - F01, F00 + F11).
    Smooth (finite gradient) wherever F + cof(F) != 0, which includes the identity.
    """
    return safe_atan2(F[..., 1, 0] - F[..., 0, 1], F[..., 0, 0] + F[..., 1, 1])


def polar2(F):
    """Polar decomposition F = R U of (..., 2, 2), closed form. Returns (R, U)."""
    R = rotation2(polar_angle2(F))
    U = jnp.swapaxes(R, -1, -2) @ F
    U = 0.5 * (U + jnp.swapaxes(U, -1, -2))
    return R, U


def sym_eig2(M):
    """Eigen-decomposition of symmetric (..., 2, 2), closed form and gradient safe.

    **Returns:** `(w1, w2, v1)` with `w1 >= w2` and `v1` (..., 2) the unit
    eigenvector of `w1` (the second is its 90-degree rotation `(-v1_y, v1_x)`).
    At a repeated eigenvalue `v1` is `(1, 0)` (any direction is an eigenvector);
    gradients stay finite there.
    """
    a, b, c = M[..., 0, 0], 0.5 * (M[..., 0, 1] + M[..., 1, 0]), M[..., 1, 1]
    mean = 0.5 * (a + c)
    half = 0.5 * (a - c)
    r = safe_sqrt(half * half + b * b)
    v1 = jnp.stack(half_angle(b, half), axis=-1)
    return mean + r, mean - r, v1


def perp2(v):
    """Rotate (..., 2) vectors by +90 degrees."""
    return jnp.stack([-v[..., 1], v[..., 0]], axis=-1)


def polar3(H, iterations: int = 10):
    """Rotation factor of the polar decomposition of (..., 3, 3) with det > 0.

    Scaled Newton iteration `X <- (z X + X^{-T} / z) / 2` with the determinant
    scaling `z = |det X|^{-1/3}`, adjugate inverses, a fixed number of
    iterations (so it is jit/vmap/grad friendly). Converges quadratically for
    well-conditioned `H`; callers make `H` full rank and proper (det > 0).
    Singular values of 10^-3 relative need about 8 iterations.
    """
    X = H
    for _ in range(iterations):
        d = det3(X)
        d = jnp.where(jnp.abs(d) > 0, d, 1.0)
        z = jnp.abs(d) ** (-1.0 / 3.0)
        Xinv_T = jnp.swapaxes(adj3(X), -1, -2) / d[..., None, None]
        X = 0.5 * (z[..., None, None] * X + Xinv_T / z[..., None, None])
    return X


def lstsq_map2(X, Y, weights=None):
    """Least-squares 2x2 map `F = argmin sum_k w_k |F x_k - y_k|^2`.

    **Arguments:** `X`, `Y` (..., K, 2) source and target vectors; `weights` (..., K) or None.

    **Returns:** `F` (..., 2, 2) = (sum w y x^T)(sum w x x^T)^{-1}.
    """
    if weights is None:
        YX = jnp.einsum("...ki,...kj->...ij", Y, X)
        XX = jnp.einsum("...ki,...kj->...ij", X, X)
    else:
        YX = jnp.einsum("...k,...ki,...kj->...ij", weights, Y, X)
        XX = jnp.einsum("...k,...ki,...kj->...ij", weights, X, X)
    return YX @ inv2(XX)
