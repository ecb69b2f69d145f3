"""Per-face strain between two meshes with the same connectivity."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._field import StrainField, strain_from_F
from ._linalg import inv2, normalize


def _face_frames(V, F):
    """Edge vectors (#F, 3, 2) and orthonormal frames (#F, 3, 2) of each triangle."""
    v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    edges = jnp.stack([v1 - v0, v2 - v0], axis=-1)
    t1 = normalize(edges[..., 0])
    n = normalize(jnp.cross(edges[..., 0], edges[..., 1]))
    t2 = jnp.cross(n, t1)
    return edges, jnp.stack([t1, t2], axis=-1)


@jax.jit
def _mesh_strain(V_ref, V_def, F):
    E, B = _face_frames(V_ref, F)
    Et, Bt = _face_frames(V_def, F)
    X = jnp.swapaxes(B, -1, -2) @ E  # edges in the reference frame, columns
    Y = jnp.swapaxes(Bt, -1, -2) @ Et
    return strain_from_F(Y @ inv2(X), B, Bt)


def check_mesh(V, F, name_v: str = "V", name_f: str = "F", *, allow_degenerate=False):
    """Validate a triangle mesh at the API boundary; returns NumPy arrays `(V, F)`.

    Raises `ValueError` naming the argument for wrong shapes, non-finite
    coordinates, face indices out of range and (unless `allow_degenerate`)
    zero-area faces.
    """
    V = np.asarray(V)
    F = np.asarray(F)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"{name_v} must have shape (#V, 3), got {V.shape}")
    if V.shape[0] == 0:
        raise ValueError(f"{name_v} is empty (0 vertices)")
    if not np.issubdtype(V.dtype, np.number):
        raise ValueError(f"{name_v} must be numeric, got dtype {V.dtype}")
    if not np.all(np.isfinite(V)):
        bad = np.flatnonzero(~np.all(np.isfinite(V), axis=1))
        raise ValueError(f"{name_v} has NaN or inf coordinates at vertices {bad[:5].tolist()}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"{name_f} must have shape (#F, 3), got {F.shape}")
    if F.shape[0] == 0:
        raise ValueError(f"{name_f} is empty (0 faces)")
    if not np.issubdtype(F.dtype, np.integer):
        if np.issubdtype(F.dtype, np.floating) and np.all(F == np.round(F)):
            F = F.astype(np.int64)
        else:
            raise ValueError(f"{name_f} must hold integer vertex indices, got dtype {F.dtype}")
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
                f"{name_v} has {bad.size} zero-area faces of {name_f} (first: {bad[:5].tolist()})"
            )
    return V, F


def face_areas(V, F) -> np.ndarray:
    """Triangle areas (#F,) with NumPy."""
    V = np.asarray(V, dtype=float)
    e1 = V[F[:, 1]] - V[F[:, 0]]
    e2 = V[F[:, 2]] - V[F[:, 0]]
    return 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)


def mesh_strain(
    V_ref: Float[Array, "nv 3"],
    V_def: Float[Array, "nv 3"],
    F: Int[Array, "nf 3"],
) -> StrainField:
    """Exact per-face strain of the piecewise-linear map between two meshes.

    Vertex `i` of `V_ref` corresponds to vertex `i` of `V_def` (same
    connectivity `F`). Each triangle maps linearly, so its deformation
    gradient is exact: `F = Y X^{-1}` with `X`, `Y` the two edge vectors in the
    reference and deformed triangle frames (`e1` along the first edge `v1 - v0`,
    `n` the right-handed normal, `e2 = n x e1`). This is the per-element strain
    of GIBBON/MultiDIC-style tools.

    **Arguments:**

    - `V_ref`, `V_def`: #V by 3 vertex positions (any length unit).
    - `F`: #F by 3 vertex indices (triangles).

    **Returns:** a `StrainField` of batch shape (#F,). Use `face_to_vertex` to
    area-weight any per-face field to the vertices. Differentiable with
    respect to both vertex arrays (call `mesh_strain_unchecked` inside `jax.grad`).
    """
    V_ref_np, F_np = check_mesh(V_ref, F, "V_ref", "F")
    V_def_np, _ = check_mesh(V_def, F_np, "V_def", "F")
    if V_def_np.shape != V_ref_np.shape:
        raise ValueError(
            f"V_ref and V_def must have the same shape (same vertices), got {V_ref_np.shape} "
            f"and {V_def_np.shape}"
        )
    dtype = jnp.result_type(float)
    return _mesh_strain(
        jnp.asarray(V_ref, dtype=dtype), jnp.asarray(V_def, dtype=dtype), jnp.asarray(F_np)
    )


def mesh_strain_unchecked(V_ref, V_def, F) -> StrainField:
    """`mesh_strain` without the boundary checks: traceable, for use inside `jax.grad`/`jit`."""
    return _mesh_strain(V_ref, V_def, F)


@eqx.filter_jit
def _face_to_vertex(values, V, F):
    v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = 0.5 * jnp.linalg.norm(jnp.cross(v1 - v0, v2 - v0), axis=-1)
    w = area.reshape((-1,) + (1,) * (values.ndim - 1))
    num = jnp.zeros((V.shape[0],) + values.shape[1:], values.dtype)
    den = jnp.zeros((V.shape[0],) + (1,) * (values.ndim - 1), values.dtype)
    for k in range(3):
        num = num.at[F[:, k]].add(w * values)
        den = den.at[F[:, k]].add(w)
    return num / jnp.where(den > 0, den, 1.0)


def face_to_vertex(
    values: Float[Array, "nf ..."], V: Float[Array, "nv 3"], F: Int[Array, "nf 3"]
) -> Float[Array, "nv ..."]:
    """Area-weighted average of per-face values at the vertices.

    **Arguments:** `values` with leading dimension #F (e.g. `field.E1`, or
    `field.green` of shape (#F, 2, 2)); `V` #V by 3; `F` #F by 3.

    **Returns:** per-vertex values, leading dimension #V (vertices in no face get 0).
    Note that averaging axial direction vectors is not meaningful; average
    tensors (`green`) and re-derive directions instead.
    """
    V_np, F_np = check_mesh(V, F, "V", "F", allow_degenerate=True)
    values = jnp.asarray(values)
    if values.shape[:1] != (F_np.shape[0],):
        raise ValueError(
            f"values must have leading dimension #F = {F_np.shape[0]}, got shape {values.shape}"
        )
    return _face_to_vertex(values, jnp.asarray(V_np, values.dtype), jnp.asarray(F_np))
