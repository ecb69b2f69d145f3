"""Area balancing of a bijective spherical map (the algorithm notes, Sec. 9-10): equal area shares
without flipping a triangle, so that a quasi-uniform grid on the sphere resolves the surface."""

from __future__ import annotations

import functools
import time

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator, cg, splu

from ._checks import face_areas
from ._closed import is_bijective, normalize_rows, spherical_areas

REFACTOR_AFTER = 2  # balancing iterations that reuse the caller's preconditioner; later ones refactor


def _pinned_solver(K, pinned):
    """Sparse LU of the SPD matrix `K` (#V by #V, e.g. `-Laplacian`) with rows and columns
    `pinned` removed. Returns `(solve_free, precondition)`: `solve_free(rhs_free)` solves the
    reduced system; `precondition(r)` (#V,) applies it to the free entries and a diagonal scaling
    to the pinned ones (an SPD preconditioner for `K` itself)."""
    nv = K.shape[0]
    free = np.setdiff1d(np.arange(nv), pinned)
    lu = splu(K[free][:, free].tocsc(), permc_spec="MMD_ATA")
    dpin = K.diagonal()[pinned]

    def precondition(r):
        x = np.empty_like(r)
        x[free] = lu.solve(r[free])
        x[pinned] = r[pinned] / dpin
        return x

    return lu.solve, precondition, free


def _face_gradient(X, F, phi, area2, normal):
    """Per-face gradient (#F, 3) of the piecewise-linear `phi` on the flat triangles `X[F]`.

    `area2` (#F,) twice the areas, `normal` (#F, 3) unit normals.
    """
    p0, p1, p2 = X[F[:, 0]], X[F[:, 1]], X[F[:, 2]]
    g = (
        phi[F[:, 0], None] * np.cross(normal, p2 - p1)
        + phi[F[:, 1], None] * np.cross(normal, p0 - p2)
        + phi[F[:, 2], None] * np.cross(normal, p1 - p0)
    )
    return g / area2[:, None]


def _tangent_basis(X):
    """Orthonormal tangent vectors `(b1, b2)` (#V, 3) each at unit vectors `X`."""
    helper = np.where(np.abs(X[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    b1 = np.cross(X, helper)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    return b1, np.cross(X, b1)


def _local_sweep(X, F, target, damping: float = 0.5):
    """One Jacobi sweep of per-vertex Gauss-Newton steps on the face energy
    `sum_f target_f log(a_f / target_f)^2` (chord areas `a`, both normalised), each vertex moving
    in its tangent plane with its neighbours fixed: it removes the mesh-scale roughness of the
    area ratio that the smooth Poisson step cannot see. Returns the displacement (#V, 3)."""
    nv = X.shape[0]
    p = [X[F[:, k]] for k in range(3)]
    cr = np.cross(p[1] - p[0], p[2] - p[0])
    a2 = np.linalg.norm(cr, axis=1)
    n = cr / a2[:, None]
    a = 0.5 * a2
    r = np.log((a / a.sum()) / target)
    b1, b2 = _tangent_basis(X)
    H = np.zeros((nv, 3))  # packed symmetric 2x2: h11, h12, h22
    g = np.zeros((nv, 2))
    for k in range(3):
        v = F[:, k]
        # d a / d x_k = n x (x_{k+2} - x_{k+1}) / 2 for a counter-clockwise triangle
        j = 0.5 * np.cross(n, p[(k + 2) % 3] - p[(k + 1) % 3]) / a[:, None]
        j1 = np.einsum("ij,ij->i", j, b1[v])
        j2 = np.einsum("ij,ij->i", j, b2[v])
        w = target
        H[:, 0] += np.bincount(v, w * j1 * j1, nv)
        H[:, 1] += np.bincount(v, w * j1 * j2, nv)
        H[:, 2] += np.bincount(v, w * j2 * j2, nv)
        g[:, 0] += np.bincount(v, w * r * j1, nv)
        g[:, 1] += np.bincount(v, w * r * j2, nv)
    tr = H[:, 0] + H[:, 2]
    h11 = H[:, 0] + 1e-3 * tr
    h22 = H[:, 2] + 1e-3 * tr
    det = h11 * h22 - H[:, 1] ** 2
    d1 = -(h22 * g[:, 0] - H[:, 1] * g[:, 1]) / det
    d2 = -(h11 * g[:, 1] - H[:, 1] * g[:, 0]) / det
    return damping * (d1[:, None] * b1 + d2[:, None] * b2)


def _quality(X, F):
    """Shape quality (#F,) of the chord triangles: `4 sqrt(3) area / sum(edge^2)` (1: equilateral),
    signed by the orientation (negative when flipped)."""
    p0, p1, p2 = X[F[:, 0]], X[F[:, 1]], X[F[:, 2]]
    det = np.einsum("ij,ij->i", p0, np.cross(p1, p2))
    area = 0.5 * np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
    l2 = np.sum((p1 - p0) ** 2, 1) + np.sum((p2 - p1) ** 2, 1) + np.sum((p0 - p2) ** 2, 1)
    return np.sign(det) * 4 * np.sqrt(3) * area / np.maximum(l2, 1e-300)


def _safe_move(X, F, u, q_old, max_halvings: int, keep: float = 0.0, grade=(0.5, 0.7, 0.85)):
    """`normalize(X + alpha_v u_v)` with per-vertex step lengths `alpha_v`: around every
    triangle that flips (or loses more than `1 - keep` of its shape quality) `alpha` is scaled
    by `grade[0]` on its vertices, `grade[1]` one ring further, `grade[2]` two rings further, and
    this is repeated. A local trust region: a large smooth step is kept where it is harmless
    instead of being halved everywhere for a few triangles, and the graded edge of the damped
    patch keeps it from flipping the triangles around it. (A global `alpha` stalled on a
    40k-face star: 12 iterations, RMS log area 0.57 -> 0.29; a one-ring damping flipped the patch
    edges instead.)

    **Returns:** `(X_new, q_new, alpha (#V,), ok)`; `ok` is False if triangles still flip after
    `max_halvings` rounds (then `X_new` is `X`)."""
    nv = X.shape[0]
    alpha = np.ones(nv)
    q = q_old
    for _ in range(max_halvings + 1):
        Xn = normalize_rows(X + alpha[:, None] * u)
        q = _quality(Xn, F)
        bad = (q <= 0) | (q < keep * q_old)
        if not bad.any():
            return Xn, q, alpha, True
        hit = np.zeros(nv, bool)
        hit[F[bad].ravel()] = True
        factor = np.ones(nv)
        for gfac in grade:
            factor[hit] = np.minimum(factor[hit], gfac)
            grown = np.zeros(nv, bool)
            grown[F[hit[F].any(axis=1)].ravel()] = True
            hit = grown
        alpha *= factor
    return X, q_old, np.zeros(nv), False


def _clamped(L):
    """The Laplacian `L` with its negative off-diagonal (cotangent) weights set to 0."""
    L = L.tocsr()
    W = L - sp.diags(L.diagonal())
    W.data = np.maximum(W.data, 0.0)
    return (W - sp.diags(np.asarray(W.sum(axis=1)).ravel())).tocsr()


def _area_energy(target, a):
    """`sum target * log(target / a)^2` for the normalised areas (`target`, `a` sum to 1)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.log(target / a)
    return float(np.sum(target * lg * lg)) if np.all(a > 0) else np.inf


def balance_area(
    V,
    F,
    X,
    *,
    strength: float = 1.0,
    max_iterations: int = 20,
    tol: float = 0.05,
    sweeps: int = 4,
    max_halvings: int = 8,
    preconditioner=None,
    clamp: bool = False,
    verbose: bool = False,
):
    """Equalise the area density of a bijective spherical map without flipping a triangle.

    Each iteration has two parts (a two-level scheme, like a multigrid cycle):

    1. a damped Newton step for the smooth part of `g = log(A / a)` (`A`: target face areas,
       `a`: spherical face areas, both normalised to sum to 1): solve `Lap phi = g - mean(g)`
       (cotangent Laplacian of the current chord mesh, FEM right-hand side; conjugate gradients
       preconditioned by a sparse LU), move every vertex by the area-weighted mean of the face
       gradients of `phi`, projected onto its tangent plane, and normalise. Step control: around
       triangles that would flip, the step is shortened locally with a graded falloff
       (`_safe_move`); the whole step is halved while the vertex-averaged energy
       `sum_v A_v mean(log(A / a))_v^2` does not decrease;
    2. `sweeps` Jacobi sweeps of per-vertex Gauss-Newton steps on the face energy
       `sum_f A_f log(A_f / a_f)^2` (each vertex in its tangent plane, its neighbours fixed),
       each kept only if nothing flips and the energy decreases: they remove the mesh-scale
       roughness of `g` that the Poisson step cannot see (without them slivers form and the
       iteration stalls near an RMS of 0.1).

    **Arguments:**

    - `V`, `F`: the mesh; `X`: #V by 3 bijective spherical map (no flipped triangle).
    - `strength`: 1 equalises the area density; `s` in (0, 1) targets `A^s a0^(1 - s)` (`a0`
      the start's areas), a compromise between the start's angles and equal area.
    - `max_iterations`: iterations at most.
    - `tol`: stop when the RMS of `log(A / a)` (weighted by `A`) is below this, or when an
      iteration gains less than 2% of it.
    - `sweeps`: local sweeps per iteration.
    - `max_halvings`: rounds of local step shortening per trial step.
    - `preconditioner`: `r -> M^-1 r` (#V,) for the Poisson solves; by default the sparse LU of
      the start's Laplacian (one vertex pinned). A conformal start's Laplacian is close to the
      mesh's own, so `sphere_parameterization` passes the factorisation of its harmonic solve.
    - `clamp`: set negative cotangent weights to 0 in the Poisson step (off: measured worse).
    - `verbose`: print the RMS per iteration.

    **Returns:** `(X, info)`: the balanced map and a dict with `iterations`, `rms_log_area`
    (history, start first), `halvings` (whole-step halvings per iteration, -1: no step),
    `damped` (fraction of vertices whose step was shortened locally), `seconds`.
    """
    t0 = time.perf_counter()
    nv = V.shape[0]
    X = np.array(X, dtype=np.float64)
    if not 0.0 <= strength <= 1.0:
        raise ValueError(f"strength must be in [0, 1], got {strength}")
    if X.shape != V.shape or not is_bijective(X, F):
        raise ValueError(
            "balance_area needs a bijective spherical map X (#V by 3 unit vectors, no flipped "
            "triangle, covering the sphere once), e.g. from conformal_sphere_map"
        )
    a = _shares(X, F)
    A = face_areas(V, F)
    A = A / A.sum()
    if strength < 1.0:
        A = A**strength * a ** (1.0 - strength)
        A = A / A.sum()
    wv = np.bincount(F.ravel(), weights=np.repeat(A, 3), minlength=nv)
    smooth_energy = functools.partial(_smooth_energy, F, A, wv)
    E = _area_energy(A, a)
    hist_rms, halvings, damped = [np.sqrt(E)], [], []
    for _it in range(max_iterations):
        if np.sqrt(E) < tol:
            break
        # the start's factorisation preconditions well only near the start: later iterations
        # refactor the current Laplacian (measured on a 40k-face star: 16 preconditioned steps per
        # solve at the 5th iteration, one with the current factors; 0.6 s -> 0.25 s a solve)
        u, preconditioner = _poisson_direction(
            X, F, np.log(A / a), clamp, None if _it >= REFACTOR_AFTER else preconditioner
        )
        X, a, q, h, d = _poisson_move(X, F, u, a, smooth_energy, max_halvings)
        halvings.append(h)
        damped.append(d)
        for _ in range(sweeps):
            Xn, qn, _, ok = _safe_move(X, F, _local_sweep(X, F, A, 0.5), q, 4)
            if ok:
                an = _shares(Xn, F)
                if _area_energy(A, an) < _area_energy(A, a):
                    X, a, q = Xn, an, qn
        En = _area_energy(A, a)
        gain = 1.0 - np.sqrt(En / E)
        E = En
        hist_rms.append(np.sqrt(E))
        if verbose:
            print(f"balance {_it}: rms log area {np.sqrt(E):.4f}, halvings {halvings[-1]}, "
                  f"damped vertices {damped[-1]:.3f}")
        if gain < 0.02:
            break
    info = dict(
        iterations=len(hist_rms) - 1,
        rms_log_area=np.asarray(hist_rms),
        halvings=np.asarray(halvings),
        damped=np.asarray(damped),
        seconds=time.perf_counter() - t0,
    )
    return X, info


def _shares(X, F):
    """Each spherical triangle's share of the sphere (#F,), summing to 1."""
    return spherical_areas(X, F) / (4 * np.pi)


def _smooth_energy(F, A, wv, a):
    """`sum_v A_v mean(log(A / a))_v^2 / 3` (`wv`: the vertex sums of `A`): the vertex-averaged log
    ratio is what the Poisson step controls and a grid sees, unlike a few rough faces."""
    if np.any(a <= 0):
        return np.inf
    gv = np.bincount(F.ravel(), weights=np.repeat(A * np.log(A / a), 3), minlength=wv.size) / wv
    return float(np.sum(wv * gv * gv) / 3.0)


def _poisson_direction(X, F, g, clamp: bool, preconditioner):
    """`(u (#V, 3), preconditioner)`: the Poisson step for the log area ratio `g` (`balance_area`,
    part 1); `preconditioner` `None`: the sparse LU of the current Laplacian."""
    nv = X.shape[0]
    # flat chord triangles: Laplacian, areas and normals of the current mesh
    L = igl.cotmatrix(X, F)
    if clamp:
        L = _clamped(L)
    cr = np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])
    area2 = np.linalg.norm(cr, axis=1)
    normal = cr / area2[:, None]
    af = 0.5 * area2
    g = g - np.sum(af * g) / af.sum()
    b = np.bincount(F.ravel(), weights=np.repeat(af * g / 3.0, 3), minlength=nv)
    K = (-L).tocsr()
    if preconditioner is None:
        preconditioner = _pinned_solver(K, np.array([0]))[1]
    M = LinearOperator((nv, nv), matvec=preconditioner, dtype=np.float64)
    phi, _ = cg(K, -b, rtol=1e-3, maxiter=100, M=M)
    gf = _face_gradient(X, F, phi, area2, normal) * af[:, None]
    u = np.zeros((nv, 3))
    for k in range(3):
        for c in range(3):
            u[:, c] += np.bincount(F[:, k], gf[:, c], nv)
    u /= np.bincount(F.ravel(), weights=np.repeat(af, 3), minlength=nv)[:, None]
    u -= np.sum(u * X, axis=1, keepdims=True) * X
    return u, preconditioner


def _poisson_move(X, F, u, a, smooth_energy, max_halvings: int):
    """`(X, a, q, halvings, damped)` after the step `u`, shortened locally (`_safe_move`) and halved
    while `smooth_energy` does not decrease (halvings -1, damped 1.0: no step, `X` kept)."""
    q = _quality(X, F)
    Xn, qn, alpha, ok = _safe_move(X, F, u, q, max_halvings)
    Es = smooth_energy(a)
    for h in range(5):
        if ok:
            an = _shares(Xn, F)
            if smooth_energy(an) < Es:
                return Xn, an, qn, h, float(np.mean(alpha < 1))
        u = 0.5 * u  # the energy rose: shorten the whole step
        Xn, qn, alpha, ok = _safe_move(X, F, u, q, max_halvings)
    return X, a, q, -1, 1.0
