"""Fields on a triangulated unit sphere resampled onto a longitude/latitude grid (NumPy only).

A map of the sphere domain (`plot.plot_sphere_domain`) draws a regular longitude/latitude
grid: every cell is filled, across the antimeridian and at the poles, which a scatter of
the grid points or a triangulation in (lon, lat) leaves blank or smeared.
"""

from __future__ import annotations

import numpy as np


def lonlat_grid(n_lat: int = 90):
    """Cell edges `(lon (n_lat + 1, 2 n_lat + 1), lat (...))` in radians and the unit vectors
    (n_lat, 2 n_lat, 3) of the cell centres: longitude `atan2(y, x)`, latitude `asin(z)`."""
    lon_e = np.linspace(-np.pi, np.pi, 2 * n_lat + 1)
    lat_e = np.linspace(-0.5 * np.pi, 0.5 * np.pi, n_lat + 1)
    lon_c, lat_c = 0.5 * (lon_e[1:] + lon_e[:-1]), 0.5 * (lat_e[1:] + lat_e[:-1])
    LAT, LON = np.meshgrid(lat_c, lon_c, indexing="ij")
    p = np.stack([np.cos(LAT) * np.cos(LON), np.cos(LAT) * np.sin(LON), np.sin(LAT)], axis=-1)
    lat_E, lon_E = np.meshgrid(lat_e, lon_e, indexing="ij")
    return lon_E, lat_E, p


def _weights(p, n, sign):
    """Signed barycentric products (P, K, 3) of points `p` (P, 3) against faces' edge normals."""
    return np.einsum("pd,pkcd->pkc", p, n) * sign


def locate(p, corners, candidates: int = 8):
    """For unit vectors `p` (N, 3): `(face (N,), weights (N, 3))`, the spherical triangle of
    `corners` (M, 3, 3) that the ray through `p` hits and its barycentric weights (of the flat
    triangle, as drawn). Either orientation; a point on a shared edge takes the first face found;
    a point in no face (a hole in the triangulation) gets face -1. Tested against the
    `candidates` faces with the nearest centroids (a k-d tree), then every face for the rest."""
    from scipy.spatial import cKDTree

    p = np.asarray(p, float).reshape(-1, 3)
    X = np.asarray(corners, float)
    n = np.cross(X[:, [1, 2, 0]], X[:, [2, 0, 1]])  # opposite-edge normals: x1 x x2, ...
    sign = np.sign(np.einsum("kd,kd->k", X[:, 0], n[:, 0]))  # orientation of each face
    face = np.full(len(p), -1, np.int64)
    weights = np.zeros((len(p), 3))
    if len(X) == 0:
        return face, weights

    def test(rows, cand):  # cand (P, K) face indices; fills face/weights where one holds p
        b = _weights(p[rows], n[cand], sign[cand][..., None])
        inside = np.all(b >= -1e-12, axis=2) & (b.sum(axis=2) > 0)
        hit = inside.any(axis=1)
        k = np.argmax(inside, axis=1)
        w = np.clip(np.take_along_axis(b, k[:, None, None], axis=1)[:, 0], 0.0, None)
        face[rows[hit]] = np.take_along_axis(cand, k[:, None], axis=1)[hit, 0]
        weights[rows[hit]] = (w / np.maximum(w.sum(axis=1, keepdims=True), 1e-300))[hit]

    centroids = X.mean(axis=1)
    k = min(candidates, len(X))
    _, near = cKDTree(centroids).query(p, k=k)
    test(np.arange(len(p)), np.asarray(near).reshape(len(p), k))
    rest = np.flatnonzero(face < 0)
    chunk = max(1, 500_000 // len(X))  # every face: ~36 MB of corner normals a chunk
    for a in range(0, len(rest), chunk):
        rows = rest[a : a + chunk]
        test(rows, np.broadcast_to(np.arange(len(X)), (len(rows), len(X))))
    return face, weights


def resample(values, points, triangles, p, *, location=None):
    """Per-point `values` (N,) at unit vectors `points` (N, 3), linearly interpolated on the
    triangles (M, 3) at the unit vectors `p` (..., 3); `location` reuses a `locate` result."""
    points = np.asarray(points, float)
    tri = np.asarray(triangles)
    shape = np.shape(p)[:-1]
    face, w = location if location is not None else locate(p, points[tri])
    v = np.asarray(values, float)
    out = np.einsum("pc,pc->p", w, v[tri[np.maximum(face, 0)]])
    missing = face < 0  # no face: the nearest grid point's value
    if missing.any():
        q = np.asarray(p, float).reshape(-1, 3)[missing]
        out[missing] = v[np.argmax(q @ points.T, axis=1)]
    return out.reshape(shape)


def inside_any(p, corners) -> np.ndarray:
    """Whether each unit vector `p` (..., 3) lies in one of the spherical triangles `corners`
    (K, 3, 3) (either orientation; e.g. the cap faces of a capped mesh)."""
    shape = np.shape(p)[:-1]
    if len(corners) == 0:
        return np.zeros(shape, bool)
    face, _ = locate(p, corners)
    return (face >= 0).reshape(shape)
