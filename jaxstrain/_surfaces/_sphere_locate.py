"""Point location on the sphere for a sphere-parameterised mesh: a cube-map bucket grid that jit can use.

The design follows `jaxstrain._mesh._locate` (the square-domain bucket grid): built once per mesh with
NumPy, queried with fixed-shape gathers so that `jax.jit` and `jax.vmap` apply.

- **Buckets.** The sphere is split by the 6 faces of the cube map (`jaxstrain._surfaces._cubed_sphere.FACE_FRAMES`),
  each into `g x g` buckets uniform in the equiangular coordinates; a crowded bucket is split
  again into an `n x n` sub-grid (one level), so every leaf holds few candidates.
- **Which triangles meet a bucket.** The gnomonic (central) projection onto a cube face's plane
  maps great circles to straight lines, so a spherical triangle (its geodesic edges) projects to a
  straight triangle there. The chord triangle is first clipped to the half-space `y . e >= eps`
  in front of the face (a plane, so the clipped polygon is exact and still flat; what it cuts
  off lies near the face's equator, far outside the face's square); the bounding box of the
  projected polygon, clipped to the face's square, gives the candidate leaves, and a separating
  axis test against the projected triangle's edge lines drops the leaves it only meets by box.
  Conservative (never misses) and it handles triangles spanning several cube faces.
- **Query.** A unit vector `p` finds its cube face (largest `p . e`), its leaf, and the leaf's
  `K` candidates (padded by repetition). For each candidate it takes the barycentric
  coordinates of the central projection of `p` onto the plane of the three corners: `mu_k =
  det[p, x_i, x_j]` over the edge opposite corner `k`, normalised by their sum. On a shared
  edge both triangles give the same point on the chord, so interpolation with these coordinates
  is continuous. The containing candidate (largest smallest coordinate) wins; `inside` is
  `False` only when no candidate contains `p` within `INSIDE_TOL` (a map that does not cover the
  sphere, or rounding).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._util import boxes
from .._util.arrays import device_arange, device_array, padded_length
from ._cubed_sphere import FACE_FRAMES

INSIDE_TOL = 1e-5  # smallest barycentric coordinate above -INSIDE_TOL counts as inside
CLIP_EPS = 1e-6  # chord triangles are clipped to y . e >= CLIP_EPS before projecting
_QUARTER = np.pi / 4


class SphereLocator(boxes.BucketGrid):
    """Cube-map bucket grid for locating unit vectors in spherical triangles (a pytree).

    Fields: `data` (9, #T) per triangle the normals `x_i x x_j` of its three edge planes (see
    `_triangle_data`), stored as rows (one 1D gather per coefficient); `frames` (6, 3, 3) the
    cube-face frames; `slots_all` (Kmax,) `= arange(Kmax)`; and the bucket structure of
    `BucketGrid`: `top` (6, g, g, 2) first leaf and sub-grid size `n` of each bucket; `leaf`
    (#L, 2) start and count of each leaf's candidates in `items` (#P,); `slots` (K,)
    `= arange(K)`. `#L`, `#P`, `K` and `Kmax` are padded up to `padded_length` (rows no query
    reaches; slots that repeat a leaf's last candidate).

    Every query tests `K` candidates (`K` covers all but the fullest leaves, at most 0.1% of
    them, e.g. the leaf at a high-valence vertex, where every incident triangle is a candidate);
    the few points whose leaf holds more are tested again with `Kmax` slots, in compacted
    batches (see `locate_sphere_flat`).
    """

    data: Float[Array, "9 nt"]
    frames: Float[Array, "6 3 3"]
    slots_all: Int[Array, " kmax"]

    @property
    def max_bucket_size(self) -> int:
        """The fullest leaf's count `Kmax` (tested only for the points in such leaves)."""
        return self.slots_all.shape[-1]


def _face_boxes(X, F, eps=CLIP_EPS):
    """Per (triangle, cube face) the bounding box in equiangular coordinates `[0, 1]^2` of the
    part of the spherical triangle on that face. Returns `(tri, face, lo (M, 2), hi (M, 2),
    corners (M, 3, 2), whole (M,))`: the gnomonic corners, valid where `whole` (no corner clipped)."""
    Y = X[F]  # T, 3, 3
    out = []
    for c in range(6):
        e, e1, e2 = FACE_FRAMES[c]
        s = Y @ e  # T, 3
        pts, ok = [Y], [s >= eps]
        for i, j in ((0, 1), (1, 2), (2, 0)):
            si, sj = s[:, i], s[:, j]
            cross = (si - eps) * (sj - eps) < 0
            t = np.where(cross, (eps - si) / np.where(cross, sj - si, 1.0), 0.0)
            pts.append((Y[:, i] + t[:, None] * (Y[:, j] - Y[:, i]))[:, None])
            ok.append(cross[:, None])
        P = np.concatenate(pts, axis=1)  # T, 6, 3
        ok = np.concatenate(ok, axis=1)  # T, 6
        den = np.where(ok, P @ e, 1.0)
        a = np.where(ok, (P @ e1) / den, np.nan)
        b = np.where(ok, (P @ e2) / den, np.nan)
        has = ok.any(axis=1)
        with np.errstate(invalid="ignore"):
            alo = np.nanmin(np.where(has[:, None], a, 0.0), axis=1)
            ahi = np.nanmax(np.where(has[:, None], a, 0.0), axis=1)
            blo = np.nanmin(np.where(has[:, None], b, 0.0), axis=1)
            bhi = np.nanmax(np.where(has[:, None], b, 0.0), axis=1)
        meets = has & (alo <= 1) & (ahi >= -1) & (blo <= 1) & (bhi >= -1)
        idx = np.flatnonzero(meets)
        corners = np.stack([a[idx, :3], b[idx, :3]], axis=-1)  # M, 3, 2 (NaN if clipped)
        whole = ok[idx, :3].all(axis=1)
        lo = np.stack([alo[idx], blo[idx]], 1).clip(-1, 1)
        hi = np.stack([ahi[idx], bhi[idx]], 1).clip(-1, 1)
        lo = 0.5 * (np.arctan(lo) / _QUARTER + 1.0)
        hi = 0.5 * (np.arctan(hi) / _QUARTER + 1.0)
        out.append((idx, np.full(idx.size, c), lo, hi, corners, whole))
    return tuple(np.concatenate([o[k] for o in out]) for k in range(6))


def _separated(tri, lo, hi):
    """`True` where the box `[lo, hi]` (M, 2) lies strictly outside one edge line of the 2D
    triangle `tri` (M, 3, 2) (either orientation)."""
    orient = np.sign(
        (tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
        - (tri[:, 1, 1] - tri[:, 0, 1]) * (tri[:, 2, 0] - tri[:, 0, 0])
    )
    out = np.zeros(len(tri), bool)
    corners = [(lo[:, 0], lo[:, 1]), (hi[:, 0], lo[:, 1]), (lo[:, 0], hi[:, 1]), (hi[:, 0], hi[:, 1])]
    for i, j in ((0, 1), (1, 2), (2, 0)):
        ex = tri[:, j, 0] - tri[:, i, 0]
        ey = tri[:, j, 1] - tri[:, i, 1]
        allout = np.ones(len(tri), bool)
        for cx, cy in corners:
            side = orient * (ex * (cy - tri[:, i, 1]) - ey * (cx - tri[:, i, 0]))
            allout &= side < -1e-12
        out |= allout
    return out


def _triangle_data(X, F):
    """Edge-plane normals (9, #F): rows 3k..3k+2 hold `x_i x x_j` for the edge opposite corner
    `k` (`(i, j) = (1, 2), (2, 0), (0, 1)`), so `mu_k = p . (x_i x x_j) = det[p, x_i, x_j]` and
    `mu / sum(mu)` are the barycentric coordinates of the central projection of `p` onto the
    chord plane (ratios of tetrahedron volumes with apex 0)."""
    x0, x1, x2 = X[F[:, 0]], X[F[:, 1]], X[F[:, 2]]
    return np.concatenate([np.cross(x1, x2), np.cross(x2, x0), np.cross(x0, x1)], axis=1).T


def build_sphere_locator(X, F, resolution: int | None = None) -> SphereLocator:
    """Build a `SphereLocator` for the spherical triangles `X[F]` (NumPy, not flipped).

    **Arguments:**

    - `X`: #V by 3 unit vectors (a bijective spherical map, e.g. `sphere_parameterization`).
    - `F`: #F by 3 faces, `det[x0, x1, x2] > 0`.
    - `resolution`: top-level buckets per cube-face side `g`; default `ceil(sqrt(2 #F / 6))`
      (about two triangles per bucket), at most 512. A bucket with `c > TARGET_BUCKET` candidates
      is split into `n x n` leaves, `n = ceil(2 sqrt(c / TARGET_BUCKET))` (at most 32).

    **Returns:** the locator (JAX arrays; a pytree to pass into jitted functions).
    """
    X = np.asarray(X, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"X must have shape (#V, 3), got {X.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or F.size == 0:
        raise ValueError(f"F must have shape (#F, 3), got {F.shape}")
    if F.min() < 0 or F.max() >= X.shape[0]:
        raise ValueError(f"F has vertex indices out of range [0, {X.shape[0] - 1}]")
    if not np.allclose(np.linalg.norm(X, axis=1), 1.0, atol=1e-6):
        raise ValueError("X must hold unit vectors (points on the unit sphere)")
    det = np.einsum("ij,ij->i", X[F[:, 0]], np.cross(X[F[:, 1]], X[F[:, 2]]))
    if np.any(det <= 0):
        bad = np.flatnonzero(det <= 0)
        raise ValueError(
            f"{bad.size} spherical triangles are flipped or degenerate (det[x0, x1, x2] <= 0; "
            f"first {bad[:5].tolist()}): the map is not bijective"
        )
    nt = len(F)
    g = boxes.checked_resolution(resolution, int(np.clip(np.ceil(np.sqrt(2 * nt / 6)), 1, 512)))
    tri0, face0, lo, hi, corners, whole = _face_boxes(X, F)
    cell, rep0 = boxes.top_cells(lo, hi, g)
    bucket = face0[rep0] * g * g + cell
    tri = tri0[rep0]
    lo_b, hi_b = lo[rep0], hi[rep0]
    n, off, sub, rep, origin = boxes.split_buckets(lo_b, hi_b, bucket, g, 6 * g * g)
    # drop (triangle, leaf) pairs whose leaf box lies outside one edge line of the projected
    # triangle (separating axis test in the gnomonic plane, where the triangle is straight)
    pair = rep0[rep]  # index into the (triangle, face) list
    nb = n[bucket[rep]]
    i0 = origin[rep] + np.stack([sub // nb, sub % nb], axis=1) / (g * nb)[:, None]
    i1 = i0 + (1.0 / (g * nb))[:, None]
    box_lo = np.tan((2 * i0 - 1) * _QUARTER)
    box_hi = np.tan((2 * i1 - 1) * _QUARTER)
    sep = _separated(corners[pair], box_lo, box_hi) & whole[pair]
    sub, rep = sub[~sep], rep[~sep]
    # a triangle met by the same leaf through two cube faces' boxes is listed once
    leaf_of, n_leaves = off[bucket[rep]] + sub, int((n * n).sum())
    item, lcount, lstart = boxes.leaf_lists(leaf_of, tri[rep], n_leaves, unique=True)
    if np.any(lcount == 0):  # only if the triangles do not cover the sphere
        empty = np.flatnonzero(lcount == 0)
        lstart[empty] = 0
        lcount[empty] = 1
    # lengths that depend on the map are padded (`padded_length`: unused leaves, unused items,
    # candidate slots repeating a leaf's last one), so that meshes of one template share shapes
    kmax = padded_length(int(lcount.max()), steps=1)
    k1 = min(kmax, padded_length(max(8, int(np.ceil(np.percentile(lcount, 99.9)))), steps=1))
    dtype = jnp.result_type(float)
    return SphereLocator(
        data=device_array(_triangle_data(X, F), dtype=dtype),
        frames=device_array(FACE_FRAMES, dtype=dtype),
        **boxes.bucket_fields(off, n, (6, g, g, 2), lstart, lcount, item),
        slots=device_arange(k1, jnp.int32),
        slots_all=device_arange(kmax, jnp.int32),
    )


def _candidates(loc: SphereLocator, P, slots):
    """Candidate triangles (N, len(slots)) of the leaves holding unit vectors `P` (N, 3), and
    each leaf's count (N,)."""
    proj = P @ loc.frames[:, 0].T  # N, 6
    face = jnp.argmax(proj, axis=1)
    fr = loc.frames[face]  # N, 3, 3
    den = jnp.max(proj, axis=1)
    a = jnp.sum(P * fr[:, 1], axis=1) / den
    b = jnp.sum(P * fr[:, 2], axis=1) / den
    uv = jnp.stack([jnp.arctan(a), jnp.arctan(b)], axis=1) * (0.5 / _QUARTER) + 0.5
    return boxes.leaf_candidates(loc, uv, slots, face)


def _test(loc: SphereLocator, P, cand):
    """Best candidate per point: `(face, bary (N, 3), smallest coordinate (N,))`.

    One 1D gather per coefficient (structure of arrays): on CPU, 5x faster than gathering
    (N, K, 9) rows and slicing them (measured 16 ms against 88 ms at N = 1e5, K = 8).
    """
    d = [loc.data[i][cand] for i in range(9)]  # each N, K
    px, py, pz = P[:, None, 0], P[:, None, 1], P[:, None, 2]
    m0 = d[0] * px + d[1] * py + d[2] * pz
    m1 = d[3] * px + d[4] * py + d[5] * pz
    m2 = d[6] * px + d[7] * py + d[8] * pz
    s = m0 + m1 + m2  # > 0 on the near side of a non-flipped triangle
    mb = jnp.minimum(jnp.minimum(m0, m1), m2) / jnp.where(s > 0, s, 1.0)
    mb = jnp.where(s > 0, mb, -jnp.inf)  # the far side of the sphere never contains p
    k = jnp.argmax(mb, axis=1)
    rows = jnp.arange(P.shape[0])
    bary = jnp.stack([m0[rows, k], m1[rows, k], m2[rows, k]], axis=-1) / s[rows, k][:, None]
    return cand[rows, k], bary, mb[rows, k]


def m_chunk(n: int) -> int:
    """Points per compacted second-pass batch for a query of `n` points."""
    return min(n, max(64, n // 64))


def locate_sphere_flat(loc: SphereLocator, P):
    """Locate unit vectors `P` (N, 3): `(face (N,), bary (N, 3), inside (N,))` (not jitted).

    Elementwise arithmetic on gathered coefficients; see the module docstring. Points in leaves
    with more than `K` candidates are tested again with all `Kmax`, compacted into batches of
    `m_chunk(N) = max(64, N / 64)` points (a `fori_loop` over as many batches as needed: one
    for the usual handful of such points).
    """
    N = P.shape[0]
    cand, count = _candidates(loc, P, loc.slots)
    res = _test(loc, P, cand)
    k1, kmax = loc.slots.shape[0], loc.slots_all.shape[0]
    if kmax > k1:
        over = count > k1
        rank = jnp.cumsum(over) - 1  # position of each overflowing point among them
        n_chunks = (jnp.sum(over) + m_chunk(N) - 1) // m_chunk(N)
        m = m_chunk(N)

        def body(j, r):
            idx = jnp.nonzero(over & (rank // m == j), size=m, fill_value=N)[0]
            Q = P[jnp.minimum(idx, N - 1)]
            r2 = _test(loc, Q, _candidates(loc, Q, loc.slots_all)[0])
            return tuple(a.at[idx].set(b, mode="drop") for a, b in zip(r, r2, strict=True))

        res = jax.lax.fori_loop(0, n_chunks, body, res)
    face, bary, mb = res
    return face, bary, mb >= -INSIDE_TOL


def locate_sphere(
    loc: SphereLocator, P: Float[ArrayLike, "... 3"]
) -> tuple[Int[Array, "..."], Float[Array, "... 3"], Bool[Array, "..."]]:
    """Locate unit vectors of any batch shape (jitted): face index, barycentric coordinates, inside.

    **Arguments:** `loc` from `build_sphere_locator`; `P` (..., 3) unit vectors (a point off the
    sphere is located by its direction).

    **Returns:** `(face (...), bary (..., 3), inside (...))`: the mesh face whose spherical
    triangle holds `P`, the barycentric coordinates of the central projection of `P` onto that
    face's chord plane (interpolate a vertex quantity `Q` as `sum_k bary[k] Q[F[face, k]]`:
    continuous across edges), and whether it was found within `INSIDE_TOL` (always, for a
    bijective map, up to rounding). `jax.vmap` and `jax.jit` apply (the locator is a pytree).
    """
    return boxes.locate_batch(locate_sphere_flat, loc, device_array(P, dtype=loc.data.dtype), 3)


def interpolate(F, values, face, bary):
    """Interpolate per-vertex `values` (#V, ...) at located points:
    `sum_k bary[..., k] values[F[face, k]]`."""
    corners = device_array(values)[device_array(F)[face]]  # ..., 3, ...
    b = bary.reshape(bary.shape + (1,) * (corners.ndim - bary.ndim))
    return jnp.sum(b * corners, axis=bary.ndim - 1)


def brute_force_locate(X, F, P):
    """Reference point location (NumPy float64, O(#P #F) in chunks): for each unit vector in `P`
    the face with the largest smallest chord-plane barycentric coordinate. Returns `(face, bary)`."""
    X = np.asarray(X, float)
    F = np.asarray(F, np.int64)
    P = np.asarray(P, float)
    D = _triangle_data(X, F)  # 9, T
    faces = np.empty(len(P), np.int64)
    barys = np.empty((len(P), 3))
    for s in range(0, len(P), 256):
        p = P[s : s + 256]
        m = np.stack([p @ D[3 * k : 3 * k + 3] for k in range(3)], axis=-1)  # B, T, 3
        tot = m.sum(-1)
        mb = np.where(tot > 0, m.min(-1) / np.where(tot > 0, tot, 1.0), -np.inf)
        k = np.argmax(mb, axis=1)
        rows = np.arange(len(p))
        faces[s : s + 256] = k
        barys[s : s + 256] = m[rows, k] / tot[rows, k][:, None]
    return faces, barys
