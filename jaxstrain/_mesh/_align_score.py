"""Scores of candidate alignments (`align`): how well `reference(st)` and `deformed(T(st))` agree.

Two similarity- or affine-invariant distances of corresponding sample points, and the two
samplers that turn every candidate transform into such a point set cheaply: `TubeScorer`
(the deformed tube sampled once, every shift a gather) and `DiskScorer` (the deformed disk's
harmonic map factorised once, every boundary placement a product).
"""

from __future__ import annotations

import numpy as np

from ._checks import face_areas

CRITERIA = ("procrustes", "affine")
# The disk's coarse scan of boundary offsets scores at most this many deformed vertices (the
# refinement all of them).
COARSE_VERTICES = 600


def circ(x):
    """Signed circular difference in (-1/2, 1/2]."""
    return x - np.round(x)


def mesh_arrays(m):
    """`(V, F, uv)` of a `MeshSurface` as float64 / int64 NumPy arrays."""
    return np.asarray(m.V, np.float64), np.asarray(m.F, np.int64), np.asarray(m.uv, np.float64)


def _eval(surface, st, center):
    """`surface(st)` as float64 NumPy, minus `center` (keeps float32 offsets out of the sums)."""
    return np.asarray(surface(np.asarray(st, np.float32)), np.float64) - center


def procrustes(A, B, w, improper=False):
    """Similarity-invariant Procrustes distances between point sets A (C|1, n, 3), B (C|1, n, 3).

    Weighted (w (n,), sum 1), centred, each scaled to unit weighted RMS; `rho` is the largest
    `trace(R M)` over proper rotations `R` (Kabsch with the reflection case), and the distance is
    `sqrt(1 - rho^2)`: the RMS residual of the best similarity fit of B onto A relative to A's
    RMS (0: equal up to a similarity; 1: unrelated). `improper` (bool or (C,)): over the improper
    orthogonal maps of R^3 instead of the rotations (a mirror image; the sphere's alignment).
    **Returns:** (C,).
    """
    rho = correlations(A, B, w)
    return fit_distance(np.where(np.asarray(improper, bool), rho[1], rho[0]))


def correlations(A, B, w):
    """`(rho_proper, rho_improper)` (2, C): the largest correlations of `procrustes` over
    rotations and over improper orthogonal maps."""
    A = A - np.einsum("n,cnd->cd", w, A)[:, None]
    B = B - np.einsum("n,cnd->cd", w, B)[:, None]
    na = np.sqrt(np.einsum("n,cnd->c", w, A * A))
    nb = np.sqrt(np.einsum("n,cnd->c", w, B * B))
    return kabsch_correlations(np.matmul(np.swapaxes(A * w[None, :, None], 1, 2), B), na, nb)


def kabsch_correlations(M, na, nb):
    """`(rho_proper, rho_improper)` (2, C) from the weighted cross-covariances `M` (C, 3, 3) of
    centred point sets and their weighted RMS sizes `na`, `nb` (C,)."""
    sv = np.linalg.svd(M, compute_uv=False)
    d = np.sign(np.linalg.det(M)) * sv[:, 2]
    den = np.maximum(na * nb, np.finfo(float).tiny)
    return np.stack([sv[:, 0] + sv[:, 1] + d, sv[:, 0] + sv[:, 1] - d]) / den


def fit_distance(rho):
    """The Procrustes distance `sqrt(1 - rho^2)` of a correlation `rho`."""
    return np.sqrt(np.clip(1.0 - rho * rho, 0.0, None))


def affine(A, B, w):
    """Affine-invariant distance: RMS residual of the best affine fit of B onto A (least squares,
    3x3 + translation) relative to A's RMS; a fit that needs a mirror (det < 0) scores 1.
    A, B (C|1, n, 3). **Returns:** (C,)."""
    A = A - np.einsum("n,cnd->cd", w, A)[:, None]
    B = B - np.einsum("n,cnd->cd", w, B)[:, None]
    Bw = np.swapaxes(B * w[None, :, None], 1, 2)  # C, 3, n
    BB, BA = np.matmul(Bw, B), np.matmul(Bw, A)
    L = np.linalg.solve(BB, BA)
    na2 = np.einsum("n,cnd->c", w, A * A)
    res = na2 - np.einsum("cij,cij->c", BA, L)
    out = np.sqrt(np.clip(res / na2, 0.0, None))
    return np.where(np.linalg.det(L) > 0, out, 1.0)


def score_points(X, Y, w, criterion):
    """Scores (C,) of the sample sets X, Y (C|1, n, 3) under `criterion` (see `CRITERIA`)."""
    return procrustes(X, Y, w) if criterion == "procrustes" else affine(X, Y, w)


# ---------------------------------------------------------------------------------------------
# tube: s shift x reflection x loop swap


TUBE_CLASSES = ((False, False), (True, False), (False, True), (True, True))  # (reflected, swapped)


class TubeScorer:
    """Scores `reference(st)` vs `deformed(T(st))` on a sample grid for tube transforms
    `T(s, t) = (+-s + shift, t or 1 - t)`.

    Reference samples: `ns x nt` points, `s_i = i/ns`, `t_j = (j + 1/2)/nt` (a set that
    `t -> 1 - t` maps onto itself), weighted by their area. The deformed mesh is sampled once on
    `refine * ns` columns at the same `t`, so that every shift `m / (refine * ns)`, reflection
    and loop swap is a gather of those samples.
    """

    def __init__(self, reference, deformed, ns=32, nt=16, refine=8):
        self.ns, self.nt, self.nf, self.refine = ns, nt, refine * ns, refine
        self.cr = np.asarray(reference.V, np.float64).mean(0)
        self.cd = np.asarray(deformed.V, np.float64).mean(0)
        self.t = (np.arange(nt) + 0.5) / nt
        st = np.stack(np.meshgrid(np.arange(ns) / ns, self.t, indexing="ij"), -1)
        self.X = _eval(reference, st, self.cr)  # ns, nt, 3
        Ps = (np.roll(self.X, -1, axis=0) - np.roll(self.X, 1, axis=0)) * (ns / 2)
        Pt = np.gradient(self.X, 1.0 / nt, axis=1)
        area = np.linalg.norm(np.cross(Ps, Pt), axis=-1)
        self.w = (area / area.sum()).ravel()
        stf = np.stack(np.meshgrid(np.arange(self.nf) / self.nf, self.t, indexing="ij"), -1)
        self.Yf = _eval(deformed, stf, self.cd)  # nf, nt, 3
        self.deformed = deformed
        self.shifts = np.arange(self.nf) / self.nf

    def _score(self, Y, criterion):
        """Scores (C,) of deformed samples Y (C, ns, nt, 3)."""
        return score_points(self.X.reshape(1, -1, 3), Y.reshape(len(Y), -1, 3), self.w, criterion)

    def scan(self, criterion):
        """Scores (4, nf) of every class (`TUBE_CLASSES`) x every shift `m / nf`."""
        i, m = np.arange(self.ns), np.arange(self.nf)
        out = np.empty((len(TUBE_CLASSES), self.nf))
        for c, (refl, swap) in enumerate(TUBE_CLASSES):
            cols = np.mod(m[:, None] + (-1 if refl else 1) * self.refine * i[None], self.nf)
            rows = np.arange(self.nt)[::-1] if swap else np.arange(self.nt)
            Y = self.Yf[cols][:, :, rows]  # nf, ns, nt, 3
            for lo in range(0, self.nf, 128):
                out[c, lo : lo + 128] = self._score(Y[lo : lo + 128], criterion)
        return out

    def evaluate(self, transforms, criterion):
        """Scores (C,) of transforms `(shift, reflected, swapped)` by direct evaluation."""
        st = np.stack(np.meshgrid(np.arange(self.ns) / self.ns, self.t, indexing="ij"), -1)
        pts = []
        for shift, refl, swap in transforms:
            ss = np.mod((-st[..., 0] if refl else st[..., 0]) + shift, 1.0)
            pts.append(np.stack([ss, 1.0 - st[..., 1] if swap else st[..., 1]], -1))
        return self._score(_eval(self.deformed, np.stack(pts), self.cd), criterion)


# ---------------------------------------------------------------------------------------------
# disk: where the boundary starts on the square, and its direction


def square_perimeter(q):
    """Points on the boundary of [0,1]^2 at perimeter fraction q in [0, 1), counter-clockwise from
    (0, 0), 1/4 per side. q (...,) -> (..., 2)."""
    q = np.mod(q, 1.0) * 4.0
    side = np.minimum(np.floor(q), 3).astype(np.int64)
    corner = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    dirs = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    return corner[side] + (q - side)[..., None] * dirs[side]


class DiskScorer:
    """Scores boundary placements of a disk's harmonic map onto the square.

    The deformed mesh's harmonic map is linear in its boundary values: `uv_interior =
    Hm @ uv_boundary` with `Hm = -K_ii^{-1} K_ib` (the Laplacian with `weights`, factorised once
    with `splu`), so each candidate (start offset `theta`, direction) costs a product with the
    boundary values. The candidate uv of deformed vertex `j` is compared with the reference
    surface there: `reference(uv_c[j])` vs `deformed.V[j]` (the reference sampled once on an
    `r x r` grid, bilinear), weighted by the deformed mesh's vertex areas.
    """

    def __init__(self, reference, deformed, r=96, weights="cotan"):
        import igl
        import scipy.sparse as sp
        from scipy.sparse.linalg import splu

        from ._param import _weights

        Vd, Fd, _ = mesh_arrays(deformed)
        self.Vd, self.Fd = Vd, Fd
        loop = np.asarray(igl.boundary_loop(Fd), np.int64)  # the longest loop (a disk has one)
        self.loop = loop
        seg = np.linalg.norm(Vd[np.roll(loop, -1)] - Vd[loop], axis=1)
        self.arc = np.concatenate([[0.0], np.cumsum(seg)[:-1]]) / seg.sum()
        self.inner = np.setdiff1d(np.arange(len(Vd)), loop)
        W = _weights(Vd, Fd, weights)
        K = (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()
        lu = splu(K[self.inner][:, self.inner].tocsc())
        Kib = np.asarray(K[self.inner][:, loop].todense())
        # one column at a time: a many-column solve goes through multi-threaded BLAS, which on a
        # loaded 2-core machine took 0.2-2 s instead of 0.02 s (this loop: 0.05-0.1 s at 3k faces)
        self.Hm = -np.stack([lu.solve(Kib[:, j]) for j in range(Kib.shape[1])], axis=1)
        self.Y = (Vd - Vd.mean(0))[None]  # 1, nv, 3
        a = np.repeat(face_areas(Vd, Fd) / 3.0, 3)
        self.w = np.bincount(Fd.ravel(), weights=a, minlength=len(Vd))
        self.w /= self.w.sum()
        self.subset = np.linspace(0, len(Vd) - 1, min(len(Vd), COARSE_VERTICES)).round().astype(np.int64)
        self.r = r
        g = np.linspace(0.0, 1.0, r)
        Vr = np.asarray(reference.V, np.float64)
        self.Rf = _eval(reference, np.stack(np.meshgrid(g, g, indexing="ij"), -1), Vr.mean(0)).reshape(-1, 3)

    def from_boundary(self, B):
        """uv (C, nv, 2) of the harmonic maps with boundary values B (C, n_loop, 2)."""
        C = len(B)
        inner = self.Hm @ np.moveaxis(B, 0, 1).reshape(len(self.loop), 2 * C)  # n_inner, 2C
        uv = np.empty((C, len(self.Vd), 2))
        uv[:, self.loop] = B
        uv[:, self.inner] = np.moveaxis(inner.reshape(len(self.inner), C, 2), 1, 0)
        return np.clip(uv, 0.0, 1.0)

    def boundary(self, thetas, reflected):
        """Boundary uv (C, n_loop, 2) for offsets `thetas` (C,) in one direction: the boundary
        laid on the square by arc length, the corner (0, 0) at arc fraction `theta`."""
        thetas = np.atleast_1d(np.asarray(thetas, float))
        d = -1.0 if reflected else 1.0
        return square_perimeter(d * (self.arc[None, :] - thetas[:, None]))

    def uv(self, thetas, reflected):
        """Candidate uv (C, nv, 2) for offsets `thetas` (C,) and one direction."""
        return self.from_boundary(self.boundary(thetas, reflected))

    def ear_tips(self) -> np.ndarray:
        """Positions in `loop` of the tips of the boundary ears (faces with all three vertices on
        the loop, two of their edges on it: `MeshSurface` keeps those at its own corners). A
        layout that puts a tip on a straight side of the square makes its ear zero-area."""
        pos = np.full(len(self.Vd), -1)
        pos[self.loop] = np.arange(len(self.loop))
        n = len(self.loop)
        tips = []
        for f in self.Fd[(pos[self.Fd] >= 0).all(axis=1)]:
            for m in range(3):
                a, b, c = pos[f[(m + 2) % 3]], pos[f[m]], pos[f[(m + 1) % 3]]
                if {(b - a) % n, (c - b) % n} == {1} or {(a - b) % n, (b - c) % n} == {1}:
                    tips.append(int(b))
        return np.asarray(sorted(set(tips)), np.int64)

    def snapped(self, theta, reflected, tips=()):
        """The layout of `MeshSurface`'s own parameterisation: the four corners on the boundary
        vertices nearest to arc fractions `theta + k/4` (`theta - k/4` reversed), each side by
        arc length between them; `tips` (positions in `loop`, `ear_tips`) each take the place
        of the corner nearest to them. **Returns:** `(uv (1, nv, 2) or None, offset)`, `offset`
        the arc fraction of the corner (0, 0) vertex."""
        d = -1.0 if reflected else 1.0
        rel = np.mod(d * (self.arc - theta), 1.0)  # perimeter fraction of each loop vertex
        slots = np.array([0.0, 0.25, 0.5, 0.75])
        corners = np.abs(circ(rel[None, :] - slots[:, None])).argmin(1)
        taken = set()
        for tip in tips:
            k = int(np.abs(circ(rel[tip] - slots)).argmin())
            if k in taken:
                return None, theta
            corners[k] = tip
            taken.add(k)
        if len(set(corners.tolist())) < 4:
            return None, theta
        r0 = rel[corners[0]]
        knots = np.mod(rel[corners] - r0, 1.0)
        knots[0] = 0.0
        if not np.all(np.diff(knots) > 0):
            return None, theta
        q = np.interp(np.mod(rel - r0, 1.0), np.r_[knots, 1.0], [0.0, 0.25, 0.5, 0.75, 1.0])
        return self.from_boundary(square_perimeter(q)[None]), float(self.arc[corners[0]])

    def _ref_at(self, uv):
        """Bilinear samples of the reference at uv (..., 2) -> (..., 3)."""
        r = self.r
        x = uv * (r - 1)
        i = np.clip(np.floor(x).astype(np.int64), 0, r - 2)
        f = x - i
        k = i[..., 0] * r + i[..., 1]  # flat index of the lower-left sample
        fs, ft = f[..., 0], f[..., 1]
        out = np.take(self.Rf, k, axis=0) * ((1 - fs) * (1 - ft))[..., None]
        out += np.take(self.Rf, k + r, axis=0) * (fs * (1 - ft))[..., None]
        out += np.take(self.Rf, k + 1, axis=0) * ((1 - fs) * ft)[..., None]
        out += np.take(self.Rf, k + r + 1, axis=0) * (fs * ft)[..., None]
        return out

    def score(self, thetas, reflected, criterion, coarse=False):
        """Scores (C,) of the candidate offsets `thetas` in one direction (`coarse`: on at most
        `COARSE_VERTICES` vertices, for the scan)."""
        return self.score_uv(self.uv(thetas, reflected), criterion, coarse)

    def score_uv(self, uv, criterion, coarse=False):
        """Scores (C,) of candidate deformed uv (C, nv, 2)."""
        out = np.empty(len(uv))
        sub = self.subset if coarse else slice(None)
        Y, w = self.Y[:, sub], self.w[sub]
        w = w / w.sum()
        for lo in range(0, len(uv), 32):
            out[lo : lo + 32] = score_points(self._ref_at(uv[lo : lo + 32, sub]), Y, w, criterion)
        return out
