"""Per-face values to vertices."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int

from ._checks import check_mesh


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
    values: Float[ArrayLike, "nf ..."], V: Float[ArrayLike, "nv 3"], F: Int[ArrayLike, "nf 3"]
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
