"""Baselines a user would write without jaxstrain: vectorised NumPy, and libigl's gradient operator.

- `numpy_mesh_strain`: per-face deformation gradient `F = Y X^{-1}` from the
  edge vectors in each triangle's frame, `np.linalg.inv` / `np.linalg.eigh`.
- `igl_mesh_strain`: the libigl route: `G = igl.grad(V_ref, F)` (3#F by #V),
  `G @ V_def` is the per-face 3x3 deformation gradient; restricted to the
  reference tangent frame it gives `C = (F B)^T (F B)` and the Green strain.
- `numpy_grid_strain`: the `neighbors` evaluator (least-squares `F` from
  points on a tangent circle) for NumPy surface functions, Jacobians by
  central differences.

All return a dict with `E1 >= E2`, `dir1`, `dir2` (reference, 3D),
`dir1_def`, `dir2_def`, `energy`, `J` — the same conventions as
`jaxstrain.StrainField`.
"""

from __future__ import annotations

import numpy as np


def _normalize(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _fields_from_tangent_map(M, B, green):
    """Principal strains and directions from the Green tensor (reference frame).

    `M` (..., 3, 2) maps reference frame coordinates to deformed 3D vectors.
    """
    w, v = np.linalg.eigh(green)  # ascending
    a1, a2 = v[..., :, 1], v[..., :, 0]
    return {
        "E1": w[..., 1],
        "E2": w[..., 0],
        "dir1": np.einsum("...ij,...j->...i", B, a1),
        "dir2": np.einsum("...ij,...j->...i", B, a2),
        "dir1_def": _normalize(np.einsum("...ij,...j->...i", M, a1)),
        "dir2_def": _normalize(np.einsum("...ij,...j->...i", M, a2)),
        "energy": np.sum(green * green, axis=(-2, -1)),
    }


def _strain_from_F(Fd, B, Bt):
    green = 0.5 * (np.swapaxes(Fd, -1, -2) @ Fd - np.eye(2, dtype=Fd.dtype))
    out = _fields_from_tangent_map(Bt @ Fd, B, green)
    out["J"] = np.linalg.det(Fd)
    out["F"] = Fd
    return out


def _face_frames(V, F):
    v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e1, e2 = v1 - v0, v2 - v0
    t1 = _normalize(e1)
    n = _normalize(np.cross(e1, e2))
    B = np.stack([t1, np.cross(n, t1)], axis=-1)  # #F, 3, 2
    X = np.swapaxes(B, -1, -2) @ np.stack([e1, e2], axis=-1)  # edges in the frame, 2x2
    return B, X


def numpy_mesh_strain(V_ref, V_def, F) -> dict:
    """Per-face strain (#F,) with vectorised NumPy."""
    B, X = _face_frames(V_ref, F)
    Bt, Y = _face_frames(V_def, F)
    return _strain_from_F(Y @ np.linalg.inv(X), B, Bt)


def igl_mesh_strain(V_ref, V_def, F) -> dict:
    """Per-face strain (#F,) from libigl's gradient operator (float64; libigl has no float32)."""
    import igl

    V_ref = np.ascontiguousarray(V_ref, dtype=np.float64)
    V_def = np.ascontiguousarray(V_def, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    nf = F.shape[0]
    G = igl.grad(V_ref, F)  # rows [Gx; Gy; Gz], each #F by #V
    D = (G @ V_def).reshape(3, nf, 3)  # D[j, f, i] = d x_i / d X_j
    grad = np.transpose(D, (1, 2, 0))  # #F, 3 (deformed i), 3 (reference j)
    B, _ = _face_frames(V_ref, F)
    M = grad @ B  # #F, 3, 2: images of the frame vectors
    C = np.swapaxes(M, -1, -2) @ M
    green = 0.5 * (C - np.eye(2))
    out = _fields_from_tangent_map(M, B, green)
    out["J"] = np.sqrt(np.linalg.det(C))
    return out


def _fd_jacobian(fn, st, h):
    es = np.array([h, 0.0], dtype=st.dtype)
    et = np.array([0.0, h], dtype=st.dtype)
    fs = (fn(st + es) - fn(st - es)) / (2 * h)
    ft = (fn(st + et) - fn(st - et)) / (2 * h)
    return np.stack([fs, ft], axis=-1)


def _frame(J):
    e1 = _normalize(J[..., 0])
    n = _normalize(np.cross(J[..., 0], J[..., 1]))
    return np.stack([e1, np.cross(n, e1)], axis=-1)


def numpy_grid_strain(f, g, st, samples: int = 8, h: float | None = None) -> dict:
    """`neighbors`-method strain at parameter points `st` (..., 2) between NumPy surfaces `f`, `g`.

    `f`, `g` map (..., 2) to (..., 3). Circle radius 1% of `sqrt(|f_s x f_t|)`
    (jaxstrain's default); `samples` points on it.
    """
    st = np.asarray(st)
    if h is None:
        h = 1e-5 if st.dtype == np.float64 else 1e-3
    Jf, Jg = _fd_jacobian(f, st, h), _fd_jacobian(g, st, h)
    B, Bt = _frame(Jf), _frame(Jg)
    radius = 0.01 * np.sqrt(np.linalg.norm(np.cross(Jf[..., 0], Jf[..., 1]), axis=-1))
    ang = np.arange(samples) * (2 * np.pi / samples)
    circle = np.stack([np.cos(ang), np.sin(ang)], axis=-1).astype(st.dtype)  # K, 2
    A_inv = np.linalg.inv(np.swapaxes(B, -1, -2) @ Jf)
    delta = radius[..., None, None] * np.einsum("...ij,kj->...ki", A_inv, circle)
    p, pt = f(st), g(st)
    q, qt = f(st[..., None, :] + delta), g(st[..., None, :] + delta)
    X = np.einsum("...ji,...kj->...ki", B, q - p[..., None, :])  # ..., K, 2
    Y = np.einsum("...ji,...kj->...ki", Bt, qt - pt[..., None, :])
    XtX = np.einsum("...ki,...kj->...ij", X, X)
    YtX = np.einsum("...ki,...kj->...ij", Y, X)
    return _strain_from_F(YtX @ np.linalg.inv(XtX), B, Bt)
