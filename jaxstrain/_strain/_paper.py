"""The paper's strain evaluator (Eq. 6–9): iterated Kabsch alignment, lifting, symmetric fit.

Conventions: `F` maps the reference tangent plane (frame `B`: `e1` along
`df/ds`, `e2 = n x e1`) to the deformed one (frame `Bt`), like every other
evaluator; lengths in the surfaces' units, strains dimensionless.

Faithful to the paper, with these deliberate deviations (each needed for a
correct or fast result):

1. **Direction of the fit.** Eq. 8 fits a symmetric matrix taking the deformed
   points to the reference points. Here the symmetric matrix `S` takes the
   aligned reference points to the deformed points, so that `F = S R2` maps
   reference to deformed like every other evaluator (see the algorithm notes in the docs, Sec. 2).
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
   scaled Newton steps (`X <- (z X + X^{-T}/z)/2` with the Frobenius scaling
   `z = (|X^{-1}|_F/|X|_F)^{1/2}`; 4 in float32, 5 in float64: converged to
   rounding for stretch ratios up to ~12; a rolled `lax.fori_loop`, like the
   re-alignment passes: unrolled, reverse mode compiled to a program of > 14 GB)
   instead of a batched 3x3 SVD (10-30x faster on CPU, finite gradients at the
   identity; see the algorithm notes, Numerical choices). Far beyond that ratio `R_a` is slightly inexact.
5. **Lifting.** Points are laid in the plane with their 3D length and the
   azimuth of their in-plane projection ("same length and proportional
   angle", with proportionality factor 1). `R_xyz` takes the deformed frame
   `(e1~, e2~, n~)` to `(x, y, z)`, as in the paper.
6. **Eq. 9 exactly as written, by moments.** Re-alignment `j` runs Kabsch on
   `R_a^T R_xyz^T S* R_xyz R_a q_k` with `S* = [[S, 0], [0, 1]]` (z untouched)
   and the *latest* `R_a`, `S`; the fit itself always lifts `R_xyz R_a q_k`
   (the unscaled points). Three re-alignments by default, as in the paper.
   The points Kabsch aligns are always a linear image `M a_k` of the reference
   edges (`M = I`, then `Q^T S* Q` with `Q = R_xyz R_a`), so its covariance is
   `(sum_k b_k a_k^T) M^T` and its weight `tr(M (sum_k a_k a_k^T) M^T) / 2`:
   two 3x3 moments computed once, not a sum over the points per pass (the
   same numbers up to rounding). The lifting uses `|R_xyz R_a a_k| = |a_k|`.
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

from .._util.linalg import safe_sqrt

REALIGNMENTS = 3
NEWTON = {4: 4, 8: 5}  # scaled Newton steps by float size: exact to rounding for stretch ratios up to ~12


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


def _polar3(H, iterations):
    """Rotation factor of H (3x3 as nested tuples, det > 0) by scaled Newton, component-wise.

    `X <- (z X + X^{-T} / z) / 2` with `X^{-T} = cof(X) / det X` and the Frobenius
    scaling `z = (|X^{-1}|_F / |X|_F)^{1/2}` (Higham), which needs two square roots
    where the determinant scaling `|det X|^{-1/3}` needs a cube root: `cbrt` is a
    scalar library call on XLA CPU, ~10x the cost of `sqrt`, and made up 40% of
    the evaluator's time. Both converge in the same number of steps (measured:
    4 in float32, 5 in float64 to rounding for stretch ratios up to 12).
    """

    def step(_, X):
        cof = (_cross(X[1], X[2]), _cross(X[2], X[0]), _cross(X[0], X[1]))
        d = _dot(X[0], cof[0])
        d = jnp.where(d != 0, d, 1.0)
        nx = _dot(X[0], X[0]) + _dot(X[1], X[1]) + _dot(X[2], X[2])
        nc = _dot(cof[0], cof[0]) + _dot(cof[1], cof[1]) + _dot(cof[2], cof[2])
        z = jnp.sqrt(jnp.sqrt(nc / (d * d * jnp.where(nx > 0, nx, 1.0))))
        a, c = 0.5 * z, 0.5 / (z * d)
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
    inv = 1.0 / jnp.where(det != 0, det, 1.0)
    s0 = (b0 * (m11 * syy - sxy * sxy) - sxy * (b1 * syy - sxy * b2)) * inv
    s1 = (sxx * (b1 * syy - sxy * b2) - b0 * sxy * syy) * inv
    s2 = (sxx * (m11 * b2 - sxy * b1) - sxy * sxy * b2 + b0 * sxy * sxy) * inv
    return s0, s1, s2


def paper_F(a, b, B, Bt, realignments: int = REALIGNMENTS, newton: int | None = None):
    """Deformation gradient by the paper's method (Eq. 6–9), reference -> deformed.

    **Arguments:**

    - `a` (..., K, 3): reference edge vectors `q_k - p`;
    - `b` (..., K, 3): deformed edge vectors `q~_k - p~` (same `k` = corresponding points);
    - `B`, `Bt` (..., 3, 2): orthonormal tangent frames at `p` and `p~`
      (columns `e1`, `e2`; normal `e1 x e2`);
    - `realignments`: re-alignments after the first fit (paper: 3);
    - `newton`: scaled Newton iterations per polar decomposition (default 4 in
      float32, 5 in float64: converged to rounding for stretch ratios up to ~12).

    **Returns:** `F` (..., 2, 2) from the reference frame to the deformed frame:
    `F = S R2` with `S` the symmetric fit of Eq. 8 (mapping aligned reference
    points to deformed points) and `R2` the in-plane part of the Kabsch rotation.

    Written component by component (tuples of (...) arrays, elementwise ops
    only) for speed; differentiable, finite gradients at the identity.
    """
    if newton is None:
        newton = NEWTON.get(jnp.dtype(a.dtype).itemsize, 5)
    K = a.shape[-2]
    # F is invariant to scaling a and b together; normalise so that the cubic
    # products in the symmetric fit neither underflow (tiny radii, float32) nor overflow
    scale = safe_sqrt(jnp.mean(jnp.sum(a * a, axis=-1), axis=-1))
    inv = 1.0 / jnp.where(scale > 0, scale, 1.0)
    A = [tuple(a[..., k, i] * inv for i in range(3)) for k in range(K)]
    Bv = [tuple(b[..., k, i] * inv for i in range(3)) for k in range(K)]
    e1, e2 = tuple(B[..., i, 0] for i in range(3)), tuple(B[..., i, 1] for i in range(3))
    f1, f2 = tuple(Bt[..., i, 0] for i in range(3)), tuple(Bt[..., i, 1] for i in range(3))
    n, nt = _cross(e1, e2), _cross(f1, f2)
    Rxyz = (f1, f2, nt)  # rows: deformed frame -> (x, y, z)
    Y = [_lift2(_matvec(Rxyz, bk)) for bk in Bv]
    # Every pass aligns linear images M a_k of the reference points (M = I, then
    # Q^T S* Q), so Kabsch needs only the moments sum b a^T and sum a a^T (see module doc)
    P = tuple(tuple(sum(bk[i] * ak[j] for ak, bk in zip(A, Bv, strict=True)) for j in range(3)) for i in range(3))
    A0 = tuple(tuple(sum(ak[i] * ak[j] for ak in A) for j in range(3)) for i in range(3))
    length2 = [_dot(ak, ak) for ak in A]  # |Q a_k| = |a_k|: Q is a rotation

    def one_pass(_, carry):
        M = carry[0]
        MA = _matmul(M, A0)
        w = 0.5 * (_dot(M[0], MA[0]) + _dot(M[1], MA[1]) + _dot(M[2], MA[2]))  # sum |M a_k|^2 / 2
        # H = (sum b_k (M a_k)^T + w nt n^T) / w: singular values near the stretches
        inv_w = 1.0 / jnp.where(w > 0, w, 1.0)
        H = tuple(tuple(_dot(P[i], M[j]) * inv_w + nt[i] * n[j] for j in range(3)) for i in range(3))
        Ra = _polar3(H, newton)
        Q = _matmul(Rxyz, Ra)
        X = []  # lifted aligned reference points R_xyz R_a a_k
        for ak, l2 in zip(A, length2, strict=True):
            cz = _dot(Q[2], ak)
            n2 = l2 - cz * cz
            pos = n2 > 0
            ratio = jnp.where(pos, jnp.sqrt(jnp.where(pos, l2, 1.0) / jnp.where(pos, n2, 1.0)), 1.0)
            X.append((_dot(Q[0], ak) * ratio, _dot(Q[1], ak) * ratio))
        S = _sym_fit2(X, Y)
        # next M = Q^T S* Q = I + sum_uv (S* - I)_uv q_u q_v^T over the rows q_0, q_1 of Q
        D = ((S[0] - 1.0, S[1]), (S[1], S[2] - 1.0))
        M = tuple(
            tuple(
                (1.0 if i == j else 0.0) + sum(D[u][v] * Q[u][i] * Q[v][j] for u in range(2) for v in range(2))
                for j in range(3)
            )
            for i in range(3)
        )
        return M, Ra, S

    one, zero = jnp.ones_like(A[0][0]), jnp.zeros_like(A[0][0])
    eye = tuple(tuple(one if i == j else zero for j in range(3)) for i in range(3))
    # rolled (see _polar3): the first pass is Kabsch on the reference points, later ones (Eq. 9)
    # on Q^T S* Q a_k with Q = R_xyz R_a
    _, Ra, S = lax.fori_loop(0, 1 + realignments, one_pass, (eye, eye, (zero, zero, zero)))
    # in-plane rotation between the frames: R2 = polar(Bt^T Ra B)
    Ra_e1, Ra_e2 = _matvec(Ra, e1), _matvec(Ra, e2)
    m00, m01, m10, m11 = _dot(f1, Ra_e1), _dot(f1, Ra_e2), _dot(f2, Ra_e1), _dot(f2, Ra_e2)
    # (cos, sin) of atan2(m10 - m01, m00 + m11) by normalising the vector (atan2, cos and sin
    # cost 30 ns a point on XLA CPU); angle 0 where it vanishes, finite gradients there
    x, y = m00 + m11, m10 - m01
    r = safe_sqrt(x * x + y * y)
    nz = r > 0
    inv_r = 1.0 / jnp.where(nz, r, 1.0)
    c, s = jnp.where(nz, x * inv_r, 1.0), jnp.where(nz, y * inv_r, 0.0)
    F00, F01 = S[0] * c + S[1] * s, -S[0] * s + S[1] * c
    F10, F11 = S[1] * c + S[2] * s, -S[1] * s + S[2] * c
    return jnp.stack([jnp.stack([F00, F01], -1), jnp.stack([F10, F11], -1)], -2)
