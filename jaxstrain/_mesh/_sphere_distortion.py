"""Distortion of a spherical parameterisation (`MeshSurface.distortion()` on a closed mesh)."""

from __future__ import annotations

import numpy as np


def _frame_coords(P):
    """Each triangle (#F, 3, 3) in an orthonormal frame of its own plane: (#F, 2, 2) edge columns."""
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    u = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
    n = np.cross(e1, e2)
    v = np.cross(n / np.linalg.norm(n, axis=1, keepdims=True), u)
    return np.stack([np.stack([np.sum(e * u, 1), np.sum(e * v, 1)], 1) for e in (e1, e2)], 2)


def _spherical_areas(X, F):
    """Areas of the spherical triangles `X[F]` (Van Oosterom–Strackee)."""
    a, b, c = X[F[:, 0]], X[F[:, 1]], X[F[:, 2]]
    num = np.abs(np.sum(a * np.cross(b, c), axis=1))
    den = 1.0 + np.sum(a * b, 1) + np.sum(b * c, 1) + np.sum(c * a, 1)
    return 2.0 * np.arctan2(num, den)


def sphere_distortion(V, F, X, n: int) -> dict:
    """`uv_distortion`'s numbers for a spherical map `X` (#V by 3 unit vectors).

    Per face, the affine map from the chord triangle `X[F]` to the 3D triangle `V[F]` has singular
    values `s1 >= s2`: angle distortion `s1 / s2`; area distortion the face's share of the 3D
    area over its share of the sphere (spherical triangle areas). `cell_share_max`: over the
    cells of a cubed sphere of `n x n x 6` cells, the largest ratio of the 3D area a cell holds
    to the sphere area it covers (both shares of their totals; each face counted in the cell
    nearest its centroid's direction, so that the binning cancels): 1 for an even map.
    `flipped`: faces with `det[x0, x1, x2] <= 0`.
    """
    from .._surfaces._cubed_sphere import cubed_sphere
    from ._checks import face_areas
    from ._distortion import distortion_summary

    V, X, F = np.asarray(V, np.float64), np.asarray(X, np.float64), np.asarray(F, np.int64)
    A3 = _frame_coords(V[F])
    Ax = _frame_coords(X[F])
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.linalg.svd(A3 @ np.linalg.inv(Ax), compute_uv=False)
        angle = s[:, 0] / s[:, 1]
    a3 = face_areas(V, F)
    asph = _spherical_areas(X, F)
    w = a3 / a3.sum()
    with np.errstate(divide="ignore", invalid="ignore"):
        area = w / (asph / asph.sum())

    from scipy.spatial import cKDTree

    centres = cubed_sphere(int(n)).points
    _, cell = cKDTree(centres).query(X[F].mean(axis=1))  # the nearest cell centre's direction
    held = np.bincount(cell, weights=w, minlength=len(centres))
    cover = np.bincount(cell, weights=asph / asph.sum(), minlength=len(centres))
    with np.errstate(divide="ignore", invalid="ignore"):
        shares = np.where(cover > 0, held / cover, 0.0)  # 3D share over sphere share, per cell
    flipped = int(np.sum(np.sum(X[F[:, 0]] * np.cross(X[F[:, 1]], X[F[:, 2]]), 1) <= 0))
    return distortion_summary(area, angle, w, float(shares.max()), flipped)
