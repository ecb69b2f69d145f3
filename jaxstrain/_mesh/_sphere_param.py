"""Parameterisation of closed genus-0 triangle meshes onto the unit sphere (the algorithm notes, Sec. 10).

Pipeline of `sphere_parameterization`:

1. **check** that the mesh is closed, connected, manifold, consistently oriented and of genus 0
   (`check_closed_genus0`);
2. **conformal map**: puncture one well-shaped triangle, map the rest of the mesh into the plane by
   a harmonic (cotangent) solve with that triangle's three vertices pinned to a congruent triangle
   (Choi, Lam & Lui 2015; Angenent et al. 1999), and retry with uniform (Tutte) weights if
   anything flips; inverse stereographic projection; Mobius normalisation (the centre of mass of
   the vertex areas at the origin); two Schwarz sweeps of harmonic solves in two overlapping
   stereographic charts remove most of the distortion the pinned triangle causes;
3. **area balancing** (`balance_area` in `_sphere_balance`), so that a quasi-uniform spherical
   grid resolves the surface. No step flips a triangle, so the map stays bijective.
"""

from __future__ import annotations

import time

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from ._checks import face_areas
from ._closed import (
    check_closed_genus0,
    is_bijective,
    normalize_rows,
    sphere_orientation,
    vertex_areas,
)
from ._param import _weights
from ._sphere_balance import _pinned_solver, balance_area


def _laplacian(V, F, weights: str):
    """Symmetric negative semidefinite Laplacian (#V by #V): cotangent or uniform weights (the
    edge weights of the square's harmonic map, `_param._weights`)."""
    if weights == "cotan":
        return igl.cotmatrix(V, F).tocsr()
    W = _weights(V, F, weights)
    return (W - sp.diags(np.asarray(W.sum(axis=1)).ravel())).tocsr()


def _puncture_face(V, F):
    """A well-shaped face of median-or-larger area: the one with the best radius ratio."""
    e = np.stack([np.linalg.norm(V[F[:, (k + 1) % 3]] - V[F[:, k]], axis=1) for k in range(3)], 1)
    area = face_areas(V, F)
    quality = 4 * np.sqrt(3) * area / np.maximum(np.sum(e * e, axis=1), 1e-300)  # 1: equilateral
    quality = np.where(area >= np.median(area), quality, -1.0)
    return int(np.argmax(quality))


def _planar_triangle(V, face):
    """2D corners (3, 2) of a triangle congruent to `V[face]`, clockwise (the disk's outer boundary)."""
    p0, p1, p2 = V[face]
    a = np.linalg.norm(p1 - p0)
    e1 = (p1 - p0) / a
    x = np.dot(p2 - p0, e1)
    y = np.linalg.norm(p2 - p0 - x * e1)
    return np.array([[0.0, 0.0], [a, 0.0], [x, -y]])  # clockwise


def inverse_stereographic(z):
    """Points (N, 3) on the unit sphere from plane points `z` (N, 2) (projection from (0,0,1))."""
    r2 = np.sum(z * z, axis=1)
    return np.stack([2 * z[:, 0], 2 * z[:, 1], r2 - 1.0], axis=1) / (1.0 + r2)[:, None]


def mobius_centre(X, weights, tol: float = 1e-10, max_iterations: int = 50):
    """Mobius-normalise points on the unit sphere: the weighted centre of mass at the origin.

    Newton iteration on the centre `mu = sum w x / sum w` over the maps
    `x -> (1 - |c|^2)(x + c) / |x + c|^2 + c` (conformal automorphisms of the sphere, orientation
    preserving; `c` in the unit ball; derivative `2 (I - x x^T)` at `c = 0`), with `|c|` capped at
    0.5 per step.

    **Arguments:** `X` #V by 3 unit vectors, `weights` #V non-negative (e.g. vertex areas).

    **Returns:** the normalised points (#V by 3).
    """
    w = np.asarray(weights, dtype=np.float64) / np.sum(weights)
    X = np.asarray(X, dtype=np.float64)
    for _ in range(max_iterations):
        mu = w @ X
        if np.linalg.norm(mu) < tol:
            break
        J = 2.0 * (np.eye(3) - np.einsum("i,ij,ik->jk", w, X, X))
        c = -np.linalg.solve(J, mu)
        nc = np.linalg.norm(c)
        if nc > 0.5:
            c *= 0.5 / nc
        Y = X + c
        X = (1.0 - c @ c) * Y / np.sum(Y * Y, axis=1, keepdims=True) + c
        X = normalize_rows(X)
    return X


def _schwarz_refine(K, X, c, sweeps: int, overlap: float = 0.2):
    """Alternating (Schwarz) harmonic solves in two stereographic charts to remove the
    puncture's distortion.

    The pinned puncture triangle is not where a conformal map would put it, and its distortion
    spreads far (on an icosphere the dilatation is still 1.08 at 40-90 degrees from it). Chart A
    is the cap `x . c > -overlap` around the puncture direction `c`, seen by the stereographic
    projection from `-c` (a bounded disk); chart B the cap `x . c < overlap`, projected from
    `+c`. Each sweep solves the cotangent Laplace equation (`K = -L`, the mesh's weights) for the
    vertices of A in A's plane with all others fixed, then likewise for B: a map harmonic in a
    stereographic chart is conformal, and each cap's boundary comes from the other's good part.
    Measured: the icosphere's mean angle error 2.2 -> 0.02 degrees in 2 sweeps, the capped LV's
    2.6 -> 0.6.
    """
    u = np.cross(c, [0.3, 0.5, 0.7])
    if np.linalg.norm(u) < 1e-6:
        u = np.cross(c, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(c, u)
    charts = []
    for sgn in (1.0, -1.0):
        h = sgn * (X @ c)
        A = np.flatnonzero(h > -overlap)
        B = np.flatnonzero(h <= -overlap)
        if A.size == 0 or B.size == 0:
            return X
        lu = splu(K[A][:, A].tocsc(), permc_spec="MMD_ATA")
        charts.append((sgn * c, A, B, lu, K[A][:, B]))
    for _ in range(sweeps):
        for cc, A, B, lu, KAB in charts:
            z = np.stack([X @ u, X @ v], axis=1) / (1.0 + X @ cc)[:, None]
            z[A] = lu.solve(np.ascontiguousarray(-(KAB @ z[B])))
            r2 = np.sum(z * z, axis=1)
            X = (2 * (z[:, :1] * u + z[:, 1:] * v) + (1 - r2)[:, None] * cc) / (1 + r2)[:, None]
    return X


def _conformal_map(V, F, weights, puncture, sweeps=2):
    nv = V.shape[0]
    f0 = _puncture_face(V, F) if puncture is None else int(puncture)
    pinned = F[f0]
    L = _laplacian(V, F, weights)
    solve, precondition, free = _pinned_solver(-L, pinned)
    z = np.zeros((nv, 2))
    z[pinned] = _planar_triangle(V, pinned)
    rhs = L[free][:, pinned] @ z[pinned]
    z[free] = np.asarray(solve(np.ascontiguousarray(rhs))).reshape(-1, 2)
    # orientation: the planar faces (all but the puncture) must be counter-clockwise
    keep = np.ones(len(F), bool)
    keep[f0] = False
    a = z[F[keep, 1]] - z[F[keep, 0]]
    b = z[F[keep, 2]] - z[F[keep, 0]]
    if np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]) < 0:
        z[:, 1] = -z[:, 1]
    # centre at the area-weighted centroid and scale to the area-weighted median radius
    wv = vertex_areas(V, F)
    z = z - (wv @ z) / wv.sum()
    r = np.linalg.norm(z, axis=1)
    order = np.argsort(r)
    cum = np.cumsum(wv[order])
    rmed = r[order][np.searchsorted(cum, 0.5 * cum[-1])]
    X = inverse_stereographic(z / max(rmed, 1e-300))
    if np.sum(sphere_orientation(X, F) > 0) < 0.5 * len(F):
        X[:, 1] = -X[:, 1]  # the projection reversed the orientation: mirror
    X = mobius_centre(X, wv)
    if sweeps and weights == "cotan":
        c = X[pinned].mean(axis=0)
        Xr = mobius_centre(_schwarz_refine(-L, X, c / np.linalg.norm(c), sweeps), wv)
        if is_bijective(Xr, F):
            X = Xr
    return X, precondition


def conformal_sphere_map(
    V, F, weights: str = "cotan", puncture: int | None = None, sweeps: int = 2
):
    """Nearly conformal map of a closed genus-0 mesh onto the unit sphere (not yet area-balanced).

    Harmonic map of the mesh minus face `puncture` into the plane (that face's corners pinned to a
    congruent triangle, so all other vertices land inside it), inverse stereographic projection
    after scaling the plane so that half the vertex area lands on each hemisphere, orientation
    fixed to the mesh's, and Mobius normalisation (`mobius_centre` with vertex areas); then, with
    cotangent weights, `sweeps` alternating harmonic solves in two overlapping stereographic
    charts (`_schwarz_refine`) that remove most of the puncture's distortion (kept only if
    nothing flips), and Mobius normalisation again.

    **Arguments:**

    - `V`, `F`: a closed genus-0 mesh (not checked here; see `check_closed_genus0`).
    - `weights`: `"cotan"` (discrete conformal; negative weights of obtuse triangles can flip
      triangles) or `"uniform"` (Tutte: positive weights, a planar embedding by Tutte's theorem).
    - `puncture`: the face to puncture (default: a well-shaped face of median-or-larger area).
    - `sweeps`: Schwarz sweeps of the refinement (0: none).

    **Returns:** `X` #V by 3 unit vectors (flips are possible; check with `sphere_orientation`).
    """
    return _conformal_map(np.asarray(V, float), np.asarray(F, np.int64), weights, puncture, sweeps)[0]


def sphere_parameterization(
    V,
    F,
    *,
    balance: bool = True,
    weights: str = "cotan",
    puncture: int | None = None,
    return_info: bool = False,
    **balance_options,
):
    """Bijective map of a closed, connected, manifold genus-0 triangle mesh onto the unit sphere.

    A nearly conformal map (`conformal_sphere_map`: punctured harmonic map, inverse stereographic
    projection, Mobius normalisation; cotangent weights, retried with uniform (Tutte) weights if a
    spherical triangle flips), then, with `balance`, an area-balancing flow (`balance_area`) so that
    a quasi-uniform spherical grid resolves the surface. No spherical triangle is flipped:
    `det[x0, x1, x2] > 0` for every face, and the triangles cover the sphere once.

    **Arguments:**

    - `V`: #V by 3 vertex positions.
    - `F`: #F by 3 faces, counter-clockwise seen from outside.
    - `balance`: run the area balancing (default) or return the conformal map.
    - `weights`: `"cotan"` (default) or `"uniform"` for the harmonic map.
    - `puncture`: face to puncture (default: chosen by shape).
    - `return_info`: also return a dict of diagnostics (times, weights used, balancing history).
    - `balance_options`: passed to `balance_area` (`strength`, `max_iterations`, `tol`,
      `sweeps`, `max_halvings`).

    **Returns:** `X`, #V by 3 unit vectors (and `info` with `return_info`); vertex `i` maps to `X[i]`.

    **Raises:** `ValueError` for meshes that are open, have several components, genus > 0, are
    non-manifold or inconsistently oriented, and when no fold-free map was found.
    """
    t0 = time.perf_counter()
    V, F = check_closed_genus0(V, F)
    tried = [weights] + (["uniform"] if weights == "cotan" else [])
    X = None
    for w in tried:
        Xw, prec = _conformal_map(V, F, w, puncture)
        if is_bijective(Xw, F):
            X, used = Xw, w
            break
    if X is None:
        n_flip = int(np.sum(sphere_orientation(Xw, F) <= 0))
        raise ValueError(
            f"the spherical map of F has {n_flip} flipped triangles with {'/'.join(tried)} weights; "
            "the mesh may have degenerate or badly shaped triangles (remesh it)"
        )
    t1 = time.perf_counter()
    info = dict(weights=used, conformal_seconds=t1 - t0)
    if balance:
        balance_options.setdefault("preconditioner", prec)
        X, binfo = balance_area(V, F, X, **balance_options)
        info["balance"] = binfo
    info["seconds"] = time.perf_counter() - t0
    return (X, info) if return_info else X
