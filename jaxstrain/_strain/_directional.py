"""Directional strain of a `StrainField`: normal strain along tangent directions, and the
longitudinal / circumferential / shear components relative to an axis."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._util.linalg import safe_sqrt

# A direction closer than this sine to the surface normal has no tangent projection to speak of
# (its projection is below 1e-3 of its length, 0.057 degrees): NaN there.
MIN_SINE = 1e-3

KINDS = ("green", "stretch", "engineering")


class AxisStrain(eqx.Module):
    """Green strain components relative to an axis `u` (`StrainField.axis_components`).

    At each reference point with unit normal `n` (the frame's `n = e1 x e2`):

    - `l` (..., 3): the longitudinal direction, `u` projected onto the reference tangent plane
      and normalised; `c` (..., 3): the circumferential direction `n x l`. Both are unit 3D
      vectors in the reference tangent plane; `(l, c, n)` is right-handed.
    - `E_ll = l^T E l`, `E_cc = c^T E c` (...): Green normal strains along `l` and `c`
      (`(L^2 - L_0^2) / (2 L_0^2)` of a short segment along them), dimensionless.
    - `E_lc = l^T E c` (...): the Green shear between them (half the change of the right angle
      between `l` and `c`, to first order).

    Where the surface is normal to `u` (the projection of `u` is below `min_sine` of its length,
    e.g. at the apex of a ventricle and its long axis), `l` is undefined and every field is NaN.

    Flipping `u` flips `l` and `c` and leaves `E_ll`, `E_cc`, `E_lc` unchanged. The invariants
    hold: `E_ll + E_cc = E1 + E2` and `E_ll E_cc - E_lc^2 = E1 E2`.
    """

    E_ll: Float[Array, "..."]
    E_cc: Float[Array, "..."]
    E_lc: Float[Array, "..."]
    l: Float[Array, "... 3"]  # noqa: E741 (the longitudinal direction, public)
    c: Float[Array, "... 3"]

    @property
    def shape(self) -> tuple[int, ...]:
        """Batch shape of the components."""
        return self.E_ll.shape

    @property
    def engineering_ll(self) -> Float[Array, "..."]:
        """Engineering longitudinal strain `L / L_0 - 1 = sqrt(1 + 2 E_ll) - 1` (clinical GLS)."""
        return engineering(self.E_ll)

    @property
    def engineering_cc(self) -> Float[Array, "..."]:
        """Engineering circumferential strain `sqrt(1 + 2 E_cc) - 1`."""
        return engineering(self.E_cc)


def engineering(E):
    """`sqrt(1 + 2 E) - 1`, written `2 E / (sqrt(1 + 2 E) + 1)`: no cancellation at small `E`."""
    return 2.0 * E / (safe_sqrt(1.0 + 2.0 * E) + 1.0)


def tangent_coordinates(frame_ref, a, min_sine):
    """The unit tangent direction along the projection of `a` (..., 3) onto the frame's plane,
    as coordinates `(x0, x1)` in `frame_ref` (..., 3, 2), and where it is defined."""
    a = jnp.asarray(a, dtype=frame_ref.dtype)
    if a.shape[-1:] != (3,):
        raise ValueError(f"directions must be 3D vectors (..., 3), got shape {a.shape}")
    x = jnp.sum(frame_ref * a[..., :, None], axis=-2)  # (..., 2): e1 . a, e2 . a
    x0, x1 = x[..., 0], x[..., 1]
    n2 = x0 * x0 + x1 * x1
    ok = n2 > (min_sine * min_sine) * jnp.sum(a * a, axis=-1)  # false for a zero vector
    inv = 1.0 / safe_sqrt(jnp.where(ok, n2, 1.0))
    return x0 * inv, x1 * inv, ok


def quadratic(green, x, y):
    """`x^T E y` for 2-vectors given as coordinate pairs (E symmetric, (..., 2, 2))."""
    E00, E01, E11 = green[..., 0, 0], green[..., 0, 1], green[..., 1, 1]
    return E00 * x[0] * y[0] + E01 * (x[0] * y[1] + x[1] * y[0]) + E11 * x[1] * y[1]


def to_3d(frame_ref, x, ok):
    """The 3D vector `frame_ref @ x`, NaN where not `ok`."""
    v = frame_ref[..., :, 0] * x[0][..., None] + frame_ref[..., :, 1] * x[1][..., None]
    return jnp.where(ok[..., None], v, jnp.nan)


def normal_strain(field, directions, kind, min_sine):
    """`StrainField.normal_strain` (see there)."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    x0, x1, ok = tangent_coordinates(field.frame_ref, directions, min_sine)
    E = quadratic(field.green, (x0, x1), (x0, x1))
    if kind == "stretch":
        E = safe_sqrt(1.0 + 2.0 * E)
    elif kind == "engineering":
        E = engineering(E)
    return jnp.where(ok, E, jnp.nan)


def axis_components(field, axis, min_sine) -> AxisStrain:
    """`StrainField.axis_components` (see there)."""
    l0, l1, ok = tangent_coordinates(field.frame_ref, axis, min_sine)
    # n x e1 = e2 and n x e2 = -e1: c = n x l has coordinates (-l1, l0)
    lv, cv = (l0, l1), (-l1, l0)
    nan = lambda v: jnp.where(ok, v, jnp.nan)  # noqa: E731
    return AxisStrain(
        E_ll=nan(quadratic(field.green, lv, lv)),
        E_cc=nan(quadratic(field.green, cv, cv)),
        E_lc=nan(quadratic(field.green, lv, cv)),
        l=to_3d(field.frame_ref, lv, ok),
        c=to_3d(field.frame_ref, cv, ok),
    )
