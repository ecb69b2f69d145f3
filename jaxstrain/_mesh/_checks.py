"""Input checks and small geometry of triangle meshes: the mesh stage owns them."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


def _as_array(x):
    """JAX arrays and tracers as they are (no copy to the host); anything else through NumPy."""
    return x if isinstance(x, (jax.Array, jax.core.Tracer)) else np.asarray(x)


def check_mesh_shapes(V, F, name_v: str = "V", name_f: str = "F"):
    """The checks of `check_mesh` that need no values (shapes, dtypes, emptiness): the same for
    concrete and traced arrays. Returns `(V, F)` without copying JAX arrays to the host; a concrete
    floating `F` of whole numbers becomes an integer NumPy array (a traced one is refused)."""
    V, F = _as_array(V), _as_array(F)
    _check_vertex_shape(V, name_v)
    return V, _checked_face_shape(F, name_f)


def _check_vertex_shape(V, name_v: str) -> None:
    """Refuse vertices `V` of a wrong shape, empty, not numbers or complex (`_check_real`)."""
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"{name_v} must have shape (#V, 3), got {tuple(V.shape)}")
    if V.shape[0] == 0:
        raise ValueError(f"{name_v} is empty (0 vertices)")
    if not np.issubdtype(V.dtype, np.number):
        raise ValueError(f"{name_v} must be numeric, got dtype {V.dtype}")
    _check_real(V, name_v, stacklevel=5)


def _checked_face_shape(F, name_f: str):
    """`F` checked for its shape and integer indices (a concrete floating `F` of whole numbers
    as int64 NumPy)."""
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"{name_f} must have shape (#F, 3), got {tuple(F.shape)}")
    if F.shape[0] == 0:
        raise ValueError(f"{name_f} is empty (0 faces)")
    if not np.issubdtype(F.dtype, np.integer):
        if isinstance(F, jax.core.Tracer) or not np.issubdtype(F.dtype, np.floating):
            raise ValueError(f"{name_f} must hold integer vertex indices, got dtype {F.dtype}")
        F = np.asarray(F)
        if not np.all(F == np.round(F)):
            raise ValueError(f"{name_f} must hold integer vertex indices, got dtype {F.dtype}")
        F = F.astype(np.int64)
    return F


def _check_real(V, name_v: str, stacklevel: int = 4) -> None:
    """Refuse complex coordinates; warn for float16 (its rounding alone gives strain errors)."""
    if np.issubdtype(V.dtype, np.complexfloating):
        raise ValueError(f"{name_v} must be real, got complex dtype {V.dtype}")
    if V.dtype == np.float16:
        import warnings

        warnings.warn(
            f"{name_v} is float16 (about 3 significant digits): its rounding alone can give "
            "strain errors of order 1e-3 to 1e-2; pass float32 or float64 coordinates",
            UserWarning,
            stacklevel=stacklevel,
        )


def vertex_extent2(V):
    """Squared largest coordinate extent of `V` (the scale of `check_mesh`'s zero-area test), JAX."""
    ext = jnp.max(jnp.max(V, axis=0) - jnp.min(V, axis=0))
    return jnp.maximum(ext, jnp.finfo(V.dtype).tiny) ** 2


ZERO_AREA_RTOL = 1e-14  # a face is zero-area when its area <= ZERO_AREA_RTOL * extent^2


def raise_or_error_if(value, flags, messages, explain):
    """Act on the flags of an in-program check (`flags` (k,) bool, `messages` k strings).

    Concrete flags: if one is set, `explain()` (the NumPy checks, which raise a `ValueError`
    naming the offending entries) runs, and if it does not raise, a `ValueError` with the first
    set flag's message; otherwise `value` is returned. Traced flags (inside `jit`/`grad`/`vmap`):
    `value` through `equinox.branched_error_if`, which raises at run time with the first set
    flag's message.
    """
    if isinstance(flags, jax.core.Tracer):
        return eqx.branched_error_if(value, jnp.any(flags), jnp.argmax(flags), tuple(messages))
    flags = np.asarray(flags)
    if flags.any():
        explain()
        raise ValueError(messages[int(np.argmax(flags))])
    return value


def check_mesh(V, F, name_v: str = "V", name_f: str = "F", *, allow_degenerate=False):
    """Validate a triangle mesh at the API boundary; returns NumPy arrays `(V, F)`.

    Raises `ValueError` naming the argument for wrong shapes, non-finite
    coordinates, face indices out of range and (unless `allow_degenerate`)
    zero-area faces.
    """
    V = np.asarray(V)
    _check_vertex_shape(V, name_v)
    if not np.all(np.isfinite(V)):
        bad = np.flatnonzero(~np.all(np.isfinite(V), axis=1))
        raise ValueError(f"{name_v} has NaN or inf coordinates at vertices {bad[:5].tolist()}")
    F = _checked_face_shape(np.asarray(F), name_f)
    if F.min() < 0 or F.max() >= V.shape[0]:
        raise ValueError(
            f"{name_f} has vertex indices out of range [0, {V.shape[0] - 1}]: "
            f"min {F.min()}, max {F.max()}"
        )
    if not allow_degenerate:
        area = face_areas(V, F)
        scale = max(float(np.ptp(V, axis=0).max()), np.finfo(float).tiny) ** 2
        bad = np.flatnonzero(area <= 1e-14 * scale)
        if bad.size:
            raise ValueError(
                f"{name_v} has {bad.size} zero-area faces (triangles of {name_f} whose corners are "
                f"collinear or coincide; first: {bad[:5].tolist()})"
            )
    return V, F


def unused_and_repeating(F, nv: int):
    """`(vertices in no face, faces that repeat a vertex)`: index arrays, for the topology checks
    of the square's and the sphere's parameterisations (each says what it supports)."""
    used = np.zeros(nv, bool)
    used[F.ravel()] = True
    rep = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    return np.flatnonzero(~used), np.flatnonzero(rep)


def face_areas(V, F) -> np.ndarray:
    """Triangle areas (#F,) with NumPy."""
    V = np.asarray(V, dtype=float)
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    return 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)


def triangulate(V, F) -> np.ndarray:
    """Split quads (#F by 4) into two triangles each, along the shorter 3D diagonal of
    those that give two non-degenerate triangles with the quad's orientation.

    Triangles (#F by 3) are returned unchanged. The triangles of quad `q` are
    rows `2q` and `2q + 1`, with the quad's orientation.
    """
    F = np.asarray(F)
    if F.ndim == 2 and F.shape[1] == 4:
        V = np.asarray(V, dtype=float)
        if not np.issubdtype(F.dtype, np.integer):
            F = F.astype(np.int64)
        if F.size and (F.min() < 0 or F.max() >= len(V)):
            raise ValueError(
                f"F has vertex indices out of range [0, {len(V) - 1}]: min {F.min()}, max {F.max()}"
            )
        from ._polygons import triangulate_quads

        return triangulate_quads(V, F)
    return F


def unwrap_triangles(uv: np.ndarray, F: np.ndarray, periodic_s: bool):
    """Per-face UV corners; on a periodic domain seam-crossing faces are unwrapped.

    **Returns:** `(tri_uv, tri_face)`: corners (#T, 3, 2) and the face each row
    comes from. With `periodic_s`, each face's `s` values are made continuous
    (differences below 1/2), the face is shifted so its smallest `s` lies in
    `[0, 1)`, and a copy shifted by -1 is added for faces reaching past `s = 1`.
    """
    tri = uv[F].astype(float)  # nf, 3, 2
    face = np.arange(len(F))
    if not periodic_s:
        return tri, face
    s = tri[..., 0]
    s = s[:, :1] + (np.mod(s - s[:, :1] + 0.5, 1.0) - 0.5)
    s = s - np.floor(s.min(axis=1, keepdims=True))
    tri[..., 0] = s
    over = s.max(axis=1) > 1.0
    copy = tri[over].copy()
    copy[..., 0] -= 1.0
    return np.concatenate([tri, copy]), np.concatenate([face, face[over]])


def signed_areas(tri_uv: np.ndarray) -> np.ndarray:
    """Signed areas (#T,) of 2D triangles (#T, 3, 2); positive counter-clockwise."""
    e1 = tri_uv[:, 1] - tri_uv[:, 0]
    e2 = tri_uv[:, 2] - tri_uv[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def check_uv_triangles(tri_uv: np.ndarray, tri_face: np.ndarray, name: str = "uv") -> None:
    """Raise `ValueError` for degenerate or flipped UV triangles (orientation by majority)."""
    area = signed_areas(tri_uv)
    scale = np.median(np.abs(area)) if area.size else 0.0
    tiny = np.abs(area) <= 1e-9 * max(scale, np.finfo(float).tiny)
    if tiny.any():
        bad = np.unique(tri_face[tiny])
        raise ValueError(
            f"{name} gives {bad.size} zero-area (degenerate) triangles in the parameter domain "
            f"(faces {bad[:5].tolist()}); every face needs a non-degenerate UV triangle"
        )
    sign = 1.0 if np.sum(area > 0) >= np.sum(area < 0) else -1.0
    flipped = np.unique(tri_face[sign * area < 0])
    if flipped.size:
        raise ValueError(
            f"{name} has {flipped.size} flipped triangles (orientation opposite to the majority; "
            f"faces {flipped[:5].tolist()}): the parameterisation folds over itself"
        )


def check_uv(uv, nv: int, periodic_s: bool, name: str = "uv") -> np.ndarray:
    """Validate user UV coordinates (#V by 2); returns a float NumPy array (`s` mod 1 if periodic)."""
    uv = np.asarray(uv)
    if uv.ndim != 2 or uv.shape != (nv, 2):
        raise ValueError(f"{name} must have shape (#V, 2) = ({nv}, 2), got {uv.shape}")
    if not np.issubdtype(uv.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {uv.dtype}")
    uv = uv.astype(float)
    if not np.all(np.isfinite(uv)):
        bad = np.flatnonzero(~np.all(np.isfinite(uv), axis=1))
        raise ValueError(f"{name} has NaN or inf at vertices {bad[:5].tolist()}")
    tol = 1e-6
    cols = [1] if periodic_s else [0, 1]
    for c in cols:
        lo, hi = uv[:, c].min(), uv[:, c].max()
        if lo < -tol or hi > 1 + tol:
            which = "st"[c]
            raise ValueError(
                f"{name} {which} values must lie in [0, 1], got min {lo:.6g}, max {hi:.6g}"
                + (" (s may be any real on a periodic mesh)" if periodic_s else "")
            )
    uv = uv.copy()
    uv[:, 1] = np.clip(uv[:, 1], 0.0, 1.0)
    if periodic_s:
        uv[:, 0] = np.mod(uv[:, 0], 1.0)
    else:
        uv[:, 0] = np.clip(uv[:, 0], 0.0, 1.0)
    return uv
