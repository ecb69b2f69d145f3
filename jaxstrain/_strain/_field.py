"""The one result type of every strain evaluator."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from .._util.linalg import half_angle, safe_sqrt
from . import _directional
from ._directional import MIN_SINE, AxisStrain


class StrainField(eqx.Module):
    """Strain of the map reference -> deformed at a batch of points.

    Conventions (all evaluators, all leading batch shapes `...`):

    - `F` (..., 2, 2): deformation gradient. It maps a reference tangent vector,
      written in the orthonormal reference frame `(e1, e2)` (`e1` along `df/ds`,
      `e2 = n x e1`), to its deformed image written in the deformed frame.
    - `green` (..., 2, 2): Green–Lagrange strain `E = (F^T F - I) / 2` in the
      reference frame. Dimensionless.
    - `stretches` (..., 2): principal stretches `lambda1 >= lambda2 >= 0`
      (singular values of `F`; ratio of deformed to reference length).
    - `E1 >= E2` (...): principal Green strains `(lambda_i^2 - 1) / 2`.
      Positive is stretching, negative compression, zero for a rigid motion.
    - `dir1`, `dir2` (..., 3): unit principal directions in the reference tangent
      plane (right singular vectors, as 3D vectors); sign is arbitrary (axial).
      Where `E1 == E2` any direction is principal and `dir1 = e1` is returned.
    - `dir1_def`, `dir2_def` (..., 3): their unit images in the deformed tangent plane.
    - `energy` (...): strain energy `E1^2 + E2^2 = ||E||_F^2`.
    - `J` (...): area ratio `det F` (= `lambda1 * lambda2` for an
      orientation-preserving map; negative where the map folds).
    - `frame_ref`, `frame_def` (..., 3, 2): the two tangent frames used.

    Directional strains (`normal_strain`, `axis_components`) are methods.
    """

    F: Float[Array, "... 2 2"]
    green: Float[Array, "... 2 2"]
    stretches: Float[Array, "... 2"]
    E1: Float[Array, "..."]
    E2: Float[Array, "..."]
    dir1: Float[Array, "... 3"]
    dir2: Float[Array, "... 3"]
    dir1_def: Float[Array, "... 3"]
    dir2_def: Float[Array, "... 3"]
    energy: Float[Array, "..."]
    J: Float[Array, "..."]
    frame_ref: Float[Array, "... 3 2"]
    frame_def: Float[Array, "... 3 2"]

    @property
    def shape(self) -> tuple[int, ...]:
        """Batch shape of the field."""
        return self.E1.shape

    def __getitem__(self, index) -> StrainField:
        """Index the batch dimensions, e.g. `field[mask]` or `field[:, 0]`."""
        return StrainField(**{k: getattr(self, k)[index] for k in _FIELDS})

    def normal_strain(
        self,
        directions: Float[ArrayLike, "... 3"],
        kind: str = "green",
        *,
        min_sine: float = MIN_SINE,
    ) -> Float[Array, "..."]:
        """Normal strain along tangent directions at the reference points.

        Each 3D vector `a` is projected onto the reference tangent plane (`frame_ref`) and
        normalised to the unit tangent `a_t`; its sign and length do not matter.

        **Arguments:**

        - `directions` (..., 3): 3D vectors, broadcast against the field's batch shape (one
          vector `(3,)` for every point, or one per point).
        - `kind`: which measure of the length change of a short segment along `a_t`, from its
          reference length `L_0` to its deformed length `L`:
            - `"green"` (default): the Green normal strain `E_aa = a_t^T E a_t =
              (L^2 - L_0^2) / (2 L_0^2)`; `E_aa = E1` along `dir1`, `E2` along `dir2`;
            - `"stretch"`: the stretch `L / L_0 = sqrt(1 + 2 E_aa)`;
            - `"engineering"`: the engineering strain `L / L_0 - 1 = sqrt(1 + 2 E_aa) - 1`.
              Clinical strain (e.g. global longitudinal strain, GLS, in percent) is this one.
        - `min_sine`: where `a` is within this sine of the reference normal (its tangent
          projection shorter than `min_sine |a|`; default 1e-3), the result is NaN.

        **Returns:** (broadcast batch shape): the strain, dimensionless (the stretch is a ratio).

        Works eagerly and under `jax.jit`, `jax.vmap` and `jax.grad`.
        """
        return _directional.normal_strain(self, directions, kind, min_sine)

    def axis_components(
        self,
        axis: Float[ArrayLike, "... 3"],
        *,
        min_sine: float = MIN_SINE,
    ) -> AxisStrain:
        """Longitudinal, circumferential and shear Green strain relative to an axis.

        `l` is the axis `u` projected onto the reference tangent plane and normalised (e.g. `u`
        from the apex to the base of a ventricle: `l` points towards the base); `c = n x l`,
        with `n = e1 x e2` the reference normal of the frame (the outward normal of a mesh
        whose faces are counter-clockwise seen from outside).

        **Arguments:**

        - `axis` (..., 3): the axis `u` as a 3D vector (any length), broadcast against the
          field's batch shape.
        - `min_sine`: where `u` is within this sine of the normal (default 1e-3: the surface is
          normal to the axis, e.g. at the apex), every component is NaN.

        **Returns:** an `AxisStrain` with `E_ll`, `E_cc`, `E_lc` (Green strains,
        dimensionless), the directions `l`, `c`, and the engineering strains
        `engineering_ll`, `engineering_cc` (`sqrt(1 + 2 E) - 1`).

        Works eagerly and under `jax.jit`, `jax.vmap` and `jax.grad`.
        """
        return _directional.axis_components(self, axis, min_sine)

    def as_dict(self) -> dict[str, Array]:
        """All fields by name (handy for writing files)."""
        return {k: getattr(self, k) for k in _FIELDS}


_FIELDS = (
    "F",
    "green",
    "stretches",
    "E1",
    "E2",
    "dir1",
    "dir2",
    "dir1_def",
    "dir2_def",
    "energy",
    "J",
    "frame_ref",
    "frame_def",
)


def strain_from_F(
    F: Float[ArrayLike, "... 2 2"],
    frame_ref: Float[ArrayLike, "... 3 2"],
    frame_def: Float[ArrayLike, "... 3 2"],
) -> StrainField:
    """Build a `StrainField` from deformation gradients in the given frames.

    **Arguments:**

    - `F` (..., 2, 2): deformation gradient from the reference frame to the
      deformed frame (`F x` is the deformed image of the reference tangent
      vector `frame_ref @ x`, written in `frame_def`).
    - `frame_ref`, `frame_def` (..., 3, 2): orthonormal tangent frames (columns
      `e1`, `e2`) at the reference and deformed points.

    **Returns:** the `StrainField` (see its conventions: Green–Lagrange strain,
    `E1 >= E2`, dimensionless; directions as unit 3D vectors).

    Closed form throughout, written component by component (elementwise ops
    only, which XLA fuses; batched 2x2 matmuls/einsums are several times
    slower on CPU): finite values and gradients at the identity and at
    isotropic strain (repeated principal values).
    """
    f00, f01, f10, f11 = F[..., 0, 0], F[..., 0, 1], F[..., 1, 0], F[..., 1, 1]
    g00 = 0.5 * (f00 * f00 + f10 * f10 - 1.0)
    g01 = 0.5 * (f00 * f01 + f10 * f11)
    g11 = 0.5 * (f01 * f01 + f11 * f11 - 1.0)
    mean = 0.5 * (g00 + g11)
    half = 0.5 * (g00 - g11)
    r = safe_sqrt(half * half + g01 * g01)
    E1, E2 = mean + r, mean - r
    c, s = half_angle(g01, half)  # (cos, sin) of the angle of dir1 from e1

    # 3-vectors as broadcasts of (..., 3) columns, not stacks of components: on XLA CPU an
    # interleaving stack is a slow loop of its own (measured: 50 -> 30-40 ms at 10^6 points)
    e1, e2 = frame_ref[..., :, 0], frame_ref[..., :, 1]
    f1, f2 = frame_def[..., :, 0], frame_def[..., :, 1]

    def image(x, y):  # the unit vector along frame_def @ (x, y): |frame_def @ v| = |v|
        n = safe_sqrt(x * x + y * y)
        n = jnp.where(n > 0, n, 1.0)
        return f1 * (x / n)[..., None] + f2 * (y / n)[..., None]

    c3, s3 = c[..., None], s[..., None]
    return StrainField(
        F=F,
        green=jnp.stack([g00, g01, g01, g11], axis=-1).reshape(F.shape),
        stretches=jnp.stack([safe_sqrt(1.0 + 2.0 * E1), safe_sqrt(1.0 + 2.0 * E2)], axis=-1),
        E1=E1,
        E2=E2,
        dir1=e1 * c3 + e2 * s3,
        dir2=e2 * c3 - e1 * s3,
        dir1_def=image(f00 * c + f01 * s, f10 * c + f11 * s),
        dir2_def=image(f01 * c - f00 * s, f11 * c - f10 * s),
        energy=g00 * g00 + 2.0 * g01 * g01 + g11 * g11,
        J=f00 * f11 - f01 * f10,
        frame_ref=frame_ref,
        frame_def=frame_def,
    )
