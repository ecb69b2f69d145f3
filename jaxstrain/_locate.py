"""Point location in a triangulated parameter domain: an adaptive bucket grid that jit can use.

The grid is built once per mesh with NumPy. A `g x g` grid over `[0,1]^2`
(about one triangle per bucket) has each crowded bucket split again into an
`n x n` sub-grid (one level), so every leaf bucket holds few candidate
triangles even where the parameterisation crowds many tiny triangles (the LV
apex in a harmonic map). Leaves store their candidates (triangles whose
bounding box meets the leaf) in one flat list; an empty leaf stores the
triangles with the nearest centroids. A query computes barycentric
coordinates for its leaf's candidates (a fixed number `K`, padded by
repetition) and keeps the containing triangle, else the nearest one (then the
barycentric coordinates extrapolate linearly and `inside` is `False`).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int
from scipy.spatial import cKDTree

INSIDE_TOL = 1e-6  # distance in parameter units below which a point counts as covered
TARGET_BUCKET = 16  # buckets holding more candidates are split into a sub-grid
EMPTY_FILL = 8  # nearest triangles stored for an empty leaf


class TriangleGrid(eqx.Module):
    """Adaptive bucket grid over `[0,1]^2` for locating points in 2D triangles.

    Fields (all pytree leaves, so meshes can be jitted and vmapped):
    `tri_uv` (#T, 3, 2) triangle corners, `tri_inv` (#T, 2, 2) inverses of the
    edge matrices `[b - a, c - a]`, `tri_id` (#T,) the caller's id of each
    triangle (the mesh face a shifted copy comes from), `top` (g, g, 2) first
    leaf and sub-grid size `n` of each bucket, `leaf` (#L, 2) start and count of
    each leaf's candidates in `items` (#P,), `slots` (K,) = `arange(K)`, `K` the
    largest leaf count.
    """

    tri_uv: Float[Array, "nt 3 2"]
    tri_inv: Float[Array, "nt 2 2"]
    tri_id: Int[Array, " nt"]
    top: Int[Array, "g g 2"]
    leaf: Int[Array, "nl 2"]
    items: Int[Array, " np"]
    slots: Int[Array, " k"]

    @property
    def resolution(self) -> int:
        """Top-level buckets per side `g`."""
        return self.top.shape[-3]

    @property
    def bucket_size(self) -> int:
        """Candidates tested per query `K` (the fullest leaf's count)."""
        return self.slots.shape[-1]

    def locate(self, st: Float[Array, " 2"]):
        """Locate ONE point `st` (2,): `(triangle, bary (3,), inside)`; see the module docstring."""
        g = self.top.shape[-3]
        x = st * g
        ij = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, g - 1)
        off, n = self.top[ij[0], ij[1], 0], self.top[ij[0], ij[1], 1]
        loc = jnp.clip(jnp.floor((x - ij) * n).astype(jnp.int32), 0, n - 1)
        start, count = self.leaf[off + loc[0] * n + loc[1]]
        cand = self.items[start + jnp.minimum(self.slots, count - 1)]  # K
        tri = self.tri_uv[cand]  # K, 3, 2
        lam = jnp.einsum("kij,kj->ki", self.tri_inv[cand], st - tri[:, 0])
        bary = jnp.concatenate([1.0 - lam.sum(-1, keepdims=True), lam], axis=-1)  # K, 3
        min_bary = bary.min(-1)
        dist = _point_triangle_distance(st, tri)
        score = jnp.where(min_bary >= 0, -min_bary, dist)
        k = jnp.argmin(score)
        inside = (min_bary[k] >= 0) | (dist[k] <= INSIDE_TOL)
        return cand[k], bary[k], inside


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


def _box_pairs(lo, hi, origin, size, n):
    """(box, sub-cell, item) overlaps of item boxes [lo, hi] with n x n sub-grids of boxes.

    `lo`, `hi` (#P, 2) item bounding boxes; `origin` (#P, 2), `size`, `n` (#P,)
    the box each item meets and its sub-grid. Returns flat sub-cell index
    `i * n + j` and the pair index it repeats.
    """
    eps = 1e-9
    cell = (size / n)[:, None]
    a = np.clip(np.floor((lo - eps - origin) / cell), 0, n[:, None] - 1).astype(np.int64)
    b = np.clip(np.floor((hi + eps - origin) / cell), 0, n[:, None] - 1).astype(np.int64)
    ni = b[:, 0] - a[:, 0] + 1
    nj = b[:, 1] - a[:, 1] + 1
    cnt = ni * nj
    rep = np.repeat(np.arange(len(lo)), cnt)
    offs = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    ii = a[rep, 0] + offs // nj[rep]
    jj = a[rep, 1] + offs % nj[rep]
    return ii * n[rep] + jj, rep


def build_grid(
    tri_uv: np.ndarray, tri_id: np.ndarray | None = None, resolution: int | None = None
) -> TriangleGrid:
    """Build a `TriangleGrid` for triangles `tri_uv` (#T, 3, 2) (NumPy, non-degenerate).

    `resolution` (top-level buckets per side) defaults to `ceil(sqrt(#T))`
    (about one triangle per bucket), at most 1024. A bucket with `c >
    TARGET_BUCKET` candidates is split into `n x n` leaves, `n = ceil(2
    sqrt(c / TARGET_BUCKET))` (at most 32).
    """
    tri_uv = np.asarray(tri_uv, dtype=float)
    nt = tri_uv.shape[0]
    if tri_id is None:
        tri_id = np.arange(nt)
    if resolution is not None and int(resolution) < 1:
        raise ValueError(f"resolution must be a positive integer, got {resolution}")
    g = int(resolution) if resolution is not None else int(np.clip(np.ceil(np.sqrt(nt)), 1, 1024))
    lo, hi = tri_uv.min(1), tri_uv.max(1)
    # top level: the unit square as one box split g x g
    one = np.ones(nt, dtype=np.int64)
    bucket, tri = _box_pairs(lo, hi, np.zeros((nt, 2)), np.ones(nt), g * one)
    counts = np.bincount(bucket, minlength=g * g)
    n = np.where(counts > TARGET_BUCKET, np.ceil(2 * np.sqrt(counts / TARGET_BUCKET)), 1)
    n = np.minimum(n, 32).astype(np.int64)
    off = np.cumsum(n * n) - n * n
    # second level: split each bucket's pairs over its leaves
    bi, bj = bucket // g, bucket % g
    origin = np.stack([bi, bj], axis=1) / g
    sub, rep = _box_pairs(lo[tri], hi[tri], origin, np.full(len(tri), 1.0 / g), n[bucket])
    leaf_of = off[bucket[rep]] + sub
    item = tri[rep]
    order = np.lexsort((item, leaf_of))
    leaf_of, item = leaf_of[order], item[order]
    n_leaves = int((n * n).sum())
    lcount = np.bincount(leaf_of, minlength=n_leaves)
    lstart = np.cumsum(lcount) - lcount
    empty = np.flatnonzero(lcount == 0)
    if empty.size:  # store the triangles with the nearest centroids
        b_of_leaf = np.repeat(np.arange(g * g), n * n)
        loc = np.arange(n_leaves) - off[b_of_leaf]
        nb = n[b_of_leaf]
        centre = (
            np.stack([b_of_leaf // g, b_of_leaf % g], 1) / g
            + (np.stack([loc // nb, loc % nb], 1) + 0.5) / (g * nb)[:, None]
        )
        kf = min(EMPTY_FILL, nt)
        _, near = cKDTree(tri_uv.mean(1)).query(centre[empty], k=kf)
        near = np.asarray(near).reshape(empty.size, kf)
        lstart = lstart.copy()
        lstart[empty] = item.size + kf * np.arange(empty.size)
        lcount[empty] = kf
        item = np.concatenate([item, near.ravel()])
    a = tri_uv[:, 0]
    M = np.stack([tri_uv[:, 1] - a, tri_uv[:, 2] - a], axis=-1)  # nt, 2, 2 (columns: edges)
    dtype = jnp.result_type(float)
    i32 = jnp.int32
    return TriangleGrid(
        tri_uv=jnp.asarray(tri_uv, dtype=dtype),
        tri_inv=jnp.asarray(np.linalg.inv(M), dtype=dtype),
        tri_id=jnp.asarray(tri_id, dtype=i32),
        top=jnp.asarray(np.stack([off, n], axis=1).reshape(g, g, 2), dtype=i32),
        leaf=jnp.asarray(np.stack([lstart, lcount], axis=1), dtype=i32),
        items=jnp.asarray(item, dtype=i32),
        slots=jnp.arange(int(lcount.max()), dtype=i32),
    )


def locate_points(
    grid: TriangleGrid, st: Float[Array, "... 2"]
) -> tuple[Int[Array, "..."], Float[Array, "... 3"], Bool[Array, "..."]]:
    """Batched, jitted `grid.locate`: triangle index, barycentric coordinates, inside flag.

    Triangle indices refer to the grid's rows (`grid.tri_id[tri]` gives the mesh face).
    """
    return _locate_points(grid, jnp.asarray(st, dtype=grid.tri_uv.dtype))


@eqx.filter_jit
def _locate_points(grid, st):
    from ._surface import batched

    return batched(grid.locate, st)
