"""Strain at parameter points between two surfaces: three evaluators, one result type."""

from __future__ import annotations

from typing import Literal

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._field import StrainField, strain_from_F
from ._linalg import inv2, lstsq_map2, safe_sqrt
from ._paper import paper_F
from ._surface import AbstractSurface, check_st, frame_from_jacobian

Method = Literal["analytic", "neighbors", "paper"]
METHODS = ("analytic", "neighbors", "paper")


def analytic_F(Jf, Jg):
    """Exact deformation gradient from the two Jacobians (..., 3, 2).

    `F = (B~^T Jg) (B^T Jf)^{-1}` with `B`, `B~` the orthonormal tangent frames;
    equivalently the principal stretches squared are the eigenvalues of
    `G^{-1} G~` with `G = Jf^T Jf`, `G~ = Jg^T Jg` (first fundamental forms).
    """
    B, Bt = frame_from_jacobian(Jf), frame_from_jacobian(Jg)
    A = jnp.swapaxes(B, -1, -2) @ Jf
    At = jnp.swapaxes(Bt, -1, -2) @ Jg
    return At @ inv2(A), B, Bt


def circle_offsets(Jf, B, radius, samples: int):
    """Parameter offsets (..., K, 2) whose images lie on a tangent circle of `radius` (3D units).

    Solves `B^T Jf delta_k = radius (cos a_k, sin a_k)` for `K = samples`
    equally spaced angles (first order in `radius`; symmetric, so the
    second-order error of a least-squares fit cancels).
    """
    ang = jnp.arange(samples, dtype=Jf.dtype) * (2 * jnp.pi / samples)
    circle = jnp.stack([jnp.cos(ang), jnp.sin(ang)], axis=-1)  # K, 2
    A_inv = inv2(jnp.swapaxes(B, -1, -2) @ Jf)  # ..., 2, 2
    r = jnp.asarray(radius, Jf.dtype)[..., None, None]
    return r * jnp.einsum("...ij,kj->...ki", A_inv, circle)


def default_radius(Jf):
    """1% of the local length scale `sqrt(|f_s x f_t|)` (the patch size for a unit domain)."""
    area = jnp.linalg.norm(jnp.cross(Jf[..., 0], Jf[..., 1]), axis=-1)
    return 0.01 * safe_sqrt(area)


def _sample(reference, deformed, st, radius, samples):
    p, Jf = reference.point_and_jacobian(st)
    pt, Jg = deformed.point_and_jacobian(st)
    B, Bt = frame_from_jacobian(Jf), frame_from_jacobian(Jg)
    r = default_radius(Jf) if radius is None else jnp.broadcast_to(radius, p.shape[:-1])
    st_k = st[..., None, :] + circle_offsets(Jf, B, r, samples)
    q = reference(reference.wrap(st_k))
    qt = deformed(deformed.wrap(st_k))
    return p, q, pt, qt, B, Bt


@eqx.filter_jit
def _strain(reference, deformed, st, method: str, radius, samples: int) -> StrainField:
    st = jnp.asarray(st, dtype=jnp.result_type(float))
    if method == "analytic":
        Jf = reference.jacobian(st)
        Jg = deformed.jacobian(st)
        F, B, Bt = analytic_F(Jf, Jg)
        return strain_from_F(F, B, Bt)
    p, q, pt, qt, B, Bt = _sample(reference, deformed, st, radius, samples)
    if method == "neighbors":
        X = jnp.einsum("...ji,...kj->...ki", B, q - p[..., None, :])
        Y = jnp.einsum("...ji,...kj->...ki", Bt, qt - pt[..., None, :])
        F = lstsq_map2(X, Y)
    else:
        F = paper_F(q - p[..., None, :], qt - pt[..., None, :], B, Bt)
    return strain_from_F(F, B, Bt)


def strain(
    reference: AbstractSurface,
    deformed: AbstractSurface,
    st: Float[Array, "... 2"],
    method: Method = "analytic",
    radius: float | None = None,
    samples: int = 8,
) -> StrainField:
    """Strain of the map from `reference` to `deformed` at parameter points `st`.

    The correspondence is the identity in parameter space: the point
    `reference(st)` maps to `deformed(st)` (reparameterise `deformed` to use
    another map). The deformation gradient goes **from the reference to the
    deformed surface**; principal strains are Green–Lagrange, `E1 >= E2`,
    dimensionless, positive in stretch.

    **Arguments:**

    - `reference`, `deformed`: surfaces (`ParametricSurface` or `MeshSurface`)
      on the same parameter domain (both periodic in `s`, or neither).
    - `st`: parameter points (..., 2) in `[0,1]^2`; any leading batch shape.
    - `method`:
        - `"analytic"`: exact, from the Jacobians (first fundamental forms);
        - `"neighbors"`: least-squares `F` from `samples` points on a tangent
          circle of `radius` around each point, mapped through the
          parameterisation; error `O(radius^2)`;
        - `"paper"`: the paper's iterated Kabsch alignment and symmetric fit
          (Eq. 6–9) on the same samples; error `O(radius^2)`.
    - `radius`: circle radius in the surface's 3D units (`neighbors`, `paper`);
      default 1% of the local length scale `sqrt(|f_s x f_t|)`.
    - `samples`: points on the circle (even, >= 4).

    **Returns:** a `StrainField` of batch shape `st.shape[:-1]`.
    """
    if not isinstance(reference, AbstractSurface):
        raise ValueError(
            f"reference must be a ParametricSurface or MeshSurface, got {type(reference).__name__}"
        )
    if not isinstance(deformed, AbstractSurface):
        raise ValueError(
            f"deformed must be a ParametricSurface or MeshSurface, got {type(deformed).__name__}"
        )
    if reference.periodic_s != deformed.periodic_s:
        raise ValueError(
            "reference and deformed must share the parameter domain: periodic_s is "
            f"{reference.periodic_s} for reference and {deformed.periodic_s} for deformed"
        )
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if radius is not None:
        r = jnp.asarray(radius)
        if not bool(jnp.all(jnp.isfinite(r))) or bool(jnp.any(r <= 0)):
            raise ValueError(f"radius must be positive and finite, got {radius}")
    if not isinstance(samples, int) or samples < 4 or samples % 2:
        raise ValueError(f"samples must be an even integer >= 4, got {samples!r}")
    check_st(st, "st", periodic_s=reference.periodic_s)
    return _strain(reference, deformed, st, method, radius, samples)
