"""The paper's strain evaluator (Eq. 6–9): iterated Kabsch alignment, lifting, symmetric fit.

Faithful to the paper, with these deliberate deviations (each needed for a
correct or fast result):

1. **Direction of the fit.** Eq. 8 fits a symmetric matrix taking the deformed
   points to the reference points. Here the symmetric matrix `S` takes the
   aligned reference points to the deformed points, so that `F = S R` maps
   reference to deformed like every other evaluator (ALGORITHM.md §2).
2. **Column-vector Kabsch.** Eq. 6–7 write `A = [q]^T [q~] = U D V^T`,
   `R_a = U V^T` for row vectors; here `H = sum b a^T` and `R_a = polar(H)`,
   the same rotation for column vectors (`R_a a ~ b`).
3. **Normals in the alignment.** The sample points of a small circle are
   nearly coplanar, so their cross-covariance is nearly rank 2 and Kabsch's
   third axis is undetermined up to a reflection. The pair (reference normal,
   deformed normal) is added with the weight that makes the reference
   covariance isotropic. This fixes the reflection case, keeps `H` well
   conditioned, and lets the rotation come from a closed-form scaled Newton
   polar iteration instead of a batched SVD (10-30x faster, finite gradients
   at the identity; NUMERICS.md).
4. **Lifting.** Points are laid in the plane with their 3D length and the
   azimuth of their in-plane projection ("same length and proportional
   angle"); the fit, the re-alignment (Eq. 9 with three re-alignments) and
   the rotation `R_xyz` (deformed frame `(e1~, e2~, n~)` to `(x, y, z)`)
   follow the paper.
5. **The rotation part of F.** The paper reports only the symmetric tensor;
   `F = S R2` with `R2` the in-plane part of `R_a` between the two tangent
   frames, so that principal directions can be carried to the deformed surface.
"""

from __future__ import annotations

import jax.numpy as jnp

from ._linalg import inv3, polar2, polar3, safe_norm

REALIGNMENTS = 3


def _lift(v):
    """Lay 3D vectors (..., K, 3) in the xy plane with their 3D length and in-plane azimuth."""
    xy = v[..., :2]
    n2 = safe_norm(xy, keepdims=True)
    n3 = safe_norm(v, keepdims=True)
    return xy * (n3 / jnp.where(n2 > 0, n2, 1.0))


def _sym_fit(X, Y):
    """Symmetric 2x2 `S` minimising `sum |S x_k - y_k|^2` (3 unknowns, normal equations)."""
    x, y = X[..., 0], X[..., 1]
    zero = jnp.zeros_like(x)
    # rows of the design: [x, y, 0] . (s11, s12, s22) = Yx ; [0, x, y] . = Yy
    r1 = jnp.stack([x, y, zero], axis=-1)
    r2 = jnp.stack([zero, x, y], axis=-1)
    AtA = jnp.einsum("...ki,...kj->...ij", r1, r1) + jnp.einsum("...ki,...kj->...ij", r2, r2)
    Atb = jnp.einsum("...ki,...k->...i", r1, Y[..., 0]) + jnp.einsum("...ki,...k->...i", r2, Y[..., 1])
    s = jnp.einsum("...ij,...j->...i", inv3(AtA), Atb)
    return jnp.stack(
        [jnp.stack([s[..., 0], s[..., 1]], -1), jnp.stack([s[..., 1], s[..., 2]], -1)], -2
    )


def _embed3(S):
    """Symmetric 2x2 stretch as a 3x3 acting in the xy plane (z untouched)."""
    out = jnp.zeros(S.shape[:-2] + (3, 3), S.dtype)
    out = out.at[..., :2, :2].set(S)
    return out.at[..., 2, 2].set(1.0)


def paper_F(a, b, B, Bt, realignments: int = REALIGNMENTS, newton: int = 6):
    """Deformation gradient by the paper's method.

    **Arguments:** `a` (..., K, 3) reference edge vectors `q_k - p`; `b` (..., K, 3)
    deformed edge vectors `q~_k - p~`; `B`, `Bt` (..., 3, 2) orthonormal frames.

    **Returns:** `F` (..., 2, 2) from the reference frame to the deformed frame.
    """
    n = jnp.cross(B[..., 0], B[..., 1])
    nt = jnp.cross(Bt[..., 0], Bt[..., 1])
    Rxyz = jnp.stack([Bt[..., 0], Bt[..., 1], nt], axis=-2)  # rows: e1~, e2~, n~
    Y = _lift(jnp.einsum("...ij,...kj->...ki", Rxyz, b))
    S = jnp.broadcast_to(jnp.eye(2, dtype=a.dtype), a.shape[:-2] + (2, 2))
    Ra = jnp.broadcast_to(jnp.eye(3, dtype=a.dtype), a.shape[:-2] + (3, 3))
    for it in range(1 + realignments):
        if it == 0:
            a_scaled = a
        else:  # Eq. 9: pre-scale the reference points by the latest fit
            M = jnp.swapaxes(Rxyz @ Ra, -1, -2) @ _embed3(S) @ (Rxyz @ Ra)
            a_scaled = jnp.einsum("...ij,...kj->...ki", M, a)
        w = 0.5 * jnp.sum(a_scaled * a_scaled, axis=(-2, -1))
        H = jnp.einsum("...ki,...kj->...ij", b, a_scaled) + w[..., None, None] * (
            nt[..., :, None] * n[..., None, :]
        )
        Ra = polar3(H, iterations=newton)
        X = _lift(jnp.einsum("...ij,...jl,...kl->...ki", Rxyz, Ra, a))
        S = _sym_fit(X, Y)
    R2, _ = polar2(jnp.swapaxes(Bt, -1, -2) @ Ra @ B)
    return S @ R2
