"""How a parameterisation distributes the surface: exact grid-cell shares, area and angle distortion.

`cell_area_shares` is the share of the 3D area in each cell of a relaxation grid, clipped
exactly per uv triangle; `uv_distortion` summarises the per-face area and angle distortion
of the map `uv -> 3D`. Both take plain arrays; `MeshSurface.distortion` calls them.
"""

from __future__ import annotations

import numpy as np

from ._checks import face_areas

__all__ = ["cell_area_shares", "face_jacobians", "uv_distortion"]


def check_arrays(V, F, uv, periodic_s):
    """Validate `(V, F, uv, periodic_s)`; returns float `V`, int64 `F`, float `uv`."""
    V = np.asarray(V, dtype=float)
    F = np.asarray(F)
    uv = np.asarray(uv, dtype=float)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"V must have shape (#V, 3), got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or F.shape[0] == 0:
        raise ValueError(f"F must have shape (#F, 3) with #F > 0, got {F.shape}")
    if not np.issubdtype(F.dtype, np.integer):
        raise ValueError(f"F must hold integer vertex indices, got dtype {F.dtype}")
    if F.min() < 0 or F.max() >= len(V):
        raise ValueError(f"F has vertex indices out of range [0, {len(V) - 1}]")
    if uv.shape != (len(V), 2):
        raise ValueError(f"uv must have shape (#V, 2) = ({len(V)}, 2), got {uv.shape}")
    if not np.all(np.isfinite(uv)):
        raise ValueError("uv has NaN or inf entries")
    if not isinstance(periodic_s, (bool, np.bool_)):
        raise ValueError(f"periodic_s must be True (strip) or False (square), got {periodic_s!r}")
    cols = [1] if periodic_s else [0, 1]
    for c in cols:
        lo, hi = uv[:, c].min(), uv[:, c].max()
        if lo < -1e-6 or hi > 1 + 1e-6:
            raise ValueError(
                f"uv {'st'[c]} values must lie in [0, 1], got min {lo:.6g}, max {hi:.6g}"
            )
    return V, F.astype(np.int64), uv


def _face_uv(uv, F, periodic_s):
    """Per-face uv corners (#F, 3, 2), `s` made continuous across the seam (as `unwrap_triangles`)."""
    tri = uv[F].copy()
    if periodic_s:
        s = tri[..., 0]
        s = s[:, :1] + (np.mod(s - s[:, :1] + 0.5, 1.0) - 0.5)
        tri[..., 0] = s
    return tri


def _signed_uv_areas(uv, F, periodic_s):
    tri = _face_uv(uv, F, periodic_s)
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def face_jacobians(V, F, uv, periodic_s):
    """Per-face Jacobians of the map uv -> 3D (#F, 3, 2) and the signed uv areas (#F,)."""
    tri = _face_uv(np.asarray(uv, float), np.asarray(F), periodic_s)
    V = np.asarray(V, float)
    E = np.stack([V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]], axis=-1)  # nf,3,2
    B = np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]], axis=-1)  # nf,2,2 columns
    det = B[:, 0, 0] * B[:, 1, 1] - B[:, 0, 1] * B[:, 1, 0]
    inv = np.empty_like(B)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv[:, 0, 0] = B[:, 1, 1] / det
        inv[:, 1, 1] = B[:, 0, 0] / det
        inv[:, 0, 1] = -B[:, 0, 1] / det
        inv[:, 1, 0] = -B[:, 1, 0] / det
    return E @ inv, 0.5 * det


def _polygon_area(poly):
    x, y = poly[..., 0], poly[..., 1]
    return 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1))


def cell_area_shares(V, F, uv, periodic_s, grid=(24, 20)) -> np.ndarray:
    """Share of the 3D surface area in each cell of a relaxation grid, exactly.

    Each face's 3D area is spread uniformly over its uv triangle (the map is linear
    there), so a cell holds `sum_f (3D area_f / uv area_f) * area(uv triangle_f intersected
    with the cell)`; the intersections are clipped exactly (Sutherland-Hodgman), so this is
    the true share, unlike the chord areas of the grid points that `relax` warns about.

    **Arguments:**

    - `V`: #V by 3 vertices; `F`: #F by 3 faces; `uv`: #V by 2 parameters.
    - `periodic_s`: `True` for the periodic strip, `False` for the unit square.
    - `grid`: `(ns, nt)` grid points in the package's convention (`relax(grid=...)`):
      cells are `ns` by `nt - 1` on the strip, `ns - 1` by `nt - 1` on the square.

    **Returns:** shares (#cells_s, #cells_t), summing to 1; `shares.size * shares.max()`
    is the largest cell's multiple of its even share.
    """
    V, F, uv = check_arrays(V, F, uv, bool(periodic_s))
    ns, nt = (int(g) for g in grid)
    cs, ct = (ns if periodic_s else ns - 1), nt - 1
    if cs < 1 or ct < 1:
        raise ValueError(f"grid must have at least 2 points along each side, got {grid}")
    tri = _face_uv(uv, F, periodic_s)
    if periodic_s:
        tri[..., 0] -= np.floor(tri[..., 0].min(axis=1, keepdims=True))
    a_uv = np.abs(_signed_uv_areas(uv, F, periodic_s))
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(a_uv > 0, face_areas(V, F) / a_uv, 0.0)
    lo = np.floor(tri.min(axis=1) * [cs, ct]).astype(np.int64)
    hi = np.floor(tri.max(axis=1) * [cs, ct]).astype(np.int64)
    if not periodic_s:
        lo[:, 0], hi[:, 0] = np.clip(lo[:, 0], 0, cs - 1), np.clip(hi[:, 0], 0, cs - 1)
    lo[:, 1], hi[:, 1] = np.clip(lo[:, 1], 0, ct - 1), np.clip(hi[:, 1], 0, ct - 1)
    ni, nj = hi[:, 0] - lo[:, 0] + 1, hi[:, 1] - lo[:, 1] + 1
    out = np.zeros(cs * ct)
    one = (ni == 1) & (nj == 1)  # most faces of a fine mesh: no clipping needed
    np.add.at(out, np.mod(lo[one, 0], cs) * ct + lo[one, 1], rho[one] * a_uv[one])
    many = np.flatnonzero(~one)
    ni, nj = ni[many], nj[many]
    face = np.repeat(many, ni * nj)
    start = np.cumsum(ni * nj) - ni * nj
    r = np.arange(face.size) - np.repeat(start, ni * nj)
    nj_f = np.repeat(nj, ni * nj)
    i = lo[face, 0] + r // nj_f
    j = lo[face, 1] + r % nj_f
    poly = tri[face]
    n = np.full(face.size, 3)
    s0, s1 = i / cs, (i + 1) / cs
    t0, t1 = j / ct, (j + 1) / ct
    if not periodic_s:  # the outer cells reach to infinity: uv on the sides may round past them
        s0 = np.where(i == 0, -np.inf, s0)
        s1 = np.where(i == cs - 1, np.inf, s1)
    t0 = np.where(j == 0, -np.inf, t0)
    t1 = np.where(j == ct - 1, np.inf, t1)
    for axis, c, below in ((0, s1, True), (0, s0, False), (1, t1, True), (1, t0, False)):
        poly, n = _clip_many(poly, n, axis, c, below)
    area = _polygon_area(poly) * rho[face]
    out += np.bincount(np.mod(i, cs) * ct + j, weights=area, minlength=cs * ct)
    out = out.reshape(cs, ct)
    return out / out.sum()


def _clip_many(poly, n, axis, c, below):
    """Sutherland-Hodgman step: clip polygons `poly` (P, K, 2) with `n` (P,) vertices by the
    half-planes `x[axis] <= c` (`below`) or `>= c`, one threshold per polygon (infinite ones
    keep everything). **Returns:** `(poly, n)`; unused slots repeat the first vertex, so the
    shoelace formula needs no mask."""
    P, K, _ = poly.shape
    cc = np.where(np.isfinite(c), c, np.where(below, 1e300, -1e300))
    k = np.arange(K)
    valid = k[None, :] < n[:, None]
    nxt = np.where(k[None, :] + 1 < n[:, None], k[None, :] + 1, 0)
    q = np.take_along_axis(poly, nxt[..., None], axis=1)
    sign = 1.0 if below else -1.0
    din = sign * (cc[:, None] - poly[..., axis])
    dq = sign * (cc[:, None] - q[..., axis])
    cur_in, nxt_in = din >= 0, dq >= 0
    crosses = (cur_in != nxt_in) & valid
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(crosses, din / (din - dq), 0.0)
    cross = poly + w[..., None] * (q - poly)
    out = np.stack([cross, q], axis=2).reshape(P, 2 * K, 2)
    ok = np.stack([crosses, nxt_in & valid], axis=2).reshape(P, 2 * K)
    order = np.argsort(~ok, axis=1, kind="stable")
    out = np.take_along_axis(out, order[..., None], axis=1)
    m = ok.sum(1)
    keep = int(m.max()) if m.size else 1
    out = out[:, : max(keep, 1)]
    pad = np.arange(out.shape[1])[None, :] >= m[:, None]
    out = np.where(pad[..., None], out[:, :1], out)
    return out, m


def uv_distortion(V, F, uv, periodic_s, *, grid=(24, 20)) -> dict:
    """Area and angle distortion of a parameterisation (the map uv -> 3D, per face).

    With `s1 >= s2` the singular values of the face's Jacobian (#F by 3 by 2) and
    `c = (3D area) / (uv area)` over the whole mesh:

    - area distortion `s1 s2 / c` (1: the face's share of the 3D area equals its share of `D`);
    - angle (quasi-conformal) distortion `K = s1 / s2` (1: conformal).

    **Returns:** a dict of floats: `area_max`, `area_min`, `area_p99`, `area_p01`
    (percentiles weighted by 3D area), `area_log_rms` (area-weighted RMS of the log
    ratio); `angle_max`, `angle_p99`, `angle_median`, `angle_mean` (3D-area-weighted);
    `cell_share_max` (the largest cell of `grid`, as a multiple of its even share,
    `cell_area_shares`); `flipped` (faces with non-positive uv area against the majority).
    """
    V, F, uv = check_arrays(V, F, uv, bool(periodic_s))
    J, a_uv = face_jacobians(V, F, uv, periodic_s)
    sign = 1.0 if np.sum(a_uv > 0) >= np.sum(a_uv < 0) else -1.0
    flipped = int(np.sum(sign * a_uv <= 0))
    a3 = face_areas(V, F)
    G = np.einsum("fki,fkj->fij", J, J)
    tr = G[:, 0, 0] + G[:, 1, 1]
    det = np.maximum(G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] ** 2, 0.0)
    disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0.0))
    s1 = np.sqrt(tr / 2 + disc)
    s2 = np.sqrt(np.maximum(tr / 2 - disc, 0.0))
    c = a3.sum() / np.abs(a_uv).sum()
    with np.errstate(divide="ignore", invalid="ignore"):
        area = s1 * s2 / c
        angle = s1 / s2
    w = a3 / a3.sum()
    shares = cell_area_shares(V, F, uv, periodic_s, grid)
    return distortion_summary(area, angle, w, float(shares.max() * shares.size), flipped)


def distortion_summary(area, angle, w, cell_share_max: float, flipped: int) -> dict:
    """The dict of `uv_distortion` (and `sphere_distortion`) from per-face area and angle
    distortion and the faces' 3D-area weights `w` (summing to 1)."""

    def wpct(x, q):
        o = np.argsort(x)
        return float(x[o][min(np.searchsorted(np.cumsum(w[o]), q), len(x) - 1)])

    la = np.log(np.maximum(area, 1e-300))
    return {
        "area_max": float(np.max(area)),
        "area_min": float(np.min(area)),
        "area_p99": wpct(area, 0.99),
        "area_p01": wpct(area, 0.01),
        "area_log_rms": float(np.sqrt(np.sum(w * la * la))),
        "angle_max": float(np.max(angle)),
        "angle_p99": wpct(angle, 0.99),
        "angle_median": wpct(angle, 0.5),
        "angle_mean": float(np.sum(w * angle)),
        "cell_share_max": float(cell_share_max),
        "flipped": int(flipped),
    }
