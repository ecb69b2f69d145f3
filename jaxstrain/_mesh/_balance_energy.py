"""The energy `balance_uv` minimises and its projected-Newton step (sparse, fold-free line bounds).

    E(uv) = sum_f m_f^2 / A_f  +  mu sum_f m_f Q_f / A_f

`m_f`: the face's share of the 3D area; `A_f`: its uv area; `Q_f`: the Dirichlet energy of
the face's uv over the 3D triangle. See `_balance` for why this energy and how it is used.
"""

from __future__ import annotations

import numpy as np

from ._checks import face_areas
from ._distortion import _face_uv

_J2 = np.array([[0.0, 1.0], [-1.0, 0.0]])
_S = np.zeros((6, 6))  # uv area of a triangle (p0, p1, p2) flattened to 6 = 1/2 p^T S p
for _i in range(3):
    _j = (_i + 1) % 3
    _S[2 * _i : 2 * _i + 2, 2 * _j : 2 * _j + 2] += 0.5 * _J2
    _S[2 * _j : 2 * _j + 2, 2 * _i : 2 * _i + 2] += 0.5 * _J2.T


def _cot_blocks(V, F):
    """Per-face 6x6 Dirichlet Hessians: Q_f(p) = 1/2 p^T (L_f x I2) p is the Dirichlet energy of
    the face's uv as a function on the 3D triangle (equal to the uv area iff conformal)."""
    P = V[F]
    L = np.zeros((len(F), 3, 3))
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        a, b = P[:, i] - P[:, k], P[:, j] - P[:, k]
        cross = np.linalg.norm(np.cross(a, b), axis=1)
        cot = np.einsum("ij,ij->i", a, b) / np.maximum(cross, 1e-300)
        cot = np.clip(cot, -1e6, 1e6)  # near-degenerate 3D triangles
        L[:, i, i] += 0.5 * cot
        L[:, j, j] += 0.5 * cot
        L[:, i, j] -= 0.5 * cot
        L[:, j, i] -= 0.5 * cot
    return np.einsum("fij,ab->fiajb", L, np.eye(2)).reshape(len(F), 6, 6)


def nested_dissection(X, adj, leaf: int = 48) -> np.ndarray:
    """A fill-reducing vertex order for sparse factorisation: recursive coordinate bisection
    of the points `X` (#V by d) with one-sided vertex separators from the graph `adj` (CSR),
    separators last."""
    out = []
    mark = np.zeros(X.shape[0], bool)
    # a stack of (operation, vertices); each split emits: left part, right part, separator
    todo = [("split", np.arange(X.shape[0]))]
    while todo:
        op, idx = todo.pop()
        if op == "emit":
            out.append(idx)
            continue
        if idx.size <= leaf:
            out.append(idx)
            continue
        Y = X[idx]
        ax = int(np.argmax(np.ptp(Y, axis=0)))
        med = np.median(Y[:, ax])
        left = Y[:, ax] <= med
        if left.all() or not left.any():
            out.append(idx)
            continue
        mark[idx[~left]] = True
        li = idx[left]
        touches = np.asarray(adj[li] @ mark.astype(np.float64)).ravel() > 0
        mark[idx[~left]] = False
        # emit order: left part, right part, separator (pushed in reverse)
        todo.append(("emit", li[touches]))
        todo.append(("split", idx[~left]))
        todo.append(("split", li[~touches]))
    return np.concatenate(out)


class BalanceEnergy:
    """Minimise `E = sum_f m_f^2 / A_f + mu sum_f m_f Q_f / A_f` over the free uv coordinates.

    `m_f`: the face's share of the 3D area, `A_f`: its uv area (the map covers `D` once,
    so `sum A_f = 1`). The first term is at least 1, with equality exactly when every face's
    share of `D` equals its share of the surface (Cauchy-Schwarz); `Q_f / A_f >= 1` is the
    MIPS conformal energy (`(K + 1/K) / 2`, `K = s1/s2`) and keeps triangles from shearing
    in the many area-preserving directions. Both are barriers (infinite as `A_f -> 0`),
    and every line search stays below the first root of any `A_f(x + a d)`, so no triangle
    ever flips or collapses. The Hessian drops the (indefinite) curvature of `A_f` itself,
    which leaves it positive semi-definite; the `s`-`t` coupling blocks are dropped too
    (two scalar systems factor several times faster than one coupled one; the result is
    still a descent direction).
    """

    def __init__(self, V, F, x, periodic_s, sides, mu):
        import scipy.sparse as sp

        nv = len(x)
        nf = len(F)
        self.F = F
        # seam offsets of each face corner in s, fixed while s moves unwrapped
        self.off = _face_uv(x, F, periodic_s) - x[F]
        on_s0, on_s1, on_t0, on_t1 = sides
        fix = np.zeros((nv, 2), bool)
        fix[on_s0 | on_s1, 0] = True
        fix[on_t0 | on_t1, 1] = True
        a3 = face_areas(V, F)
        a3 = np.maximum(a3, 1e-12 * a3.mean())  # a zero-area 3D face still keeps its barrier
        self.m = a3 / a3.sum()
        self.mu = float(mu)
        self.LI = _cot_blocks(V, F)
        adj = sp.coo_matrix(
            (np.ones(F.size), (F.ravel(), np.roll(F, 1, axis=1).ravel())), shape=(nv, nv)
        )
        order = nested_dissection(V, (adj + adj.T).tocsr())
        # dof numbering: per coordinate k, the free vertices in nested-dissection order
        self.dof = -np.ones((nv, 2), np.int64)  # local index within its block
        self.blocks = []
        corner = np.arange(6) % 2  # coordinate of each of the 6 face unknowns
        for k in range(2):
            free_k = order[~fix[order, k]]
            self.dof[free_k, k] = np.arange(free_k.size)
            nk = free_k.size
            cols = self.dof[F][:, :, k]  # nf, 3 local indices (or -1)
            sel = np.flatnonzero(corner == k)
            R = np.broadcast_to(cols[:, :, None], (nf, 3, 3))
            C = np.broadcast_to(cols[:, None, :], (nf, 3, 3))
            ok = (R >= 0) & (C >= 0)
            key = C[ok] * nk + R[ok]
            uniq, inv = np.unique(key, return_inverse=True)
            indptr = np.concatenate([[0], np.cumsum(np.bincount(uniq // nk, minlength=nk))])
            self.blocks.append(
                dict(
                    k=k,
                    n=nk,
                    sel=sel,
                    cols=cols,
                    ok=ok,
                    inv=inv,
                    nnz=uniq.size,
                    indices=(uniq % nk).astype(np.int32),
                    indptr=indptr.astype(np.int32),
                    free=free_k,
                )
            )

    def parts(self, x):
        p = (x[self.F] + self.off).reshape(len(self.F), 6)
        A = 0.5 * np.einsum("fi,ij,fj->f", p, _S, p)
        h = np.einsum("fij,fj->fi", self.LI, p)
        Q = 0.5 * np.einsum("fi,fi->f", p, h)
        return p, A, Q, h

    def area_terms(self, A):
        """Per-face area term `m^2 / A` and its first two derivatives in `A`."""
        m = self.m
        return m * m / A, -m * m / A**2, 2.0 * m * m / A**3

    def energy(self, A, Q):
        m = self.m
        return float(np.sum(self.area_terms(A)[0] + self.mu * m * Q / A))

    def step(self, x, p, A, Q, h, lam):
        """Damped Newton direction `D` (#V by 2) and the slope `grad . D`."""
        import scipy.sparse as sp
        from scipy.sparse.linalg import splu

        m, mu = self.m, self.mu
        u = 1.0 / A
        g = p @ _S.T  # dA/dp
        _, t1, t2 = self.area_terms(A)
        grad = (t1 - mu * m * Q * u * u)[:, None] * g + (mu * m * u)[:, None] * h
        cgg = t2 + 2.0 * mu * m * Q * u**3
        cl = mu * m * u
        ch = mu * m * u * u
        D = np.zeros_like(x)
        slope = 0.0
        for b in self.blocks:
            s = b["sel"]
            gs, hs = g[:, s], h[:, s]
            H = cgg[:, None, None] * (gs[:, :, None] * gs[:, None, :])
            H += cl[:, None, None] * self.LI[:, s][:, :, s]
            hg = hs[:, :, None] * gs[:, None, :]
            H -= ch[:, None, None] * (hg + hg.transpose(0, 2, 1))
            cols, ok = b["cols"], b["ok"]
            G = np.bincount(cols[cols >= 0], weights=grad[:, s][cols >= 0], minlength=b["n"])
            data = np.bincount(b["inv"], weights=H[ok], minlength=b["nnz"])
            Hs = sp.csc_matrix((data, b["indices"], b["indptr"]), shape=(b["n"], b["n"]))
            dg = Hs.diagonal()
            Hs = Hs + sp.diags(lam * dg + 1e-12 * dg.max())
            lu = splu(
                Hs, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True}
            )
            d = -lu.solve(G)
            D[b["free"], b["k"]] = d
            slope += float(G @ d)
        return D, slope

    def max_step(self, p, D):
        """Largest `a` with every uv area of `x + a D` still positive (first root of a quadratic)."""
        P = p.reshape(-1, 3, 2)
        q = D[self.F]
        e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
        f1, f2 = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]

        def cr(a, b):
            return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]

        a0 = 0.5 * cr(e1, e2)
        b1 = 0.5 * (cr(e1, f2) + cr(f1, e2))
        c2 = 0.5 * cr(f1, f2)
        with np.errstate(all="ignore"):
            disc = b1 * b1 - 4.0 * c2 * a0
            sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
            lin = np.where(np.abs(c2) <= 1e-14 * np.abs(b1), -a0 / b1, np.nan)
            r = np.concatenate([(-b1 - sq) / (2 * c2), (-b1 + sq) / (2 * c2), lin])
        r = r[np.isfinite(r) & (r > 0)]
        return float(r.min()) if r.size else np.inf
