"""Point location in a triangulated parameter domain: an adaptive bucket grid that jit can use.

The grid is built once per mesh with NumPy. A `g x g` grid over `[0,1]^2`
(about one triangle per bucket) has each crowded bucket split again into an
`n x n` sub-grid (one level), so every leaf bucket holds few candidate
triangles even where the parameterisation crowds many tiny triangles (the LV
apex in a harmonic map). Leaves store their candidates (triangles whose
bounding box meets the leaf) in one flat list; an empty leaf stores the
triangles nearest to its centre. A query computes barycentric
coordinates for its leaf's candidates (a fixed number `K`, padded by
repetition) and keeps the containing triangle, else the nearest candidate
(then the barycentric coordinates extrapolate linearly and `inside` is
`False`). Outside the UV cover that is the nearest triangle up to about one
leaf size (exact for points beyond a convex cover such as the square or strip).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from .._util import boxes
from .._util.arrays import device_arange, device_array, pad_rows, padded_length

INSIDE_TOL = 1e-6  # distance in parameter units below which a point counts as covered
EMPTY_FILL = 8  # nearest triangles stored for an empty leaf


class TriangleGrid(boxes.BucketGrid):
    """Adaptive bucket grid over `[0,1]^2` for locating points in 2D triangles.

    Fields (all pytree leaves, so meshes can be jitted and vmapped): `data`
    (#T, 10) per triangle its corners `a, b, c` and the inverse of the edge
    matrix `[b - a, c - a]` (row-major), packed so that one gather fetches a
    candidate; `tri_id` (#T,) the caller's id of each triangle (the mesh face a
    shifted copy comes from); and the bucket structure of `BucketGrid`: `top` (g, g, 2) first
    leaf and sub-grid size `n` of each bucket; `leaf` (#L, 2) start and count of each leaf's
    candidates in `items` (#P,); `slots` (K,) = `arange(K)`, `K` the largest leaf count. `#T`,
    `#L`, `#P` and `K` are padded up to `padded_length` (copies of the first triangle and leaves
    that no query reaches, slots that repeat a leaf's last candidate), so that meshes of one
    template share shapes.
    """

    data: Float[Array, "nt 10"]
    tri_id: Int[Array, " nt"]

    @property
    def tri_uv(self) -> Float[Array, "nt 3 2"]:
        """Triangle corners (#T, 3, 2)."""
        return self.data[..., :6].reshape(self.data.shape[:-1] + (3, 2))

    def locate(self, st: Float[ArrayLike, " 2"]):
        """Locate ONE point `st` (2,): `(triangle, bary (3,), inside)`; see the module docstring."""
        tri, bary, inside = locate_flat(self, device_array(st)[None, :])
        return tri[0], bary[0], inside[0]


def locate_flat(grid: TriangleGrid, st):
    """Locate points `st` (N, 2): `(triangle (N,), bary (N, 3), inside (N,))`.

    Elementwise arithmetic on one gathered row per candidate (tiny einsums are
    slow on CPU). The deepest containing candidate wins; only when some point
    lies in no candidate (outside the cover) are the point-triangle distances
    computed (`lax.cond`, a real branch unless vmapped) and the nearest taken.
    """
    cand = boxes.leaf_candidates(grid, st, grid.slots)[0]  # N, K
    d = grid.data[cand]  # N, K, 10
    px = st[:, None, 0] - d[..., 0]
    py = st[:, None, 1] - d[..., 1]
    l1 = d[..., 6] * px + d[..., 7] * py
    l2 = d[..., 8] * px + d[..., 9] * py
    l0 = 1.0 - l1 - l2
    mb = jnp.minimum(jnp.minimum(l0, l1), l2)
    k_in = jnp.argmax(mb, axis=1)
    rows = jnp.arange(st.shape[0])
    covered = mb[rows, k_in] >= 0

    def nearest(_):
        dist = _distances(st, d)
        k = jnp.argmin(jnp.where(mb >= 0, -mb, dist), axis=1)
        return k, covered | (dist[rows, k] <= INSIDE_TOL)

    k, inside = jax.lax.cond(jnp.all(covered), lambda _: (k_in, covered), nearest, None)
    bary = jnp.stack([l0[rows, k], l1[rows, k], l2[rows, k]], axis=-1)
    return cand[rows, k], bary, inside


def _distances(st, d):
    """Distances (N, K) from points (N, 2) to the boundaries of gathered triangles (N, K, 10)."""
    best = None
    for i, j in ((0, 1), (1, 2), (2, 0)):
        ax, ay = d[..., 2 * i], d[..., 2 * i + 1]
        ex, ey = d[..., 2 * j] - ax, d[..., 2 * j + 1] - ay
        qx, qy = st[:, None, 0] - ax, st[:, None, 1] - ay
        den = ex * ex + ey * ey
        h = jnp.clip((qx * ex + qy * ey) / jnp.where(den > 0, den, 1.0), 0.0, 1.0)
        rx, ry = qx - h * ex, qy - h * ey
        d2 = rx * rx + ry * ry
        best = d2 if best is None else jnp.minimum(best, d2)
    return jnp.sqrt(best)


def _point_triangle_distance(p, tri):
    """Distance from `p` (2,) to the boundary of each triangle (K, 3, 2) (used only outside)."""
    a = tri
    b = jnp.roll(tri, -1, axis=1)
    ab = b - a
    ap = p - a
    den = jnp.sum(ab * ab, -1)
    h = jnp.clip(jnp.sum(ap * ab, -1) / jnp.where(den > 0, den, 1.0), 0.0, 1.0)
    d = ap - h[..., None] * ab
    return jnp.sqrt(jnp.min(jnp.sum(d * d, -1), axis=-1))


def _np_point_triangle_distance(p, tri):
    """NumPy distances from points p (N, 2) to triangles tri (N, M, 3, 2) (0 inside)."""
    a = tri
    b = np.roll(tri, -1, axis=2)
    ab = b - a
    ap = p[:, None, None, :] - a
    den = np.maximum(np.sum(ab * ab, -1), 1e-300)
    h = np.clip(np.sum(ap * ab, -1) / den, 0.0, 1.0)
    d = np.sqrt(np.min(np.sum((ap - h[..., None] * ab) ** 2, -1), axis=-1))
    cross = ab[..., 0] * ap[..., 1] - ab[..., 1] * ap[..., 0]
    inside = np.all(cross >= 0, axis=-1) | np.all(cross <= 0, axis=-1)
    return np.where(inside, 0.0, d)


def build_grid(
    tri_uv: np.ndarray, tri_id: np.ndarray | None = None, resolution: int | None = None
) -> TriangleGrid:
    """Build a `TriangleGrid` for triangles `tri_uv` (#T, 3, 2) (NumPy, non-degenerate).

    `resolution` (top-level buckets per side) defaults to `ceil(2 sqrt(#T))`
    (four buckets per triangle: fewer candidates per query), at most 1024. A bucket with `c >
    TARGET_BUCKET` candidates is split into `n x n` leaves, `n = ceil(2
    sqrt(c / TARGET_BUCKET))` (at most 32).
    """
    tri_uv = np.asarray(tri_uv, dtype=float)
    nt = tri_uv.shape[0]
    if tri_id is None:
        tri_id = np.arange(nt)
    g = boxes.checked_resolution(resolution, int(np.clip(np.ceil(2 * np.sqrt(nt)), 1, 1024)))
    lo, hi = tri_uv.min(1), tri_uv.max(1)
    bucket, tri = boxes.top_cells(lo, hi, g)  # top level: the unit square split g x g
    # second level: split each bucket's pairs over its leaves
    n, off, sub, rep, _ = boxes.split_buckets(lo[tri], hi[tri], bucket, g, g * g)
    item, lcount, lstart = boxes.leaf_lists(off[bucket[rep]] + sub, tri[rep], int((n * n).sum()))
    empty = np.flatnonzero(lcount == 0)
    if empty.size:  # store the triangles nearest to the leaf centre
        b_of_leaf = np.repeat(np.arange(g * g), n * n)
        loc = np.arange(len(lcount)) - off[b_of_leaf]
        nb = n[b_of_leaf]
        centre = (
            np.stack([b_of_leaf // g, b_of_leaf % g], 1) / g
            + (np.stack([loc // nb, loc % nb], 1) + 0.5) / (g * nb)[:, None]
        )
        kf = min(EMPTY_FILL, max(4, int(lcount.max())), nt)
        kq = min(4 * kf, nt)  # centroid neighbours, re-ranked by distance to the triangle
        from scipy.spatial import cKDTree  # lazily: scipy.spatial costs ~0.4 s of import

        _, near = cKDTree(tri_uv.mean(1)).query(centre[empty], k=kq)
        near = np.asarray(near).reshape(empty.size, kq)
        dist = _np_point_triangle_distance(centre[empty], tri_uv[near])
        near = np.take_along_axis(near, np.argsort(dist, axis=1)[:, :kf], axis=1)
        lstart[empty] = item.size + kf * np.arange(empty.size)
        lcount[empty] = kf
        item = np.concatenate([item, near.ravel()])
    a = tri_uv[:, 0]
    M = np.stack([tri_uv[:, 1] - a, tri_uv[:, 2] - a], axis=-1)  # nt, 2, 2 (columns: edges)
    dtype = jnp.result_type(float)
    data = np.concatenate([tri_uv.reshape(nt, 6), np.linalg.inv(M).reshape(nt, 4)], axis=1)
    rows = padded_length(nt)  # (rows no query reaches: meshes of one template share shapes)
    return TriangleGrid(
        data=device_array(pad_rows(data, rows), dtype=dtype),
        tri_id=device_array(pad_rows(tri_id, rows), dtype=jnp.int32),
        **boxes.bucket_fields(off, n, (g, g, 2), lstart, lcount, item),
        slots=device_arange(padded_length(int(lcount.max()), steps=1), jnp.int32),
    )


def locate_points(
    grid: TriangleGrid, st: Float[ArrayLike, "... 2"]
) -> tuple[Int[Array, "..."], Float[Array, "... 3"], Bool[Array, "..."]]:
    """Locate points of any batch shape (jitted): triangle index, barycentric coordinates, inside flag.

    Triangle indices refer to the grid's rows (`grid.tri_id[tri]` gives the mesh face).
    """
    return boxes.locate_batch(locate_flat, grid, device_array(st, dtype=grid.data.dtype), 2)
