"""Scores of candidate orthogonal maps of the sphere for `align_sphere` (issue 26: the alignment
was most of a re-meshed pair's warm time): the scan of thousands at once, and the local models
that `_sphere_refine` steps with.

Scores (`procrustes_distance`, the module docstring of `_sphere_align`) compare `reference(p)`
with `deformed(R p)` on a cubed-sphere sample grid `p`. The grid is symmetric under the cube's
48 orthogonal maps `S` (signed permutations: `S p_i` is another grid point, with that point's own
weight on the reference side), so `deformed(R S p)` is `deformed(R p)` read in another order:
the scan's candidates are ~100 rotations `R` each composed with all 48 `S` (`scan_rotations`),
one evaluation of the deformed surface per `R` (the candidates before, 1200 rotations and their
reflections, took one per candidate: 1.04M points for the proper and improper fits against 21k
now), and the proper and the improper fit of R^3 both come from one 3 x 3 matrix per candidate.

`SphereScorer.local` evaluates `deformed(R p)` with its Jacobian for a batch of `R` (in chunks
of `CHUNK` rotations: one compiled program per mesh); the samples at `R exp(delta)` are to first
order `B + G delta` (exact inside each triangle of a mesh), reduced to the statistics of the
Procrustes score's model (`_sphere_refine`).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._surfaces._cubed_sphere import FACE_FRAMES, cubed_sphere
from .._util.arrays import device_array
from .._util.derived import derived
from ._align_score import fit_distance, kabsch_correlations
from ._align_score import procrustes as procrustes_distance  # (with `improper`: a mirror image)

MIRROR = np.diag([1.0, 1.0, -1.0])
CHUNK = 6  # rotations per evaluation of the deformed surface and its Jacobian


def _octahedral():
    import itertools

    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            S = np.zeros((3, 3))
            S[np.arange(3), perm] = signs
            out.append(S)
    return np.array(out)  # the identity first


OCTAHEDRAL = _octahedral()  # (48, 3, 3): the signed permutations (24 rotations, 24 reflections)


def super_fibonacci_rotations(n: int) -> np.ndarray:
    """`n` rotation matrices (n, 3, 3) spread evenly over SO(3) (Alexa 2022)."""
    s = np.arange(n) + 0.5
    phi, psi = np.sqrt(2.0), 1.533751168755204288118041
    r, R = np.sqrt(s / n), np.sqrt(1.0 - s / n)
    a, b = 2 * np.pi * s / phi, 2 * np.pi * s / psi
    return quaternion_matrices(r * np.sin(a), r * np.cos(a), R * np.sin(b), R * np.cos(b))


def quaternion_matrices(w, x, y, z) -> np.ndarray:
    """The rotation matrices (n, 3, 3) of the unit quaternions `w + x i + y j + z k` (n,)."""
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def scan_rotations(n: int):
    """The scan's candidates: `(reps (K, 3, 3), candidates (48 K, 3, 3))`, `candidates[48 j +
    s] = reps[j] @ OCTAHEDRAL[s]`: of `n` super-Fibonacci rotations those nearer the identity than
    any of their turns `R S` by the cube's rotations (K ~ n / 24), each composed with the cube's
    48 orthogonal maps. The rotations among them (24 K) cover SO(3) about as evenly as `n`
    super-Fibonacci rotations (measured at n = 2400: every rotation within 17.3 degrees of one,
    9.05 on average; 16.1 and 9.08 for the 2400 themselves), and the sample grid's symmetry
    makes each representative's 48 candidates one evaluation of the deformed surface."""
    R = super_fibonacci_rotations(n)
    tr = np.einsum("kij,sji->ks", R, OCTAHEDRAL[np.linalg.det(OCTAHEDRAL) > 0])
    reps = R[tr[:, 0] >= tr.max(axis=1) - 1e-12]
    return reps, np.matmul(reps[:, None], OCTAHEDRAL[None]).reshape(-1, 3, 3)


def rotvec_exp(omega):
    """The rotation matrix `exp([omega]x)` of a rotation vector (3,)."""
    th = float(np.linalg.norm(omega))
    K = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K


def _tangent_frames(q):
    """`tangent_frame` (`_surfaces._sphere`) on the host: its columns `(t1, t2)` (..., 3) at the
    unit vectors `q` (..., 3) (the same arithmetic per coordinate as on whole vectors, so the
    same bits, without NumPy's loops over axes of length 3)."""
    idx = np.argmax(q @ FACE_FRAMES[:, 0].T, axis=-1)
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    ex, ey, ez = (_E1[i][idx] for i in range(3))
    dot = ex * x + ey * y + ez * z
    a, b, c = ex - dot * x, ey - dot * y, ez - dot * z
    norm = np.sqrt(a * a + b * b + c * c)
    a, b, c = a / norm, b / norm, c / norm
    return np.stack([a, b, c], axis=-1), np.stack([y * c - z * b, z * a - x * c, x * b - y * a], axis=-1)


_E1 = tuple(np.ascontiguousarray(FACE_FRAMES[:, 1, i]) for i in range(3))  # the frames' first axes


def _unit(q):
    """`q / |q|` (..., 3) per coordinate (the same bits as `np.linalg.norm(q, axis=-1)`)."""
    x, y, z = q[..., 0], q[..., 1], q[..., 2]
    norm = np.sqrt(x * x + y * y + z * z)
    return np.stack([x / norm, y / norm, z / norm], axis=-1)


@functools.lru_cache(maxsize=4)
def _grid_symmetry(n: int) -> np.ndarray:
    """`inv` (48, N): the cubed-sphere grid `p` (N points) is symmetric under the cube's
    orthogonal maps, `S_s p_inv[s, m] = p_m`."""
    from scipy.spatial import cKDTree

    p = np.asarray(cubed_sphere(n).points, np.float64)
    dist, perm = cKDTree(p).query(np.einsum("sij,nj->sni", OCTAHEDRAL, p))  # S_s p_i = p_perm[s, i]
    assert dist.max() < 1e-9 and all(len(np.unique(q)) == len(p) for q in perm)
    return np.argsort(perm, axis=1)


def _reference_samples(reference, n, dtype):
    """What a `SphereScorer` takes from the reference (once per surface): the grid points `p`,
    their area weights `w`, the samples `A` (1, N, 3), centred and weighted `Aw`, their RMS
    `na` and `sqrt(w)` (host arrays, read-only)."""
    g = cubed_sphere(n)
    p = np.asarray(g.points, np.float64)
    P, J = reference.point_and_jacobian(device_array(p, dtype))
    J = np.asarray(J, np.float64)
    area = np.linalg.norm(np.cross(J[..., 0], J[..., 1]), axis=-1) * g.cell_areas
    w = area / area.sum()
    A = np.asarray(P, np.float64)[None]
    Ac = A[0] - w @ A[0]
    Aw, na = Ac * w[:, None], float(np.sqrt(w @ np.sum(Ac * Ac, axis=1)))
    out = (p, w, A, Aw, na, np.sqrt(w))
    for a in out:
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
    return out


class SphereScorer:
    """Samples of the reference (`cubed_sphere(n)`, area weights) and the candidates' scores on
    the deformed surface."""

    def __init__(self, reference, deformed, n):
        self.dtype = jnp.result_type(float)
        self.p, self.w, self.A, self.Aw, self.na, self.sw = derived(
            reference, ("sphere-scorer", n, self.dtype), lambda: _reference_samples(reference, n, self.dtype),
            *jax.tree.leaves(reference),
        )
        self.deformed = deformed
        self.n = n

    def _points(self, Rs):
        q = np.matmul(self.p, np.swapaxes(Rs, 1, 2)).reshape(-1, 3)
        B = self.deformed(device_array(q, self.dtype))
        return np.asarray(B, np.float64).reshape(len(Rs), -1, 3)

    def score(self, Rs, improper=False):
        """Scores (C,) of orthogonal maps `Rs` (C, 3, 3) (`improper`: fits of R^3 through a
        reflection)."""
        Rs = np.asarray(Rs, np.float64).reshape(-1, 3, 3)
        return procrustes_distance(self.A, self._points(Rs), self.w, improper)

    def scan(self, reps):
        """Scores of the candidates `reps[j] @ OCTAHEDRAL[s]` (`scan_rotations`: index
        `48 j + s`) by rotations and by improper maps of R^3: `(proper, improper)`, each
        (48 K,), from one evaluation of the deformed surface per representative (K, 3, 3)."""
        B = self._points(np.asarray(reps, np.float64))  # (K, n, 3)
        K, n = B.shape[:2]
        # the scan's weights and weighted reference samples in the order that pairs them with
        # deformed(R p_m): sample i = inv[s, m] for the candidate R S_s
        inv = _grid_symmetry(self.n)
        Ws, As = self.w[inv], np.swapaxes(self.Aw[inv], 1, 2)  # (48, n), (48, 3, n)
        Bf = np.moveaxis(B, 0, 1).reshape(n, 3 * K)
        # candidate (j, s) sees deformed(R_j p_perm[s, i]) at sample i
        M = (As.reshape(-1, n) @ Bf).reshape(48, 3, K, 3).transpose(2, 0, 1, 3)
        mean = (Ws @ Bf).reshape(48, K, 3)
        nb2 = Ws @ np.sum(B * B, axis=-1).T - np.sum(mean * mean, axis=-1)  # (48, K)
        rho = kabsch_correlations(M.reshape(-1, 3, 3), self.na, np.sqrt(np.maximum(nb2.T.ravel(), 0.0)))
        return fit_distance(rho[0]), fit_distance(rho[1])

    def local(self, Rs):
        """The local models `(Ms (C, 4, 3, 3), H (C, 4, 4))` at `Rs` (C, 3, 3): with `X = (B, G_1,
        G_2, G_3)` the centred deformed samples and their derivatives along `R exp(delta)` (the
        derivative of a surface at `q` along a tangent vector `v` is `J T(q)^T v`), `H` their
        weighted Gram matrix and `Ms[a]` the weighted products of the reference samples with
        `X[a]`: `M(delta) = Ms[0] + delta . Ms[1:]`, `nb^2(delta) = y^T H y` (`y = (1, delta)`);
        at `delta = 0` the score exactly."""
        Rs = np.asarray(Rs, np.float64).reshape(-1, 3, 3)
        C, n = len(Rs), len(self.p)
        # in batches of CHUNK rotations (the last one padded): one program shape per mesh
        Cp = -(-C // CHUNK) * CHUNK
        Rp = np.concatenate([Rs, np.broadcast_to(Rs[:1], (Cp - C, 3, 3))])
        # rounded to the device's dtype here (what `device_array` sends), so that the host's
        # work below runs while the device evaluates (no round trip for the rounded points)
        qd = np.matmul(self.p, np.swapaxes(Rp, 1, 2)).astype(np.dtype(self.dtype), copy=False)
        out = [self.deformed.point_and_jacobian(device_array(qq)) for qq in qd.reshape(-1, CHUNK * n, 3)]
        q = qd[:C].astype(np.float64)
        t1, t2 = _tangent_frames(_unit(q))
        # d q / d delta_k = R (e_k x p) = det(R) r_k x q (r_k = R e_k), whose frame coordinates
        # are det(R) T^T (r_k x q) = det(R) (r_k . t2, -r_k . t1); its image is J times those
        det = np.sign(np.linalg.det(Rs))[:, None, None, None]
        a = det * np.swapaxes(np.matmul(t2, Rs), 1, 2)[..., None]  # (C, 3, n, 1)
        b = det * np.swapaxes(np.matmul(t1, Rs), 1, 2)[..., None]
        X = np.empty((C, 4, n, 3))
        X[:, 0] = np.concatenate([np.asarray(o[0]) for o in out])[: C * n].reshape(C, n, 3)
        J = np.concatenate([np.asarray(o[1]) for o in out])[: C * n].astype(np.float64)
        # d B / d delta_k = J (a_k, -b_k) (C, 3, n, 3), over the flattened (n, 3) samples: the
        # frame coordinates repeated per component (NumPy is slow broadcasting over an axis of 3)
        J = J.reshape(C, 1, 3 * n, 2)
        G = X.reshape(C, 4, 3 * n)[:, 1:]
        np.multiply(J[..., 0], np.repeat(a[..., 0], 3, axis=-1), out=G)
        G -= J[..., 1] * np.repeat(b[..., 0], 3, axis=-1)
        X -= np.matmul(self.w, X)[:, :, None]
        Xw = (X * self.sw[:, None]).reshape(C, 4, 3 * n)
        H = np.matmul(Xw, np.swapaxes(Xw, 1, 2))
        return np.matmul(self.Aw.T[None, None], X), H
