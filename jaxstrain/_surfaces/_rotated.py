"""A surface on the sphere seen through a rotation (or reflection) of its parameter domain."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._util.arrays import device_array
from ._sphere import jacobian_in_frame, rotated_points, tangent_frame
from ._surface import AbstractSurface


class RotatedSphereSurface(AbstractSurface):
    """`p -> base(R p)`: `base` (on the sphere) with its parameter domain turned by `R`.

    `R` (3, 3) is orthogonal (a rotation, or a reflection with `det R = -1`); an array field, so
    a jitted evaluation does not recompile when it changes. Two independently parameterised
    closed meshes of one object agree on the sphere only up to such an `R` (issue 17, item 3):
    `RotatedSphereSurface(dfm, R)` is the deformed surface with the alignment applied, so the
    identity on the sphere is the aligned start of the relaxation.
    """

    base: AbstractSurface
    matrix: Float[Array, "3 3"]
    periodic_s: bool = eqx.field(static=True)
    on_sphere: bool = eqx.field(static=True)

    def __init__(self, base: AbstractSurface, matrix):
        if not isinstance(base, AbstractSurface) or base.domain != "sphere":
            raise ValueError("RotatedSphereSurface needs a surface on the sphere domain")
        R = device_array(matrix, jnp.result_type(float))
        if R.shape != (3, 3):
            raise ValueError(f"matrix must have shape (3, 3), got {R.shape}")
        self.base = base
        self.matrix = R
        self.periodic_s = False
        self.on_sphere = True

    def _point(self, st):
        return self.base._point(self.matrix @ st)

    def _jacobian(self, st):
        q = self.matrix @ st
        return jacobian_in_frame(self.base._jacobian(q), q, self.matrix @ tangent_frame(st))

    def __call__(self, st):
        return self.base(rotated_points(self.matrix, device_array(st)))

    def jacobian(self, st):
        st = device_array(st)
        q = rotated_points(self.matrix, st)
        return jacobian_in_frame(self.base.jacobian(q), q, self.matrix @ tangent_frame(st))

    def point_and_jacobian(self, st):
        st = device_array(st)
        q = rotated_points(self.matrix, st)
        P, J = self.base.point_and_jacobian(q)
        return P, jacobian_in_frame(J, q, self.matrix @ tangent_frame(st))
