"""Bucketing of item bounding boxes into sub-grids of boxes (the point locators' build step)."""

from __future__ import annotations

import numpy as np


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
