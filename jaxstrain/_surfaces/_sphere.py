"""The unit sphere as a parameter domain: tangent frames, the chart around a point, input checks.

A surface on the sphere maps unit 3-vectors `p` to points in R^3. Its Jacobian (3, 2) is taken in
the **canonical tangent frame** `T(p)` (`tangent_frame`): `J(p) = d f(normalize(p + T(p) y)) / dy`
at `y = 0`, so the strain evaluators see two parameters per point as on the square. `T(p)` is the
cube-map frame of the cubed-sphere grid (`_cubed_sphere.FACE_FRAMES`): on the cube face holding
`p` (largest `p . e`), `t1` is the face's first axis `e1` projected onto the tangent plane and
`t2 = p x t1` (right-handed with the outward normal). It is smooth inside each of the 6 faces and
jumps across their edges (no continuous tangent frame exists on the sphere); both surfaces of a
strain evaluation use the same `T(p)`, so strain does not depend on it, only the frame in which
`F` is written does. At the points of a cubed-sphere grid it is the grid's own frame.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._util.arrays import device_array
from .._util.linalg import normalize
from ._cubed_sphere import FACE_FRAMES

UNIT_TOL = 1e-4  # parameter points on the sphere must have |p| = 1 within this
DOMAINS = ("square", "strip", "sphere")
def tangent_frame(p):
    """Canonical orthonormal tangent frames `T(p)` (..., 3, 2) of the unit sphere at `p` (..., 3).

    Columns `t1` (the cube face's `e1` projected onto the tangent plane) and `t2 = p x t1`; see
    the module docstring. `p` need not be exactly unit (its direction is used).
    """
    p = device_array(p)
    frames = device_array(FACE_FRAMES, p.dtype)
    u = normalize(p)
    face = jnp.argmax(u @ frames[:, 0].T, axis=-1)
    e1 = frames[face, 1]
    t1 = normalize(e1 - jnp.sum(e1 * u, axis=-1, keepdims=True) * u)
    t2 = jnp.cross(u, t1)
    return jnp.stack([t1, t2], axis=-1)


def chart(p, y):
    """The point `normalize(p + T(p) y)` (..., 3) of the chart around `p` (..., 3) at `y` (..., 2)."""
    T = tangent_frame(p)
    return normalize(p + jnp.einsum("...ij,...j->...i", T, y))


def offsets_on_sphere(p, delta):
    """Parameter points `normalize(p + T(p) delta_k)` (..., K, 3) for chart offsets `delta` (..., K, 2)."""
    T = tangent_frame(p)
    q = p[..., None, :] + jnp.einsum("...ij,...kj->...ki", T, delta)
    return normalize(q)


def jacobian_in_frame(J, p, W):
    """A surface Jacobian `J` (..., 3, 2) in the canonical frame at `p`, re-expressed for the tangent
    vectors `W` (..., 3, 2) at `p`: `J T(p)^T W` (the derivative along the columns of `W`)."""
    T = tangent_frame(p)
    return J @ (jnp.swapaxes(T, -1, -2) @ W)


def sphere_jacobian(fn, p):
    """`d fn(normalize(p + T(p) y)) / dy` at `y = 0` (3, 2) for one point `p` (3,) (forward mode)."""
    T = tangent_frame(p)

    def along(y):
        return fn(normalize(p + T @ y))

    return jax.jacfwd(along)(jnp.zeros(2, p.dtype))


def check_sphere_points(p, name: str = "st"):
    """Validate parameter points on the sphere at the API boundary (concrete arrays only).

    Raises `ValueError` naming `name` when the last axis is not 3, values are not finite, or a
    point is not a unit vector (|p| - 1 beyond `UNIT_TOL`). Traced points pass unchanged.
    """
    if isinstance(p, jax.core.Tracer):
        return p
    arr = np.asarray(p)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise ValueError(
            f"{name} must have shape (..., 3) on the sphere domain (unit 3-vectors), got {arr.shape}"
        )
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
    if arr.size and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    if arr.size:
        dev = np.abs(np.linalg.norm(arr.reshape(-1, 3).astype(np.float64), axis=1) - 1.0)
        if dev.max() > UNIT_TOL:
            k = int(np.argmax(dev))
            raise ValueError(
                f"{name} must hold unit 3-vectors on the sphere domain: |p| - 1 is {dev[k]:.3g} at "
                f"point {k} (normalise them, e.g. p / |p|)"
            )
    return p


def rotated_points(R, p):
    """`p @ R.T` for rotations (or reflections) `R` (3, 3) of points `p` (..., 3)."""
    return jnp.einsum("ij,...j->...i", device_array(R, p.dtype), p)
