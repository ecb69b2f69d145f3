"""The one result type of every strain evaluator."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._linalg import det2, normalize, perp2, safe_sqrt, sym_eig2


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
    F: Float[Array, "... 2 2"],
    frame_ref: Float[Array, "... 3 2"],
    frame_def: Float[Array, "... 3 2"],
) -> StrainField:
    """Build a `StrainField` from deformation gradients in the given frames.

    Closed form throughout: finite values and gradients at the identity and at
    isotropic strain (repeated principal values).
    """
    C = jnp.swapaxes(F, -1, -2) @ F
    eye = jnp.eye(2, dtype=F.dtype)
    green = 0.5 * (C - eye)
    E1, E2, a1 = sym_eig2(green)
    a2 = perp2(a1)
    stretches = jnp.stack([safe_sqrt(1.0 + 2.0 * E1), safe_sqrt(1.0 + 2.0 * E2)], axis=-1)
    dir1 = jnp.einsum("...ij,...j->...i", frame_ref, a1)
    dir2 = jnp.einsum("...ij,...j->...i", frame_ref, a2)
    dir1_def = normalize(jnp.einsum("...ij,...jk,...k->...i", frame_def, F, a1))
    dir2_def = normalize(jnp.einsum("...ij,...jk,...k->...i", frame_def, F, a2))
    energy = jnp.sum(green * green, axis=(-2, -1))
    return StrainField(
        F=F,
        green=green,
        stretches=stretches,
        E1=E1,
        E2=E2,
        dir1=dir1,
        dir2=dir2,
        dir1_def=dir1_def,
        dir2_def=dir2_def,
        energy=energy,
        J=det2(F),
        frame_ref=frame_ref,
        frame_def=frame_def,
    )
