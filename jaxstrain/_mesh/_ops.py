"""Per-face values to vertices."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from .._util.arrays import device_array
from ._checks import check_mesh, check_mesh_shapes, raise_or_error_if

MESSAGES = ("V has NaN or inf coordinates", "F has vertex indices out of range [0, #V - 1]")


@jax.jit
def _face_to_vertex(values, V, F):
    v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    area = 0.5 * jnp.linalg.norm(jnp.cross(v1 - v0, v2 - v0), axis=-1)
    w = area.reshape((-1,) + (1,) * (values.ndim - 1))
    num = jnp.zeros((V.shape[0],) + values.shape[1:], values.dtype)
    den = jnp.zeros((V.shape[0],) + (1,) * (values.ndim - 1), values.dtype)
    for k in range(3):
        num = num.at[F[:, k]].add(w * values)
        den = den.at[F[:, k]].add(w)
    flags = jnp.stack([~jnp.all(jnp.isfinite(V)), jnp.any((F < 0) | (F >= V.shape[0]))])
    return num / jnp.where(den > 0, den, 1.0), flags


def face_to_vertex(
    values: Float[ArrayLike, "nf ..."], V: Float[ArrayLike, "nv 3"], F: Int[ArrayLike, "nf 3"]
) -> Float[Array, "nv ..."]:
    """Area-weighted average of per-face values at the vertices.

    **Arguments:** `values` with leading dimension #F (e.g. `field.E1`, or
    `field.green` of shape (#F, 2, 2)); `V` #V by 3; `F` #F by 3.

    **Returns:** per-vertex values, leading dimension #V (vertices in no face get 0).
    Note that averaging axial direction vectors is not meaningful; average
    tensors (`green`) and re-derive directions instead.

    **Checks:** shapes and dtypes always (`ValueError`); finite `V` and face
    indices in `[0, #V)` in the same compiled program as the average (zero-area
    faces are allowed: they get no weight). A failure raises a `ValueError` on
    concrete inputs, an `equinox.error_if` under `jax.jit`/`jax.grad`/`jax.vmap`.
    Works under all three (differentiable with respect to `values` and `V`).
    """
    V, F = check_mesh_shapes(V, F, "V", "F")
    values = device_array(values)
    if values.shape[:1] != (F.shape[0],):
        raise ValueError(
            f"values must have leading dimension #F = {F.shape[0]}, got shape {values.shape}"
        )
    if not jnp.issubdtype(values.dtype, jnp.inexact):
        values = values.astype(jnp.result_type(float))
    Vj, Fj = device_array(V, values.dtype), device_array(F)
    out, flags = _face_to_vertex(values, Vj, Fj)
    return raise_or_error_if(
        out, flags, MESSAGES, lambda: check_mesh(np.asarray(Vj), np.asarray(Fj), "V", "F", allow_degenerate=True)
    )
