"""The compiled loops of the paper evaluator (numba; see `_paper_kernel`). Imported on first use:
importing numba takes a few tenths of a second and loads SciPy."""

from __future__ import annotations

from typing import no_type_check

import numba
import numpy as np

LANES = 64  # points per block: every loop below runs over the lanes of a block, which LLVM vectorises

# rows of the per-thread scratch W, a flat array of rows x LANES: one array with a compile-time row
# length, so that LLVM proves rows apart and vectorises the lane loops (with separate arrays, or
# a 2-D array whose row stride is known only at run time, its alias checks gave up)
_E1, _E2, _F1, _F2, _N, _NT = 0, 3, 6, 9, 12, 15  # frames (rows = components) and normals
_INV, _P, _A0, _M, _R, _Q, _SUM, _S = 18, 19, 28, 34, 43, 52, 61, 67  # moments, Kabsch, fit (see the loops)
_A = 70  # then the reference edges A (K x 3 rows) and the lifted deformed edges Y (K x 2)


# error_model="numpy": no zero-division checks (the divisions are guarded, as in paper_F)
_jit = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")


@numba.njit(inline="always")
@no_type_check  # compiled by numba: no runtime type checks (jaxtyping's test hook skips it)
def _get3(W, row, ln):
    """Rows `row, row + 1, row + 2` of the scratch at lane `ln` (inlined: constant rows)."""
    return W[row * LANES + ln], W[(row + 1) * LANES + ln], W[(row + 2) * LANES + ln]


@numba.njit(inline="always")
@no_type_check  # compiled by numba: no runtime type checks (jaxtyping's test hook skips it)
def _get9(W, row, ln):
    """A 3x3 matrix stored row-major in rows `row .. row + 8` at lane `ln`, as 9 values."""
    return _get3(W, row, ln) + _get3(W, row + 3, ln) + _get3(W, row + 6, ln)


@numba.njit(inline="always")
@no_type_check  # compiled by numba: no runtime type checks (jaxtyping's test hook skips it)
def _set3(W, row, ln, a, b, c):
    W[row * LANES + ln], W[(row + 1) * LANES + ln], W[(row + 2) * LANES + ln] = a, b, c


@_jit
@no_type_check  # compiled by numba: no runtime type checks (jaxtyping's test hook skips it)
def _load(i0, n, p, q, pt, qt, B, Bt, W, one, zero, invK):
    """Frames and normals; the edges, their moments and the lifted deformed edges.

    The frames in a lane loop (vectorised); the edges point by point (reading the
    inputs strided by K x 3, a lane loop is not vectorised), with the moments in
    registers: measured faster than a transposition followed by lane loops. Unlike
    `paper_F`, the edges are not scaled to unit mean length: the moments and the fit's
    sums are (by `1 / mean |a|^2`, the same normalisation against under/overflow; `F`
    is invariant to it).
    """
    K = q.shape[1]
    Y = _A + 3 * K
    Bv, Btv = B[i0:i0 + n], Bt[i0:i0 + n]
    for ln in range(n):
        a0, a1, a2, b0, b1, b2 = Bv[ln, 0, 0], Bv[ln, 1, 0], Bv[ln, 2, 0], Bv[ln, 0, 1], Bv[ln, 1, 1], Bv[ln, 2, 1]
        _set3(W, _E1, ln, a0, a1, a2)
        _set3(W, _E2, ln, b0, b1, b2)
        _set3(W, _N, ln, a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)  # e1 x e2
        a0, a1, a2, b0, b1, b2 = Btv[ln, 0, 0], Btv[ln, 1, 0], Btv[ln, 2, 0], Btv[ln, 0, 1], Btv[ln, 1, 1], Btv[ln, 2, 1]
        _set3(W, _F1, ln, a0, a1, a2)
        _set3(W, _F2, ln, b0, b1, b2)
        _set3(W, _NT, ln, a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)
    for ln in range(n):
        i = i0 + ln
        p0, p1, p2, t0, t1, t2 = p[i, 0], p[i, 1], p[i, 2], pt[i, 0], pt[i, 1], pt[i, 2]
        f10, f11, f12 = _get3(W, _F1, ln)
        f20, f21, f22 = _get3(W, _F2, ln)
        m0, m1, m2 = _get3(W, _NT, ln)
        total = P00 = P01 = P02 = P10 = P11 = P12 = P20 = P21 = P22 = zero
        s00 = s01 = s02 = s11 = s12 = s22 = zero
        for k in range(K):
            a0, a1, a2 = q[i, k, 0] - p0, q[i, k, 1] - p1, q[i, k, 2] - p2
            b0, b1, b2 = qt[i, k, 0] - t0, qt[i, k, 1] - t1, qt[i, k, 2] - t2
            W[(_A + 3 * k) * LANES + ln], W[(_A + 3 * k + 1) * LANES + ln], W[(_A + 3 * k + 2) * LANES + ln] = a0, a1, a2
            P00 += b0 * a0
            P01 += b0 * a1
            P02 += b0 * a2
            P10 += b1 * a0
            P11 += b1 * a1
            P12 += b1 * a2
            P20 += b2 * a0
            P21 += b2 * a1
            P22 += b2 * a2
            s00 += a0 * a0
            s01 += a0 * a1
            s02 += a0 * a2
            s11 += a1 * a1
            s12 += a1 * a2
            s22 += a2 * a2
            v0 = f10 * b0 + f11 * b1 + f12 * b2
            v1 = f20 * b0 + f21 * b1 + f22 * b2
            v2 = m0 * b0 + m1 * b1 + m2 * b2
            h2 = v0 * v0 + v1 * v1
            ratio = np.sqrt((h2 + v2 * v2) / (h2 if h2 > 0 else one)) if h2 > 0 else one
            W[(Y + 2 * k) * LANES + ln], W[(Y + 2 * k + 1) * LANES + ln] = v0 * ratio, v1 * ratio
        total = s00 + s11 + s22
        scale2 = total * invK
        inv2 = one / scale2 if scale2 > 0 else one
        W[_INV * LANES + ln] = inv2  # 1 / mean |a|^2: the fit sums are scaled by it
        _set3(W, _P, ln, P00 * inv2, P01 * inv2, P02 * inv2)
        _set3(W, _P + 3, ln, P10 * inv2, P11 * inv2, P12 * inv2)
        _set3(W, _P + 6, ln, P20 * inv2, P21 * inv2, P22 * inv2)
        _set3(W, _A0, ln, s00 * inv2, s01 * inv2, s02 * inv2)
        _set3(W, _A0 + 3, ln, s11 * inv2, s12 * inv2, s22 * inv2)
    W[_M * LANES:(_M + 9) * LANES] = zero  # M = I
    W[_M * LANES:(_M + 1) * LANES] = one
    W[(_M + 4) * LANES:(_M + 5) * LANES] = one
    W[(_M + 8) * LANES:(_M + 9) * LANES] = one


@_jit
@no_type_check  # compiled by numba: no runtime type checks (jaxtyping's test hook skips it)
def _cross_covariance(n, W, one, half):
    """R <- H = P M^T / w + nt n^T with w = tr(M A0 M^T) / 2."""
    for ln in range(n):
        M00, M01, M02, M10, M11, M12, M20, M21, M22 = _get9(W, _M, ln)
        s00, s01, s02 = _get3(W, _A0, ln)
        s11, s12, s22 = _get3(W, _A0 + 3, ln)
        w = (M00 * (s00 * M00 + s01 * M01 + s02 * M02) + M01 * (s01 * M00 + s11 * M01 + s12 * M02)
             + M02 * (s02 * M00 + s12 * M01 + s22 * M02)
             + M10 * (s00 * M10 + s01 * M11 + s02 * M12) + M11 * (s01 * M10 + s11 * M11 + s12 * M12)
             + M12 * (s02 * M10 + s12 * M11 + s22 * M12)
             + M20 * (s00 * M20 + s01 * M21 + s02 * M22) + M21 * (s01 * M20 + s11 * M21 + s12 * M22)
             + M22 * (s02 * M20 + s12 * M21 + s22 * M22)) * half
        iw = one / (w if w > 0 else one)
        n0, n1, n2 = _get3(W, _N, ln)
        p0, p1, p2 = _get3(W, _P, ln)
        m = W[_NT * LANES + ln]
        W[_R * LANES + ln] = (p0 * M00 + p1 * M01 + p2 * M02) * iw + m * n0
        W[(_R + 1) * LANES + ln] = (p0 * M10 + p1 * M11 + p2 * M12) * iw + m * n1
        W[(_R + 2) * LANES + ln] = (p0 * M20 + p1 * M21 + p2 * M22) * iw + m * n2
        p0, p1, p2 = _get3(W, _P + 3, ln)
        m = W[(_NT + 1) * LANES + ln]
        W[(_R + 3) * LANES + ln] = (p0 * M00 + p1 * M01 + p2 * M02) * iw + m * n0
        W[(_R + 4) * LANES + ln] = (p0 * M10 + p1 * M11 + p2 * M12) * iw + m * n1
        W[(_R + 5) * LANES + ln] = (p0 * M20 + p1 * M21 + p2 * M22) * iw + m * n2
        p0, p1, p2 = _get3(W, _P + 6, ln)
        m = W[(_NT + 2) * LANES + ln]
        W[(_R + 6) * LANES + ln] = (p0 * M00 + p1 * M01 + p2 * M02) * iw + m * n0
        W[(_R + 7) * LANES + ln] = (p0 * M10 + p1 * M11 + p2 * M12) * iw + m * n1
        W[(_R + 8) * LANES + ln] = (p0 * M20 + p1 * M21 + p2 * M22) * iw + m * n2


@_jit
@no_type_check  # compiled by numba: no runtime type checks (jaxtyping's test hook skips it)
def _newton_step(n, W, one, half):
    """R <- (z R + R^{-T} / z) / 2, Frobenius-scaled (`_paper._polar3`)."""
    for ln in range(n):
        x00, x01, x02, x10, x11, x12, x20, x21, x22 = _get9(W, _R, ln)
        c00, c01, c02 = x11 * x22 - x12 * x21, x12 * x20 - x10 * x22, x10 * x21 - x11 * x20
        c10, c11, c12 = x21 * x02 - x22 * x01, x22 * x00 - x20 * x02, x20 * x01 - x21 * x00
        c20, c21, c22 = x01 * x12 - x02 * x11, x02 * x10 - x00 * x12, x00 * x11 - x01 * x10
        d = x00 * c00 + x01 * c01 + x02 * c02
        d = d if d != 0 else one
        nx = (x00 * x00 + x01 * x01 + x02 * x02 + x10 * x10 + x11 * x11 + x12 * x12
              + x20 * x20 + x21 * x21 + x22 * x22)
        nc = (c00 * c00 + c01 * c01 + c02 * c02 + c10 * c10 + c11 * c11 + c12 * c12
              + c20 * c20 + c21 * c21 + c22 * c22)
        z = np.sqrt(np.sqrt(nc / (d * d * (nx if nx > 0 else one))))
        a, c = half * z, half / (z * d)
        _set3(W, _R, ln, a * x00 + c * c00, a * x01 + c * c01, a * x02 + c * c02)
        _set3(W, _R + 3, ln, a * x10 + c * c10, a * x11 + c * c11, a * x12 + c * c12)
        _set3(W, _R + 6, ln, a * x20 + c * c20, a * x21 + c * c21, a * x22 + c * c22)


@_jit
@no_type_check  # compiled by numba: no runtime type checks (jaxtyping's test hook skips it)
def _fit(n, K, W, one, zero):
    """Q = R_xyz R; the symmetric fit S of the lifted aligned reference edges to Y; M = Q^T S* Q."""
    Y = _A + 3 * K
    for ln in range(n):
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _get9(W, _R, ln)
        g0, g1, g2 = _get3(W, _F1, ln)  # the rows f1, f2, nt of R_xyz
        _set3(W, _Q, ln, g0 * r00 + g1 * r10 + g2 * r20, g0 * r01 + g1 * r11 + g2 * r21, g0 * r02 + g1 * r12 + g2 * r22)
        g0, g1, g2 = _get3(W, _F2, ln)
        _set3(W, _Q + 3, ln, g0 * r00 + g1 * r10 + g2 * r20, g0 * r01 + g1 * r11 + g2 * r21, g0 * r02 + g1 * r12 + g2 * r22)
        g0, g1, g2 = _get3(W, _NT, ln)
        _set3(W, _Q + 6, ln, g0 * r00 + g1 * r10 + g2 * r20, g0 * r01 + g1 * r11 + g2 * r21, g0 * r02 + g1 * r12 + g2 * r22)
    W[_SUM * LANES:(_SUM + 6) * LANES] = zero
    for k in range(K):
        ak, yk = W[(_A + 3 * k) * LANES:], W[(Y + 2 * k) * LANES:]  # views, as in _load
        for ln in range(n):
            a0, a1, a2 = ak[ln], ak[LANES + ln], ak[2 * LANES + ln]
            l2 = a0 * a0 + a1 * a1 + a2 * a2
            cz = W[(_Q + 6) * LANES + ln] * a0 + W[(_Q + 7) * LANES + ln] * a1 + W[(_Q + 8) * LANES + ln] * a2
            h2 = l2 - cz * cz
            ratio = np.sqrt(l2 / (h2 if h2 > 0 else one)) if h2 > 0 else one
            x0 = (W[_Q * LANES + ln] * a0 + W[(_Q + 1) * LANES + ln] * a1 + W[(_Q + 2) * LANES + ln] * a2) * ratio
            x1 = (W[(_Q + 3) * LANES + ln] * a0 + W[(_Q + 4) * LANES + ln] * a1 + W[(_Q + 5) * LANES + ln] * a2) * ratio
            y0, y1 = yk[ln], yk[LANES + ln]
            W[_SUM * LANES + ln] += x0 * x0
            W[(_SUM + 1) * LANES + ln] += x0 * x1
            W[(_SUM + 2) * LANES + ln] += x1 * x1
            W[(_SUM + 3) * LANES + ln] += x0 * y0
            W[(_SUM + 4) * LANES + ln] += x1 * y0 + x0 * y1
            W[(_SUM + 5) * LANES + ln] += x1 * y1
    for ln in range(n):
        i2 = W[_INV * LANES + ln]
        sxx, sxy, syy = _get3(W, _SUM, ln)
        c0, c1, c2 = _get3(W, _SUM + 3, ln)
        sxx, sxy, syy, c0, c1, c2 = sxx * i2, sxy * i2, syy * i2, c0 * i2, c1 * i2, c2 * i2
        m11 = sxx + syy
        det = sxx * (m11 * syy - sxy * sxy) - sxy * sxy * syy
        idet = one / (det if det != 0 else one)
        S0 = (c0 * (m11 * syy - sxy * sxy) - sxy * (c1 * syy - sxy * c2)) * idet
        S1 = (sxx * (c1 * syy - sxy * c2) - c0 * sxy * syy) * idet
        S2 = (sxx * (m11 * c2 - sxy * c1) - sxy * sxy * c2 + c0 * sxy * sxy) * idet
        _set3(W, _S, ln, S0, S1, S2)
        # M = I + sum_uv (S* - I)_uv q_u q_v^T over the rows q_0, q_1 of Q
        d00, d01, d11 = S0 - one, S1, S2 - one
        q00, q01, q02 = _get3(W, _Q, ln)
        q10, q11, q12 = _get3(W, _Q + 3, ln)
        u0, u1, u2 = d00 * q00 + d01 * q10, d00 * q01 + d01 * q11, d00 * q02 + d01 * q12
        v0, v1, v2 = d01 * q00 + d11 * q10, d01 * q01 + d11 * q11, d01 * q02 + d11 * q12
        _set3(W, _M, ln, one + q00 * u0 + q10 * v0, q00 * u1 + q10 * v1, q00 * u2 + q10 * v2)
        _set3(W, _M + 3, ln, q01 * u0 + q11 * v0, one + q01 * u1 + q11 * v1, q01 * u2 + q11 * v2)
        _set3(W, _M + 6, ln, q02 * u0 + q12 * v0, q02 * u1 + q12 * v1, one + q02 * u2 + q12 * v2)


@_jit
@no_type_check  # compiled by numba: no runtime type checks (jaxtyping's test hook skips it)
def _store(i0, n, W, out, one, zero):
    """F = S R2 with R2 the in-plane part of R between the frames (normalised vector)."""
    for ln in range(n):
        e10, e11, e12 = _get3(W, _E1, ln)
        e20, e21, e22 = _get3(W, _E2, ln)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = _get9(W, _R, ln)
        g0, g1, g2 = r00 * e10 + r01 * e11 + r02 * e12, r10 * e10 + r11 * e11 + r12 * e12, r20 * e10 + r21 * e11 + r22 * e12
        h0, h1, h2 = r00 * e20 + r01 * e21 + r02 * e22, r10 * e20 + r11 * e21 + r12 * e22, r20 * e20 + r21 * e21 + r22 * e22
        f10, f11, f12 = _get3(W, _F1, ln)
        f20, f21, f22 = _get3(W, _F2, ln)
        m00, m01 = f10 * g0 + f11 * g1 + f12 * g2, f10 * h0 + f11 * h1 + f12 * h2  # Bt^T R B
        m10, m11 = f20 * g0 + f21 * g1 + f22 * g2, f20 * h0 + f21 * h1 + f22 * h2
        x, y = m00 + m11, m10 - m01
        r = np.sqrt(x * x + y * y)
        ir = one / (r if r > 0 else one)
        c = x * ir if r > 0 else one
        s = y * ir if r > 0 else zero
        S0, S1, S2 = _get3(W, _S, ln)
        W[_SUM * LANES + ln], W[(_SUM + 1) * LANES + ln] = S0 * c + S1 * s, S1 * c - S0 * s
        W[(_SUM + 2) * LANES + ln], W[(_SUM + 3) * LANES + ln] = S1 * c + S2 * s, S2 * c - S1 * s
    o = out[i0:i0 + n]
    for ln in range(n):  # F (in the rows of the sums) to the interleaved output
        o[ln, 0, 0], o[ln, 0, 1] = W[_SUM * LANES + ln], W[(_SUM + 1) * LANES + ln]
        o[ln, 1, 0], o[ln, 1, 1] = W[(_SUM + 2) * LANES + ln], W[(_SUM + 3) * LANES + ln]


@_jit
@no_type_check  # compiled by numba: no runtime type checks (jaxtyping's test hook skips it)
def _paper_F_rows(p, q, pt, qt, B, Bt, realignments, newton, out, start, stop, one, half, zero, invK):
    """`out[start:stop]` block by block (see the module docstring for the method)."""
    K = q.shape[1]
    W = np.empty((_A + 5 * K) * LANES, dtype=out.dtype)
    for i0 in range(start, stop, LANES):
        n = min(LANES, stop - i0)
        _load(i0, n, p, q, pt, qt, B, Bt, W, one, zero, invK)
        for _ in range(1 + realignments):
            _cross_covariance(n, W, one, half)
            for _ in range(newton):
                _newton_step(n, W, one, half)
            _fit(n, K, W, one, zero)
        _store(i0, n, W, out, one, zero)
