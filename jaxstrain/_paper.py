"""The paper's strain evaluator (Eq. 6–9): iterated Kabsch alignment, lifting, symmetric fit.

Conventions: `F` maps the reference tangent plane (frame `B`: `e1` along
`df/ds`, `e2 = n x e1`) to the deformed one (frame `Bt`), like every other
evaluator; lengths in the surfaces' units, strains dimensionless.

Faithful to the paper, with these deliberate deviations (each needed for a
correct or fast result):

1. **Direction of the fit.** Eq. 8 fits a symmetric matrix taking the deformed
   points to the reference points. Here the symmetric matrix `S` takes the
   aligned reference points to the deformed points, so that `F = S R2` maps
   reference to deformed like every other evaluator (ALGORITHM.md §2).
2. **Column-vector Kabsch.** Eq. 6–7 write `A = [q]^T [q~] = U D V^T`,
   `R_a = U V^T` for row vectors; here `H = sum_k b_k a_k^T` and
   `R_a = polar(H)`, the same rotation for column vectors (`R_a a ~ b`).
3. **Normals in the alignment.** The sample points of a small circle are
   nearly coplanar, so their cross-covariance is nearly rank 2 and Kabsch's
   third axis is undetermined up to a reflection. The pair (reference normal,
   deformed normal) is added with weight `w = sum_k |a_k|^2 / 2`, which makes
   the reference covariance isotropic; `H` is then divided by `w` (the
   rotation is unchanged, the singular values come near the stretches). This
   fixes the reflection case and keeps `H` well conditioned.
4. **Polar decomposition without SVD.** `R_a` comes from a fixed number of
   scaled Newton steps (a rolled `lax.fori_loop`, like the re-alignment passes: unrolled,
   reverse mode compiled to a program of > 14 GB) (`X <- (z X + X^{-T}/z)/2`, `z = |det X|^{-1/3}`; 5 in
   float32, 6 in float64: converged to rounding for stretch ratios up to ~12)
   instead of a batched 3x3 SVD (10-30x faster on CPU, finite gradients at the
   identity; NUMERICS.md). Far beyond that ratio `R_a` is slightly inexact.
5. **Lifting.** Points are laid in the plane with their 3D length and the
   azimuth of their in-plane projection ("same length and proportional
   angle", with proportionality factor 1). `R_xyz` takes the deformed frame
   `(e1~, e2~, n~)` to `(x, y, z)`, as in the paper.
6. **Eq. 9 exactly as written.** Re-alignment `j` runs Kabsch on
   `R_a^T R_xyz^T S* R_xyz R_a q_k` with `S* = [[S, 0], [0, 1]]` (z untouched)
   and the *latest* `R_a`, `S`; the fit itself always lifts `R_xyz R_a q_k`
   (the unscaled points). Three re-alignments by default, as in the paper.
7. **The rotation part of F.** The paper reports only the symmetric tensor;
   `F = S R2` with `R2` the in-plane part of `R_a` between the two tangent
   frames (`polar2(Bt^T R_a B)`), so that principal directions can be carried
   to the deformed surface.
8. **Sample points** (in `jaxstrain.strain`, not here): "a circle projected
   onto the surface" is the tangent circle of radius `r` pulled back through
   the inverse Jacobian (first order), so `q_k` lie on the surface at distance
   `r + O(r^2)` from `p`; any symmetric sample set gives the same `O(r^2)` order.

Measured behaviour: on a planar circle mapped linearly the result is exact;
on curved surfaces it converges to the analytic strain at order 2 in `r`, and
differs from the least-squares `neighbors` evaluator by `O(r^2)` (tests). On
*anisotropic* sample sets (e.g. random points) one Kabsch step is biased and
the re-alignments remove the bias only linearly (factor ~0.8 per step), while
the least-squares fit is exact: prefer `neighbors` for irregular samples.

Everything is written component by component (tuples of (...) arrays,
elementwise ops only), which XLA fuses; batched 3x3 einsums were 2-5x slower.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax

from ._linalg import safe_atan2, safe_sqrt

REALIGNMENTS = 3
NEWTON = {4: 5, 8: 6}  # scaled Newton steps by float size: exact to rounding for stretch ratios up to ~12


# ---------------------------------------------------------------- component-wise 3-vectors and 3x3


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _matvec(M, v):
    return tuple(_dot(M[i], v) for i in range(3))


def _matmul(A, Bm):
    cols = [tuple(Bm[k][j] for k in range(3)) for j in range(3)]
    return tuple(tuple(_dot(A[i], cols[j]) for j in range(3)) for i in range(3))


def _transpose(M):
    return tuple(tuple(M[j][i] for j in range(3)) for i in range(3))


def _polar3(H, iterations):
    """Rotation factor of H (3x3 as nested tuples, det > 0) by scaled Newton, component-wise.

    `X <- (z X + X^{-T} / z) / 2`, `z = |det X|^{-1/3}`, `X^{-T} = cof(X) / det X`.
    """

    def step(_, X):
        cof = (_cross(X[1], X[2]), _cross(X[2], X[0]), _cross(X[0], X[1]))
        d = _dot(X[0], cof[0])
        d = jnp.where(d != 0, d, 1.0)
        z = jnp.cbrt(jnp.abs(d))  # 1/z = |det|^{1/3}
        a, c = 0.5 / z, 0.5 * z / d
        return tuple(tuple(a * X[i][j] + c * cof[i][j] for j in range(3)) for i in range(3))

    # a rolled loop, not unrolled: the reverse pass of 4 x 6 unrolled steps compiled to a
    # program that needed > 14 GB (jax.grad of 4 points, float64; measured)
    return lax.fori_loop(0, iterations, step, H)


def _lift2(v):
    """In-plane coordinates of a rotated 3-vector: its xy part rescaled to the 3D length."""
    n2 = v[0] * v[0] + v[1] * v[1]
    n3 = n2 + v[2] * v[2]
    pos = n2 > 0
    ratio = jnp.where(pos, jnp.sqrt(jnp.where(pos, n3, 1.0) / jnp.where(pos, n2, 1.0)), 1.0)
    return v[0] * ratio, v[1] * ratio


def _sym_fit2(X, Y):
    """Symmetric `S = [[s0, s1], [s1, s2]]` minimising `sum_k |S x_k - y_k|^2` (normal equations)."""
    sxx = sum(x[0] * x[0] for x in X)
    sxy = sum(x[0] * x[1] for x in X)
    syy = sum(x[1] * x[1] for x in X)
    b0 = sum(x[0] * y[0] for x, y in zip(X, Y, strict=True))
    b1 = sum(x[1] * y[0] + x[0] * y[1] for x, y in zip(X, Y, strict=True))
    b2 = sum(x[1] * y[1] for x, y in zip(X, Y, strict=True))
    # [[sxx, sxy, 0], [sxy, sxx + syy, sxy], [0, sxy, syy]] s = b, by Cramer's rule
    m11 = sxx + syy
    det = sxx * (m11 * syy - sxy * sxy) - sxy * sxy * syy
    det = jnp.where(det != 0, det, 1.0)
    s0 = (b0 * (m11 * syy - sxy * sxy) - sxy * (b1 * syy - sxy * b2)) / det
    s1 = (sxx * (b1 * syy - sxy * b2) - b0 * sxy * syy) / det
    s2 = (sxx * (m11 * b2 - sxy * b1) - sxy * sxy * b2 + b0 * sxy * sxy) / det
    return s0, s1, s2


def paper_F(a, b, B, Bt, realignments: int = REALIGNMENTS, newton: int | None = None):
    """Deformation gradient by the paper's method (Eq. 6–9), reference -> deformed.

    **Arguments:**

    - `a` (..., K, 3): reference edge vectors `q_k - p`;
    - `b` (..., K, 3): deformed edge vectors `q~_k - p~` (same `k` = corresponding points);
    - `B`, `Bt` (..., 3, 2): orthonormal tangent frames at `p` and `p~`
      (columns `e1`, `e2`; normal `e1 x e2`);
    - `realignments`: re-alignments after the first fit (paper: 3);
    - `newton`: scaled Newton iterations per polar decomposition (default 5 in
      float32, 6 in float64: converged to rounding for stretch ratios up to ~12).

    **Returns:** `F` (..., 2, 2) from the reference frame to the deformed frame:
    `F = S R2` with `S` the symmetric fit of Eq. 8 (mapping aligned reference
    points to deformed points) and `R2` the in-plane part of the Kabsch rotation.

    Written component by component (tuples of (...) arrays, elementwise ops
    only) for speed; differentiable, finite gradients at the identity.
    """
    if newton is None:
        newton = NEWTON.get(jnp.dtype(a.dtype).itemsize, 6)
    K = a.shape[-2]
    # F is invariant to scaling a and b together; normalise so that the cubic
    # products in the symmetric fit neither underflow (tiny radii, float32) nor overflow
    scale = safe_sqrt(jnp.mean(jnp.sum(a * a, axis=-1), axis=-1))
    inv = 1.0 / jnp.where(scale > 0, scale, 1.0)
    a, b = a * inv[..., None, None], b * inv[..., None, None]
    A = [tuple(a[..., k, i] for i in range(3)) for k in range(K)]
    Bv = [tuple(b[..., k, i] for i in range(3)) for k in range(K)]
    e1, e2 = tuple(B[..., i, 0] for i in range(3)), tuple(B[..., i, 1] for i in range(3))
    f1, f2 = tuple(Bt[..., i, 0] for i in range(3)), tuple(Bt[..., i, 1] for i in range(3))
    n, nt = _cross(e1, e2), _cross(f1, f2)
    Rxyz = (f1, f2, nt)  # rows: deformed frame -> (x, y, z)
    Y = [_lift2(_matvec(Rxyz, bk)) for bk in Bv]
    # Kabsch on the reference points, later (Eq. 9) on Q^T S* Q a_k with Q = R_xyz R_a
    def one_pass(_, carry):
        a_scaled = carry[0]
        w = 0.5 * sum(_dot(x, x) for x in a_scaled)
        H = tuple(
            tuple(sum(bk[i] * ak[j] for ak, bk in zip(a_scaled, Bv, strict=True)) + w * nt[i] * n[j] for j in range(3))
            for i in range(3)
        )
        # normalise (singular values near the stretches): fewer Newton steps needed
        inv_w = 1.0 / jnp.where(w > 0, w, 1.0)
        H = tuple(tuple(h * inv_w for h in row) for row in H)
        Ra = _polar3(H, newton)
        Q = _matmul(Rxyz, Ra)
        C = [_matvec(Q, ak) for ak in A]  # aligned reference points in the deformed (x, y, z) frame
        S = _sym_fit2([_lift2(c) for c in C], Y)
        QT = _transpose(Q)
        a_scaled = [
            _matvec(QT, (S[0] * c[0] + S[1] * c[1], S[1] * c[0] + S[2] * c[1], c[2])) for c in C
        ]
        return a_scaled, Ra, S

    zero = jnp.zeros_like(A[0][0])
    init = (A, tuple(tuple(zero for _ in range(3)) for _ in range(3)), (zero, zero, zero))
    # rolled (see _polar3): the first pass is Kabsch on the reference points, later ones (Eq. 9)
    # on Q^T S* Q a_k with Q = R_xyz R_a
    _, Ra, S = lax.fori_loop(0, 1 + realignments, one_pass, init)
    # in-plane rotation between the frames: R2 = polar(Bt^T Ra B)
    Ra_e1, Ra_e2 = _matvec(Ra, e1), _matvec(Ra, e2)
    m00, m01, m10, m11 = _dot(f1, Ra_e1), _dot(f1, Ra_e2), _dot(f2, Ra_e1), _dot(f2, Ra_e2)
    ang = safe_atan2(m10 - m01, m00 + m11)
    c, s = jnp.cos(ang), jnp.sin(ang)
    F00, F01 = S[0] * c + S[1] * s, -S[0] * s + S[1] * c
    F10, F11 = S[1] * c + S[2] * s, -S[1] * s + S[2] * c
    return jnp.stack([jnp.stack([F00, F01], -1), jnp.stack([F10, F11], -1)], -2)
