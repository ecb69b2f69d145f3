"""Matrix-free preconditioned conjugate gradients for the relaxation's normal equations.

Hand-written (the algorithm notes, Numerical choices: lineax `CG` returns NaN on large float32 systems;
this one has no breakdown guard that scales with the system size). Unknowns
are (ns, nt, 2) fields; the preconditioner is the inverse of the 2x2 diagonal
blocks of the normal matrix (block Jacobi).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from .._util.arrays import device_array
from .._util.linalg import inv2


def _dot(a, b):
    return jnp.sum(a * b)


def block_apply(Minv, r):
    """Apply (..., 2, 2) blocks to (..., 2) vectors."""
    return jnp.einsum("...ij,...j->...i", Minv, r)


def pcg(matvec, b, Minv, x0=None, rtol=1e-5, max_steps=200, project=None):
    """Solve `A x = b` (A symmetric positive definite, given by `matvec`) by block-Jacobi PCG.

    **Arguments:** `matvec` (fields -> fields), `b` (..., 2), `Minv` (..., 2, 2)
    inverse diagonal blocks, `x0` start (default 0), `rtol` on `|r| / |b|`,
    `max_steps` iterations at most (fixed shapes: jit/vmap friendly), `project`
    an optional orthogonal projector onto a subspace of linear constraints:
    then `P A P x = P b` is solved for `x = P x` (projected CG).

    **Returns:** `(x, steps, relative_residual)`.
    """
    P = (lambda v: v) if project is None else project
    if project is not None:
        mv = matvec
        matvec = lambda v: P(mv(P(v)))  # noqa: E731
        b = P(b)
    x = jnp.zeros_like(b) if x0 is None else P(x0)
    r = b - matvec(x) if x0 is not None else b
    z = P(block_apply(Minv, r))
    p = z
    rz = _dot(r, z)
    bnorm = jnp.sqrt(_dot(b, b))
    tiny = jnp.finfo(b.dtype).tiny
    thresh = rtol * bnorm

    # Breakdown: a search direction whose curvature is at rounding level (the cosine between
    # p and A p below 1000 eps; an SPD system would need a condition number above ~1e8 in
    # float32 for that, these have 1e4 to 1e7). It is numerically in a null space (held unknowns, the projected-out
    # ring rotation, leaked by rounding) and a step along it would be arbitrary: CG stops.
    flat = 1e3 * jnp.finfo(b.dtype).eps

    # In finite precision the residual stalls at the attainable accuracy (about 1e-5 of |b| in
    # float32 for these systems) and further steps drift: the best iterate is returned.
    def cond(state):
        k, broke, rnorm = state[5], state[6], state[7]
        return (k < max_steps) & (rnorm > thresh) & ~broke

    def body(state):
        x, r, z, p, rz, k, _, _, x_best, r_best = state
        Ap = matvec(p)
        pAp = _dot(p, Ap)
        broke = (pAp <= flat * jnp.sqrt(_dot(p, p) * _dot(Ap, Ap))) | (pAp <= tiny)
        alpha = jnp.where(broke, 0.0, rz / jnp.where(broke, 1.0, pAp))
        x = x + alpha * p
        r = P(r - alpha * Ap)  # re-projected: rounding must not leave an unreducible residue
        z = P(block_apply(Minv, r))
        rz_new = _dot(r, z)
        beta = jnp.where(rz > tiny, rz_new / jnp.where(rz > tiny, rz, 1.0), 0.0)
        p = z + beta * p
        rnorm = jnp.sqrt(_dot(r, r))
        better = rnorm < r_best
        x_best = jnp.where(better, x, x_best)
        r_best = jnp.where(better, rnorm, r_best)
        return x, r, z, p, rz_new, k + 1, broke, rnorm, x_best, r_best

    r0 = jnp.sqrt(_dot(r, r))
    init = (x, r, z, p, rz, device_array(0), device_array(False), r0, x, r0)
    *_, k, _, _, x, rbest = lax.while_loop(cond, body, init)
    rel = rbest / jnp.where(bnorm > 0, bnorm, 1.0)
    return x, k, rel


def invert_blocks(D):
    """Inverse of (..., 2, 2) SPD blocks; a singular block gets the identity instead."""
    det = D[..., 0, 0] * D[..., 1, 1] - D[..., 0, 1] * D[..., 1, 0]
    tr = D[..., 0, 0] + D[..., 1, 1]
    ok = det > 1e-12 * tr * tr + jnp.finfo(D.dtype).tiny
    eye = jnp.broadcast_to(jnp.eye(2, dtype=D.dtype), D.shape)
    return jnp.where(ok[..., None, None], inv2(jnp.where(ok[..., None, None], D, eye)), eye)


def dense_matrix(linear_fn, shape, dtype):
    """Dense matrix of a linear map from fields of `shape` to any pytree of arrays (rows stacked).

    For tests and small grids only (one JVP per unknown).
    """
    n = 1
    for s in shape:
        n *= s
    basis = jnp.eye(n, dtype=dtype).reshape((n,) + tuple(shape))

    def column(e):
        out = linear_fn(e)
        return jnp.concatenate([jnp.ravel(o) for o in jax.tree_util.tree_leaves(out)])

    return jax.vmap(column)(basis).T
