"""A smooth surface on the sphere from samples: one bicubic spline per cube face.

The sphere is split by the cube map (`_cubed_sphere.FACE_FRAMES`). Face `c` carries samples on an
`m x m` grid that is uniform in its equiangular coordinates `xi, eta` (`p ~ e + tan(xi) e1 +
tan(eta) e2`) and extends `GHOST` grid steps beyond the face (into the neighbouring faces), so
that the spline is as accurate at the face's edges as inside; a point is evaluated on the face it
belongs to (largest `p . e`). Each patch is the tensor-product cubic spline of `GridSurface`
(`C^2`, through every sample, `O(h^4)` in position and `O(h^3)` in the Jacobian); across a face
edge two patches interpolate the same surface, so the jump there is of the order of the
interpolation error. The Jacobian is returned along the canonical tangent frame of the sphere.

This is the sphere's counterpart of `MeshSurface.to_grid_surface`: a relaxation on a piecewise-flat
mesh sees its Jacobian jump across edges as strain noise.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._util.arrays import device_array
from ._cubed_sphere import FACE_FRAMES, face_grid_points
from ._gridsurface import _cell, _prefilter, spline_batch
from ._sphere import tangent_frame
from ._surface import AbstractSurface

GHOST = 3  # grid steps of each patch beyond its cube face


def half_width(m: int) -> float:
    """Half the equiangular extent `L` of an `m`-sample patch: `L = pi/4 + GHOST * 2L / (m - 1)`."""
    return float(np.pi / 4 * (m - 1) / (m - 1 - 2 * GHOST))


def patch_points(m: int) -> np.ndarray:
    """Unit vectors (6, m, m, 3) of the sample grids of the 6 patches."""
    L = half_width(m)
    return face_grid_points(np.tan(np.linspace(-L, L, m)))


class SphereGridSurface(AbstractSurface):
    """A surface on the sphere interpolating samples `points` (6, m, m, 3) at `patch_points(m)`.

    **Arguments:** `points` the surface at `patch_points(m)` (m >= 2 GHOST + 4), finite.
    Use `SphereGridSurface.from_surface(surface, m)` to sample another surface on the sphere.
    """

    points: Float[Array, "6 m m 3"]
    periodic_s: bool = eqx.field(static=True)
    on_sphere: bool = eqx.field(static=True)

    def __init__(self, points):
        shape = tuple(jnp.shape(points))
        if len(shape) != 4 or shape[0] != 6 or shape[1] != shape[2] or shape[3] != 3 or shape[1] < 2 * GHOST + 4:
            raise ValueError(f"points must have shape (6, m, m, 3) with m >= {2 * GHOST + 4}, got {shape}")
        if not isinstance(points, jax.core.Tracer) and not np.all(np.isfinite(np.asarray(points))):
            raise ValueError("points contains NaN or inf")
        self.points = device_array(points, jnp.result_type(float))
        self.periodic_s = False
        self.on_sphere = True

    @classmethod
    def from_surface(cls, surface: AbstractSurface, m: int) -> SphereGridSurface:
        """Sample `surface` (on the sphere) at `patch_points(m)` and interpolate it."""
        if not isinstance(surface, AbstractSurface) or surface.domain != "sphere":
            raise ValueError("from_surface needs a surface on the sphere domain")
        P = device_array(patch_points(int(m)).reshape(6, m, m, 3), jnp.result_type(float))
        return cls(surface(P))  # (6, m, m, 3): no eager reshape (a program of its own per process)

    @property
    def m(self) -> int:
        return self.points.shape[1]

    def _point(self, st):
        return _evaluate(self.points, device_array(st)[None], "point")[0]

    def _jacobian(self, st):
        return _evaluate(self.points, device_array(st)[None], "jacobian")[0]

    def __call__(self, st):
        return _evaluate(self.points, device_array(st), "point")

    def jacobian(self, st):
        return _evaluate(self.points, device_array(st), "jacobian")

    def point_and_jacobian(self, st):
        return _evaluate(self.points, device_array(st), "both")


def _coefficients(points):
    m = points.shape[1]
    P = device_array(_prefilter(m, False), points.dtype)
    return jnp.einsum("ai,cijk,bj->cabk", P, points, P)


@functools.partial(jax.jit, static_argnames=("what",))
def _evaluate(points, p, what: str):
    m = points.shape[1]
    L = half_width(m)
    coef = _coefficients(points)
    flat = p.reshape(-1, 3)
    frames = device_array(FACE_FRAMES, points.dtype)
    T = tangent_frame(flat)

    def patch(x, Tx):
        face = jnp.argmax(frames[:, 0] @ x)
        e, e1, e2 = frames[face]
        pe = x @ e
        a, b = (x @ e1) / pe, (x @ e2) / pe
        u = (jnp.arctan(a) + L) / (2 * L)
        v = (jnp.arctan(b) + L) / (2 * L)
        i, fa, nu = _cell(u, m, False)
        j, fb, nv = _cell(v, m, False)
        # one index dtype (argmax gives int64 under jax_enable_x64, the cells int32)
        start = tuple(k.astype(jnp.int32) for k in (face, i, j, jnp.zeros_like(i)))
        block = jax.lax.dynamic_slice(coef, start, (1, 4, 4, 3))[0]

        def jacobian(fu, fv):
            # d(u, v)/dp along the tangent frame: du/dp = (e1 - a e) / (pe (1 + a^2) 2L)
            du = (e1 - a * e) / (pe * (1 + a * a) * 2 * L) @ Tx
            dv = (e2 - b * e) / (pe * (1 + b * b) * 2 * L) @ Tx
            return fu[:, None] * du[None, :] + fv[:, None] * dv[None, :]

        return block, fa, fb, nu, nv, jacobian

    return spline_batch(what, p.shape[:-1], patch, flat, T)
