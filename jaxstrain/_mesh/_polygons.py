"""Polygons to triangles without degenerate triangles: quads by the better diagonal, n-gons by
ear clipping in the polygon's plane."""

from __future__ import annotations

import numpy as np

_RTOL = 1e-12  # a triangle is degenerate below this area relative to the squared mesh size


def _min_area(V) -> float:
    size = float(np.ptp(V, axis=0).max()) if len(V) else 0.0
    return 2.0 * _RTOL * max(size, np.finfo(float).tiny) ** 2


def triangulate_quads(V, Q) -> np.ndarray:
    """Quads (#Q, 4) to triangles (2#Q, 3): rows `2q`, `2q + 1` come from quad `q`.

    Of the two diagonals, one whose triangles are both non-degenerate and keep the
    quad's orientation (a concave quad has one such diagonal) is taken; the shorter
    one if both qualify.
    """
    V = np.asarray(V, dtype=float)
    Q = np.asarray(Q, dtype=np.int64)
    p = V[Q]  # q, 4, 3
    tiny = _min_area(V)
    normal = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])  # the quad's normal (Newell for 4)

    def ok(i, j, k, m):  # triangles (i, j, k), (i, k, m) of the diagonal i-k
        n1 = np.cross(p[:, j] - p[:, i], p[:, k] - p[:, i])
        n2 = np.cross(p[:, k] - p[:, i], p[:, m] - p[:, i])
        good = (np.linalg.norm(n1, axis=1) > tiny) & (np.linalg.norm(n2, axis=1) > tiny)
        return good & (np.sum(n1 * normal, 1) > 0) & (np.sum(n2 * normal, 1) > 0)

    ok02, ok13 = ok(0, 1, 2, 3), ok(1, 2, 3, 0)
    d02 = np.linalg.norm(p[:, 0] - p[:, 2], axis=1)
    d13 = np.linalg.norm(p[:, 1] - p[:, 3], axis=1)
    use02 = np.where(ok02 & ok13, d02 <= d13, ok02 | ~ok13)
    a = np.stack([Q[:, [0, 1, 2]], Q[:, [0, 2, 3]]], axis=1)
    b = np.stack([Q[:, [0, 1, 3]], Q[:, [1, 2, 3]]], axis=1)
    return np.where(use02[:, None, None], a, b).reshape(-1, 3)


def _ear_clip(P: np.ndarray, tiny: float) -> list[tuple[int, int, int]]:
    """Triangles (local indices) of a simple polygon `P` (n, 2), counter-clockwise or not."""
    n = len(P)
    area = 0.5 * np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])
    sign = 1.0 if area >= 0 else -1.0
    idx = list(range(n))
    tris = []

    def cross(a, b, c):
        return sign * ((P[b, 0] - P[a, 0]) * (P[c, 1] - P[a, 1]) - (P[b, 1] - P[a, 1]) * (P[c, 0] - P[a, 0]))

    while len(idx) > 3:
        m = len(idx)
        for k in range(m):
            a, b, c = idx[k - 1], idx[k], idx[(k + 1) % m]
            if cross(a, b, c) <= tiny:  # reflex or flat corner: not an ear
                continue
            inside = False
            for j in idx:
                if j in (a, b, c):
                    continue
                if cross(a, b, j) >= 0 and cross(b, c, j) >= 0 and cross(c, a, j) >= 0:
                    inside = True
                    break
            if not inside:
                tris.append((a, b, c))
                idx.pop(k)
                break
        else:  # no ear (a degenerate polygon): fan the rest; the mesh check reports it
            tris += [(idx[0], idx[i], idx[i + 1]) for i in range(1, len(idx) - 1)]
            return tris
    tris.append(tuple(idx))
    return tris


def triangulate_polygon(V, poly) -> np.ndarray:
    """One polygon (vertex indices, in order) to triangles (n - 2, 3) by ear clipping.

    The polygon is projected onto the plane of its Newell normal; corners where the
    boundary goes straight on (T-junctions) are never ear tips, so no zero-area triangle
    appears unless the polygon itself has no area.
    """
    poly = np.asarray(poly, dtype=np.int64)
    if len(poly) == 3:
        return poly[None]
    if len(poly) == 4:
        return triangulate_quads(V, poly[None])
    p = np.asarray(V, dtype=float)[poly]
    normal = np.sum(np.cross(p, np.roll(p, -1, axis=0)), axis=0)  # Newell
    nn = np.linalg.norm(normal)
    if nn == 0:
        return np.stack([np.full(len(poly) - 2, poly[0]), poly[1:-1], poly[2:]], 1)
    normal = normal / nn
    e1 = p[1] - p[0] - np.dot(p[1] - p[0], normal) * normal
    if np.linalg.norm(e1) == 0:
        e1 = np.cross(normal, [1.0, 0.0, 0.0])
        if np.linalg.norm(e1) < 1e-6:
            e1 = np.cross(normal, [0.0, 1.0, 0.0])
    e1 = e1 / np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    P = np.stack([(p - p[0]) @ e1, (p - p[0]) @ e2], 1)
    scale = float(np.ptp(P, axis=0).max()) or 1.0
    tris = _ear_clip(P, _RTOL * scale * scale)
    return poly[np.asarray(tris, dtype=np.int64)]


def triangulate_faces(V, faces) -> tuple[np.ndarray, np.ndarray]:
    """Faces of any sizes (a list of index sequences) to triangles.

    **Returns:** `(F, source)`: triangles (#T, 3) and the face each comes from (#T,).
    Triangles and quads are handled in bulk, larger polygons one by one.
    """
    sizes = np.fromiter((len(f) for f in faces), dtype=np.int64, count=len(faces))
    out, src = [], []
    for n in np.unique(sizes):
        rows = np.flatnonzero(sizes == n)
        if n == 3:
            out.append(np.asarray([faces[i] for i in rows], dtype=np.int64).reshape(-1, 3))
            src.append(rows)
        elif n == 4:
            out.append(triangulate_quads(V, np.asarray([faces[i] for i in rows], dtype=np.int64)))
            src.append(np.repeat(rows, 2))
        else:
            for i in rows:
                tri = triangulate_polygon(V, faces[i])
                out.append(tri)
                src.append(np.full(len(tri), i))
    if not out:
        return np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    F, source = np.concatenate(out), np.concatenate(src)
    order = np.argsort(source, kind="stable")  # triangles in the order of their faces
    return F[order], source[order]
