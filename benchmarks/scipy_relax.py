"""A vectorised NumPy + SciPy implementation of the relaxation iteration, the baseline for `jaxstrain.relax`.

The same iteration as the algorithm notes (docs, Sec. 3) and `jaxstrain/_relax/_core.py`, written the
way a NumPy user would: per iteration

1. local step: `F_u = (sum_k w y x^T)(sum_k w x x^T)^{-1}` from the 8 neighbour
   edges projected on the reference frame at `u` (`x`) and on the deformed frame
   (`y`); polar rotation `R_u` by `np.linalg.svd`;
2. filter: `<E_i>_u` neighbour means; `<a_1>_u` = top eigenvector (`np.linalg.eigh`)
   of the neighbours' 3D first principal directions projected into `u`'s frame;
   target `T_u = R_u sum_i sqrt(1 + 2<E_i>) a_i a_i^T`;
3. global step: the sparse linear least-squares problem in the parameter
   displacements `d` (2 per grid point; rows `B~_u^T (Jg_v d_v - Jg_u d_u) =
   T_u x_uk - y_uk`, plus Tikhonov rows `sqrt(mu) Jg_u d_u`), assembled with
   `scipy.sparse` and solved by `spsolve` on the normal equations (or `lsqr`);
   the `t = 0, 1` rows slide (`d_t = 0`) keeping their mean rotation (the sum of
   each ring's `d_s` is 0, a KKT system), as `jaxstrain.relax(boundary="slide")`;
4. update `phi + d` (type-II Anderson, memory 5, restarted when the residual
   grows 2x) with the fold-over check and step halving.

Surfaces are NumPy functions `(..., 2) -> (..., 3)`, periodic in `s`; Jacobians
of the deformed surface by central differences. Single level (no hierarchy).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

OFFSETS = np.array([(-1, -1), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)])


def neighbours(a):
    """(ns, nt, ...) -> (ns, nt, 8, ...): values at the 8 neighbours (wrapping; masked by the weights)."""
    return np.stack([np.roll(a, (-di, -dj), axis=(0, 1)) for di, dj in OFFSETS], axis=2)


def _frame(J):
    e1 = J[..., 0] / np.linalg.norm(J[..., 0], axis=-1, keepdims=True)
    n = np.cross(J[..., 0], J[..., 1])
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return np.stack([e1, np.cross(n, e1)], axis=-1)


def _jacobian(fn, st, h=1e-6):
    es, et = np.array([h, 0.0]), np.array([0.0, h])
    return np.stack([(fn(st + es) - fn(st - es)) / (2 * h), (fn(st + et) - fn(st - et)) / (2 * h)], -1)


def _project(B, P):
    return np.einsum("...ji,...kj->...ki", B, neighbours(P) - P[..., None, :])


def cell_ok(phi, min_area, eps=1e-6):
    """No inverted cell (periodic seam unwrapped) and `t` inside [0, 1]."""
    nxt = np.roll(phi, -1, axis=0)
    nxt[-1, :, 0] += 1.0
    p00, p10, p01, p11 = phi[:, :-1], nxt[:, :-1], phi[:, 1:], nxt[:, 1:]

    def cross(a, b):
        return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]

    areas = np.stack([cross(p10 - p00, p01 - p00), cross(p11 - p10, p00 - p10),
                      cross(p01 - p11, p10 - p11), cross(p00 - p01, p11 - p01)])
    t = phi[..., 1]
    return bool(np.all(areas > min_area) and np.all((t >= -eps) & (t <= 1 + eps)))


class NumpyRelax:
    """Relaxation of the map from reference `f` to deformed `g` on an `ns x nt` periodic grid."""

    def __init__(self, f, g, ns, nt, solver="spsolve", tikhonov=1e-3, memory=5, keep_ring_rotation=True):
        self.f, self.g, self.ns, self.nt = f, g, ns, nt
        self.solver, self.tikhonov, self.memory = solver, tikhonov, memory
        S, T = np.meshgrid(np.arange(ns) / ns, np.arange(nt) / (nt - 1), indexing="ij")
        self.st = np.stack([S, T], -1)
        P = f(self.st)
        self.Bref = _frame(_jacobian(f, self.st))
        self.X = _project(self.Bref, P)
        j = np.arange(nt)[None, :, None] + OFFSETS[None, None, :, 1]
        self.w = np.broadcast_to((j >= 0) & (j < nt), (ns, nt, 8)).astype(float)
        self.min_area = 1e-3 * 0.5 / (ns * (nt - 1))
        # sparsity pattern of the edge rows: centre u, neighbour v, components (c, a)
        idx = np.arange(ns * nt).reshape(ns, nt)
        self.u_idx = np.broadcast_to(idx[:, :, None], (ns, nt, 8))
        self.v_idx = neighbours(idx)
        mask = np.ones((ns, nt, 2))
        mask[:, 0, 1] = mask[:, -1, 1] = 0.0  # rings slide: d_t = 0 on t = 0, 1
        self.free = np.flatnonzero(mask.reshape(-1))
        # rings slide but keep their mean rotation (jaxstrain's boundary="slide"): sum of d_s = 0 per ring
        self.ring_rows = None
        if keep_ring_rotation:
            pos = {c: k for k, c in enumerate(self.free)}
            rows = [[pos[2 * (i * nt + j)] for i in range(ns)] for j in (0, nt - 1)]
            self.ring_rows = sp.csr_matrix(
                (np.ones(2 * ns), (np.repeat([0, 1], ns), np.ravel(rows))), shape=(2, len(self.free)))

    def local(self, phi):
        """Strain at `phi` and the filtered targets. Returns a dict (E1, E2, energy, variation, T, Q, Jg, Bdef, Y)."""
        stw = phi.copy()
        stw[..., 0] %= 1.0
        Q, Jg = self.g(stw), _jacobian(self.g, stw)
        Bdef = _frame(Jg)
        Y = _project(Bdef, Q)
        w = self.w[..., None, None]
        F = np.sum(w * Y[..., :, None] * self.X[..., None, :], 2) @ np.linalg.inv(
            np.sum(w * self.X[..., :, None] * self.X[..., None, :], 2))
        green = 0.5 * (np.swapaxes(F, -1, -2) @ F - np.eye(2))
        ev, vec = np.linalg.eigh(green)
        E1, E2, a1 = ev[..., 1], ev[..., 0], vec[..., :, 1]
        dir1 = np.einsum("...ij,...j->...i", self.Bref, a1)
        wsum = self.w.sum(-1)
        mE1 = np.sum(self.w * neighbours(E1), -1) / wsum
        mE2 = np.sum(self.w * neighbours(E2), -1) / wsum
        a = np.einsum("...ji,...kj->...ki", self.Bref, neighbours(dir1))
        M = np.einsum("...k,...ki,...kj->...ij", self.w, a, a)
        _, mv = np.linalg.eigh(M)
        v1, v2 = mv[..., :, 1], mv[..., :, 0]
        U = (np.sqrt(np.maximum(1 + 2 * mE1, 0))[..., None, None] * v1[..., :, None] * v1[..., None, :]
             + np.sqrt(np.maximum(1 + 2 * mE2, 0))[..., None, None] * v2[..., :, None] * v2[..., None, :])
        u_, _, vt = np.linalg.svd(F)
        T = (u_ @ vt) @ U
        return {"E1": E1, "E2": E2, "energy": float(np.mean(E1**2 + E2**2)),
                "variation": float(np.mean((E1 - mE1) ** 2 + (E2 - mE2) ** 2)),
                "T": T, "Jg": Jg, "Bdef": Bdef, "Y": Y}

    def global_step(self, loc):
        """Displacements `d` (ns, nt, 2) of the linearised least-squares problem."""
        ns, nt = self.ns, self.nt
        Bdef, Jg = loc["Bdef"], loc["Jg"]
        sw = np.sqrt(self.w)[..., None, None]
        C_uv = sw * np.einsum("uvji,uvkjl->uvkil", Bdef, neighbours(Jg))  # (ns,nt,8,2,2)
        C_uu = sw * np.einsum("uvji,uvjl->uvil", Bdef, Jg)[:, :, None]
        rows = np.arange(ns * nt * 8 * 2).reshape(ns, nt, 8, 2, 1)
        rows = np.broadcast_to(rows, (ns, nt, 8, 2, 2))
        a = np.arange(2)
        col_v = np.broadcast_to(2 * self.v_idx[..., None, None] + a, rows.shape)
        col_u = np.broadcast_to(2 * self.u_idx[..., None, None] + a, rows.shape)
        n_edge = ns * nt * 16
        # Tikhonov rows, mu relative to the edge part of the normal matrix's diagonal
        mu = self.tikhonov * (np.sum(C_uv**2) + np.sum(np.broadcast_to(C_uu, C_uv.shape) ** 2)) / np.sum(Jg**2)
        t_rows = n_edge + np.arange(ns * nt * 3).reshape(ns, nt, 3, 1)
        t_rows = np.broadcast_to(t_rows, (ns, nt, 3, 2))
        t_cols = np.broadcast_to(2 * np.arange(ns * nt).reshape(ns, nt, 1, 1) + a, (ns, nt, 3, 2))
        data = np.concatenate([C_uv.ravel(), -np.broadcast_to(C_uu, C_uv.shape).ravel(),
                               np.sqrt(mu) * Jg.ravel()])
        r = np.concatenate([rows.ravel(), rows.ravel(), t_rows.ravel()])
        c = np.concatenate([col_v.ravel(), col_u.ravel(), t_cols.ravel()])
        A = sp.csr_matrix((data, (r, c)), shape=(n_edge + 3 * ns * nt, 2 * ns * nt))[:, self.free]
        TX = np.einsum("...ij,...kj->...ki", loc["T"], self.X)
        b = np.concatenate([(-np.sqrt(self.w)[..., None] * (loc["Y"] - TX)).ravel(), np.zeros(3 * ns * nt)])
        if self.solver == "lsqr":
            if self.ring_rows is not None:  # the ring condition as a heavily weighted row
                w = 1e3 * np.sqrt(mu)
                A = sp.vstack([A, w * self.ring_rows])
                b = np.concatenate([b, np.zeros(2)])
            x = spla.lsqr(A, b, atol=1e-8, btol=1e-8)[0]
        elif self.ring_rows is not None:  # KKT system of the equality-constrained normal equations
            C = self.ring_rows
            K = sp.bmat([[A.T @ A, C.T], [C, None]]).tocsc()
            x = spla.spsolve(K, np.concatenate([A.T @ b, np.zeros(2)]))[: A.shape[1]]
        else:
            x = spla.spsolve((A.T @ A).tocsc(), A.T @ b)
        d = np.zeros(2 * ns * nt)
        d[self.free] = x
        return d.reshape(ns, nt, 2)

    def _safe(self, phi, d, max_halvings=12):
        alpha = 1.0
        for _ in range(max_halvings + 1):
            if cell_ok(phi + alpha * d, self.min_area):
                return phi + alpha * d, True
            alpha *= 0.5
        return phi, False

    def run(self, phi0=None, max_iterations=200, rtol=1e-6, atol=1e-10, fixed_iterations=None):
        """Iterate until the energy settles (or exactly `fixed_iterations` times).

        **Returns:** `(phi, info)`, info with `iterations`, `energy` and
        `variation` histories and the last strain (`E1`, `E2`).
        """
        phi = self.st.copy() if phi0 is None else phi0.copy()
        n_max = max_iterations if fixed_iterations is None else fixed_iterations
        dX, dF = [], []
        x_prev = f_prev = None
        fnorm_prev, E_prev = np.inf, np.inf
        hist_E, hist_V = [], []
        for k in range(n_max):
            loc = self.local(phi)
            E = loc["energy"]
            hist_E.append(E)
            hist_V.append(loc["variation"])
            if fixed_iterations is None and k > 0 and abs(E - E_prev) <= atol + rtol * abs(E):
                break
            E_prev = E
            f = self.global_step(loc)
            fnorm = np.linalg.norm(f)
            if self.memory > 0 and x_prev is not None:
                dX.append(phi - x_prev)
                dF.append(f - f_prev)
                dX, dF = dX[-self.memory:], dF[-self.memory:]
            if fnorm > 2.0 * fnorm_prev:
                dX, dF = [], []
            x_prev, f_prev, fnorm_prev = phi, f, fnorm
            cand = phi + f
            if dF:
                Fm = np.stack([v.ravel() for v in dF])
                Xm = np.stack([v.ravel() for v in dX])
                G = Fm @ Fm.T
                G += np.eye(len(dF)) * 1e-10 * np.max(np.diag(G))
                gamma = np.linalg.solve(G, Fm @ f.ravel())
                cand = phi + f - (gamma @ (Xm + Fm)).reshape(phi.shape)
            if cell_ok(cand, self.min_area):
                phi = cand
            else:
                dX, dF = [], []
                phi, ok = self._safe(phi, f)
                if not ok:
                    break
        return phi, {"iterations": len(hist_E), "energy": hist_E, "variation": hist_V,
                     "E1": loc["E1"], "E2": loc["E2"]}
