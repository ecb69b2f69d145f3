"""The two-level bucket grid both point locators share (the square's `_mesh._locate.TriangleGrid`
and the sphere's `_surfaces._sphere_locate.SphereLocator`): its fields, its NumPy build steps
(item boxes bucketed into sub-grids of boxes, leaves sized, listed and packed) and the jitted
lookup of a point's leaf and candidates."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Int

from .arrays import device_array, pad_rows, padded_length

TARGET_BUCKET = 16  # buckets holding more candidates are split into a sub-grid


class BucketGrid(eqx.Module):
    """A bucket grid over `[0,1]^2` (per cube face on the sphere), one level of sub-grids: the
    fields the locators share (pytree leaves).

    `top` (..., g, g, 2) first leaf and sub-grid size `n` of each bucket; `leaf` (#L, 2) start and
    count of each leaf's candidates in `items` (#P,); `slots` (K,) `= arange(K)`, the candidates
    tested per query. `#L`, `#P` and `K` are padded up to `padded_length` (leaves no query
    reaches, items no leaf lists, slots that repeat a leaf's last candidate), so that meshes of
    one template share shapes.
    """

    top: Int[Array, "... g g 2"]
    leaf: Int[Array, "nl 2"]
    items: Int[Array, " np"]
    slots: Int[Array, " k"]

    @property
    def resolution(self) -> int:
        """Top-level buckets per side `g` (per cube face on the sphere, where `top` is
        (6, g, g, 2))."""
        return self.top.shape[-2]

    @property
    def bucket_size(self) -> int:
        """Candidates tested per query `K` (in the first pass on the sphere)."""
        return self.slots.shape[-1]


def box_pairs(lo, hi, origin, size, n):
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


def checked_resolution(resolution, default: int) -> int:
    """The top level's buckets per side `g`: `resolution` (a positive integer) or `default`."""
    if resolution is not None and int(resolution) < 1:
        raise ValueError(f"resolution must be a positive integer, got {resolution}")
    return int(resolution) if resolution is not None else default


def top_cells(lo, hi, g: int):
    """`(cell, rep)`: the top-level buckets (flat over `g x g`) that the boxes `[lo, hi]` (#P, 2)
    in `[0,1]^2` meet, and the box each pair repeats (`box_pairs` of the unit square)."""
    m = len(lo)
    return box_pairs(lo, hi, np.zeros((m, 2)), np.ones(m), g * np.ones(m, dtype=np.int64))


def split_buckets(lo, hi, bucket, g: int, n_buckets: int):
    """The second level for the (item, bucket) pairs with boxes `[lo, hi]` (#P, 2), `bucket` flat
    over `g x g` buckets (per cube face on the sphere): `(n, off, sub, rep, origin)`, each
    bucket's sub-grid size and first leaf (#B,), the leaves (sub-cells) each pair meets and the
    pair each repeats (`box_pairs`), and each pair's bucket corner (#P, 2). A bucket with `c >
    TARGET_BUCKET` candidates is split into `n x n` leaves, `n = ceil(2 sqrt(c / TARGET_BUCKET))`
    (at most 32)."""
    counts = np.bincount(bucket, minlength=n_buckets)
    n = np.where(counts > TARGET_BUCKET, np.ceil(2 * np.sqrt(counts / TARGET_BUCKET)), 1)
    n = np.minimum(n, 32).astype(np.int64)
    local = bucket % (g * g)
    origin = np.stack([local // g, local % g], axis=1) / g
    sub, rep = box_pairs(lo, hi, origin, np.full(len(bucket), 1.0 / g), n[bucket])
    return n, np.cumsum(n * n) - n * n, sub, rep, origin


def leaf_lists(leaf_of, item, n_leaves: int, unique: bool = False):
    """`(item, lcount, lstart)`: the items of the (leaf, item) pairs sorted by leaf, then item,
    and each leaf's count and start in them (`unique`: an item listed twice in one leaf once)."""
    order = np.lexsort((item, leaf_of))
    leaf_of, item = leaf_of[order], item[order]
    if unique:
        keep = np.ones(item.size, bool)
        keep[1:] = (leaf_of[1:] != leaf_of[:-1]) | (item[1:] != item[:-1])
        leaf_of, item = leaf_of[keep], item[keep]
    lcount = np.bincount(leaf_of, minlength=n_leaves)
    return item, lcount, np.cumsum(lcount) - lcount


def bucket_fields(off, n, top_shape, lstart, lcount, item) -> dict:
    """The `top`, `leaf` and `items` fields of a `BucketGrid` (int32 device arrays; the lengths
    that depend on the map padded, `padded_length`)."""
    i32 = jnp.int32
    leaf = np.stack([lstart, lcount], axis=1)
    return dict(
        top=device_array(np.stack([off, n], axis=1).reshape(top_shape), dtype=i32),
        leaf=device_array(pad_rows(leaf, padded_length(len(leaf)), (0, 1)), dtype=i32),
        items=device_array(pad_rows(item, padded_length(len(item)), 0), dtype=i32),
    )


def leaf_candidates(grid: BucketGrid, uv, slots, face=None):
    """Candidates (N, len(slots)) of the leaves holding points `uv` (N, 2) of `[0,1]^2` (of the
    cube faces `face` (N,) on the sphere), and each leaf's count (N,)."""
    g = grid.resolution
    x = uv * g
    ij = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, g - 1)
    top = grid.top[ij[:, 0], ij[:, 1]] if face is None else grid.top[face, ij[:, 0], ij[:, 1]]
    off, n = top[:, 0], top[:, 1]  # N, 2
    sub = jnp.clip(jnp.floor((x - ij) * n[:, None]).astype(jnp.int32), 0, n[:, None] - 1)
    se = grid.leaf[off + sub[:, 0] * n + sub[:, 1]]  # N, 2
    return grid.items[se[:, :1] + jnp.minimum(slots[None, :], se[:, 1:] - 1)], se[:, 1]


@eqx.filter_jit
def locate_batch(locate_flat, grid, x, dim: int):
    """`locate_flat(grid, points (N, dim))` for points `x` (..., dim) of any batch shape
    (jitted): `(triangle (...), bary (..., 3), inside (...))`."""
    batch = x.shape[:-1]
    tri, bary, inside = locate_flat(grid, x.reshape(-1, dim))
    return tri.reshape(batch), bary.reshape(batch + (3,)), inside.reshape(batch)
