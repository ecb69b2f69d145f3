"""Strain at parameter points between two surfaces: three evaluators, one result type."""

from __future__ import annotations

from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

from .._mesh._align import align_pair
from .._surfaces._surface import AbstractSurface, check_regular, check_st
from .._util.arrays import device_array
from .._util.chunks import map_chunked, split_over_threads
from .._util.linalg import safe_sqrt
from ._checks import _check_broadcast, _check_pair, _check_radius, _check_samples
from ._field import StrainField, strain_from_F
from ._paper import _cross, _dot, paper_F
from ._paper_kernel import aliased_device_array, host_paper_F
from ._paper_kernel import available as _kernel_available

Method = Literal["analytic", "neighbors", "paper"]
METHODS = ("analytic", "neighbors", "paper")


def _frame_parts(J):
    """Component-wise tangent frame of a Jacobian (..., 3, 2) and `B^T J` (upper triangular):
    `(e1, e2, x00, x01, x11)`, `e1 = f_s/|f_s|`, `e2 = n x e1`, `B^T J = [[x00, x01], [0, x11]]`."""
    fs = tuple(J[..., i, 0] for i in range(3))
    ft = tuple(J[..., i, 1] for i in range(3))
    x00 = safe_sqrt(_dot(fs, fs))
    e1 = tuple(c / jnp.where(x00 > 0, x00, 1.0) for c in fs)
    nv = _cross(fs, ft)
    nn = safe_sqrt(_dot(nv, nv))
    n = tuple(c / jnp.where(nn > 0, nn, 1.0) for c in nv)
    e2 = _cross(n, e1)
    return e1, e2, x00, _dot(e1, ft), _dot(e2, ft)


def _stack_frame(e1, e2):
    return jnp.stack([jnp.stack(e1, -1), jnp.stack(e2, -1)], -1)


def _nonzero(x):
    return jnp.where(x != 0, x, 1.0)


def analytic_F(Jf, Jg):
    """Exact deformation gradient from the two Jacobians (..., 3, 2).

    `F = (B~^T Jg) (B^T Jf)^{-1}` with `B`, `B~` the orthonormal tangent frames
    (`e1` along `df/ds`, `e2 = n x e1`); equivalently the principal stretches
    squared are the eigenvalues of `G^{-1} G~` with `G = Jf^T Jf`,
    `G~ = Jg^T Jg` (first fundamental forms). Both `B^T J` are upper
    triangular, so `F` is too.

    **Returns:** `(F, B, Bt)`: (..., 2, 2) reference -> deformed, and the frames (..., 3, 2).
    """
    e1, e2, x00, x01, x11 = _frame_parts(Jf)
    f1, f2, y00, y01, y11 = _frame_parts(Jg)
    F00 = y00 / _nonzero(x00)
    F01 = (y01 - F00 * x01) / _nonzero(x11)
    F11 = y11 / _nonzero(x11)
    F = jnp.stack([jnp.stack([F00, F01], -1), jnp.stack([jnp.zeros_like(F00), F11], -1)], -2)
    return F, _stack_frame(e1, e2), _stack_frame(f1, f2)


def _circle(samples, dtype):
    ang = np.arange(samples) * (2 * np.pi / samples)
    return np.cos(ang).astype(dtype), np.sin(ang).astype(dtype)


def default_radius(Jf):
    """1% of the local length scale `sqrt(|f_s x f_t|)` (the patch size for a unit domain)."""
    area = jnp.linalg.norm(jnp.cross(Jf[..., 0], Jf[..., 1]), axis=-1)
    return 0.01 * safe_sqrt(area)


def _sample(reference, deformed, st, radius, samples):
    p, Jf = reference.point_and_jacobian(st)
    pt, Jg = deformed.point_and_jacobian(st)
    e1, e2, x00, x01, x11 = _frame_parts(Jf)
    f1, f2, *_ = _frame_parts(Jg)
    r = default_radius(Jf) if radius is None else jnp.broadcast_to(radius, p.shape[:-1])
    cos, sin = _circle(samples, Jf.dtype)
    dt = r[..., None] * sin / _nonzero(x11)[..., None]
    ds = (r[..., None] * cos - x01[..., None] * dt) / _nonzero(x00)[..., None]
    st_k = reference.chart_points(st, jnp.stack([ds, dt], axis=-1))
    q = reference(st_k)
    qt = deformed(st_k)
    return p, q, pt, qt, _stack_frame(e1, e2), _stack_frame(f1, f2)


_sample_jit = eqx.filter_jit(_sample)


def neighbors_F(a, b, B, Bt):
    """Least-squares `F = argmin sum_k |F x_k - y_k|^2`, `x_k = B^T a_k`, `y_k = Bt^T b_k`.

    **Arguments:** reference edges `a` (..., K, 3), deformed edges `b` (..., K, 3),
    frames `B`, `Bt` (..., 3, 2). **Returns:** `F` (..., 2, 2), reference -> deformed.
    Component-wise (elementwise ops only).
    """
    e = [tuple(B[..., i, j] for i in range(3)) for j in range(2)]
    f = [tuple(Bt[..., i, j] for i in range(3)) for j in range(2)]
    K = a.shape[-2]
    X = [[_dot(e[j], tuple(a[..., k, i] for i in range(3))) for j in range(2)] for k in range(K)]
    Y = [[_dot(f[j], tuple(b[..., k, i] for i in range(3))) for j in range(2)] for k in range(K)]
    xx = [[sum(x[i] * x[j] for x in X) for j in range(2)] for i in range(2)]
    yx = [[sum(y[i] * x[j] for x, y in zip(X, Y, strict=True)) for j in range(2)] for i in range(2)]
    det = _nonzero(xx[0][0] * xx[1][1] - xx[0][1] * xx[1][0])
    inv = [[xx[1][1] / det, -xx[0][1] / det], [-xx[1][0] / det, xx[0][0] / det]]
    rows = [jnp.stack([yx[i][0] * inv[0][j] + yx[i][1] * inv[1][j] for j in range(2)], -1) for i in range(2)]
    return jnp.stack(rows, -2)


def _F_from_points(p, q, pt, qt, B, Bt, method):
    a, b = q - p[..., None, :], qt - pt[..., None, :]
    if method == "neighbors":
        return neighbors_F(a, b, B, Bt)
    return paper_F(a, b, B, Bt)


def _over_flat_batch(run, fn, batch, *arrays):
    """`run(fn, *flat)` with the leading `batch` shape of `arrays` flattened to one axis, and
    that shape restored on the result; `run` is `map_chunked` or `split_over_threads`."""
    flat = [x.reshape((-1,) + x.shape[len(batch):]) for x in arrays]
    return jax.tree.map(lambda y: y.reshape(batch + y.shape[1:]), run(fn, *flat))


def _field_from_points(p, q, pt, qt, B, Bt, method):
    """The JAX evaluators' field from sample points; the paper evaluator's formulation, hundreds
    of XLA loops a batch, runs in cache-sized chunks (`map_chunked`)."""

    def fn(p, q, pt, qt, B, Bt):
        return strain_from_F(_F_from_points(p, q, pt, qt, B, Bt, method), B, Bt)

    if method != "paper":  # compute bound: in chunks it loses XLA's threads (2x slower at 1e6)
        return fn(p, q, pt, qt, B, Bt)
    return _over_flat_batch(map_chunked, fn, p.shape[:-1], p, q, pt, qt, B, Bt)


_strain_from_points = eqx.filter_jit(_field_from_points)


@eqx.filter_jit
def _strain(reference, deformed, st, method: str, radius, samples: int) -> StrainField:
    """One program: the evaluator at `st` in its JAX formulation (what runs under a trace)."""
    st = device_array(st, dtype=jnp.result_type(float))
    if method == "analytic":
        F, B, Bt = analytic_F(reference.jacobian(st), deformed.jacobian(st))
        return strain_from_F(F, B, Bt)
    return _field_from_points(*_sample(reference, deformed, st, radius, samples), method)


def strain(
    reference: AbstractSurface,
    deformed: AbstractSurface,
    st: Float[ArrayLike, "... d"],
    method: Method = "analytic",
    radius: float | Float[ArrayLike, "..."] | None = None,
    samples: int = 8,
    align: str | None = "auto",
) -> StrainField:
    """Strain of the map from `reference` to `deformed` at parameter points `st`.

    The correspondence is the identity in parameter space: the point
    `reference(st)` maps to `deformed(st)` (reparameterise `deformed` for another map; two
    `MeshSurface`s are aligned first, see `align`). The deformation gradient goes **from the
    reference to the deformed surface**; principal strains are Green–Lagrange, `E1 >= E2`,
    dimensionless, positive in stretch.

    **Arguments:**

    - `reference`, `deformed`: surfaces (`ParametricSurface` or `MeshSurface`)
      on the same parameter domain (both periodic in `s`, or neither, or both on the sphere).
    - `st`: parameter points (..., 2) in `[0,1]^2`; on the sphere unit 3-vectors (..., 3);
      any leading batch shape.
    - `method`:
        - `"analytic"`: exact, from the Jacobians (first fundamental forms);
        - `"neighbors"`: least-squares `F` from `samples` points on a tangent
          circle of `radius` around each point, mapped through the
          parameterisation; error `O(radius^2)`;
        - `"paper"`: the paper's iterated Kabsch alignment and symmetric fit
          (Eq. 6–9) on the same samples; error `O(radius^2)`. On concrete
          inputs its `F` comes from a compiled CPU loop (numba, all cores);
          under `jit`/`grad`/`vmap` from the JAX formulation (the same values
          to rounding; differentiable). `JAXSTRAIN_PAPER_KERNEL=jax` in the
          environment uses the JAX formulation everywhere.
    - `radius`: circle radius in the surface's 3D units (`neighbors`, `paper`):
      a number or an array broadcasting to `st.shape[:-1]`; may be traced
      (then checked with `equinox.error_if`); default 1% of the local length
      scale `sqrt(|f_s x f_t|)`. Ignored by `analytic`.
    - `samples`: points on the circle (even integer >= 4).
    - `align`: `"auto"`: two `MeshSurface`s with their own uv are aligned first (`jaxstrain.align`;
      not when traced); `None`: the identity on D. Align once and pass `None` in loops.

    **Returns:** a `StrainField` of batch shape `st.shape[:-1]`: `F` (..., 2, 2)
    in the tangent frames `frame_ref`/`frame_def` (`e1` along `df/ds`, on the sphere along the
    canonical tangent frame's first axis; `e2 = n x e1`), Green–Lagrange `green`, `E1 >= E2`, `stretches`, unit
    principal directions, `energy = E1^2 + E2^2`, `J = det F`.

    **Raises:** `ValueError` naming the argument for a non-surface, mismatched
    `periodic_s`, unknown `method`, non-positive/non-finite/mis-shaped `radius`,
    bad `samples`, `st` of the wrong shape, non-finite or outside the domain, or
    a degenerate `reference` at a point of `st` (no tangent plane, `f_s x f_t = 0`:
    a pole, a collapsed edge). Under `jax.jit`/`jax.grad`/`jax.vmap` the
    arguments and shapes are checked at trace time, and `st` (finite, in the
    domain), `radius` and the regularity of the reference by `equinox.error_if`
    (an error at run time). A collapsing *deformed* surface is allowed (`J -> 0`).
    Jitted and differentiable (with respect to `st`, `radius` and array fields
    of the surfaces, e.g. `TransformedSurface`).
    """
    _check_pair(reference, deformed)
    deformed = align_pair(reference, deformed, align)[0]
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if radius is not None:
        radius = _check_radius(radius)
    samples = _check_samples(samples)
    st = check_st(st, "st", periodic_s=reference.periodic_s, domain=reference.domain)
    if radius is not None:
        _check_broadcast(radius, st)
    if method != "paper":
        field = _strain(reference, deformed, st, method, radius, samples)
    else:  # sampled first: traced values may hide in a surface's function (a shape parameter
        # it closes over), and the sample points tell whether this runs under a trace
        st = device_array(st, dtype=jnp.result_type(float))
        field = _paper_field(*_sample_jit(reference, deformed, st, radius, samples))
    return check_regular(reference, st, field, "reference")  # a collapsing deformed surface is J = 0


@jax.jit
def _field_parts(F, B, Bt):
    """`strain_from_F`'s fields except its inputs `F`, `frame_ref`, `frame_def` (returned as
    they are by `_paper_field`: copying them would be a third of the field's memory)."""
    d = strain_from_F(F, B, Bt).as_dict()
    return {k: v for k, v in d.items() if k not in ("F", "frame_ref", "frame_def")}


def _paper_field(p, q, pt, qt, B, Bt) -> StrainField:
    """The paper evaluator's field from sample points (`strain` and `strain_from_points`).

    Concrete points (JAX or NumPy arrays, read in place: a JAX CPU array's NumPy view is
    free): `F` from the compiled loop (`_paper_kernel`), the rest of the field from
    `strain_from_F` in one program; `F` and the frames are passed through, not copied. Under
    a trace, without numba or with `JAXSTRAIN_PAPER_KERNEL=jax`: the JAX formulation (a large
    concrete batch as parts from threads, `split_over_threads`).
    """
    arrays = (p, q, pt, qt, B, Bt)
    if _kernel_available() and not any(isinstance(x, jax.core.Tracer) for x in arrays):
        F = host_paper_F(*(np.asarray(x) for x in arrays))
        dtype = jnp.result_type(float)
        F = aliased_device_array(F, dtype)
        B, Bt = device_array(B, dtype), device_array(Bt, dtype)
        return StrainField(F=F, frame_ref=B, frame_def=Bt, **_field_parts(F, B, Bt))
    arrays = tuple(device_array(x) for x in arrays)
    return _over_flat_batch(split_over_threads, lambda *x: _strain_from_points(*x, "paper"), p.shape[:-1], *arrays)


def sample_circle(
    reference: AbstractSurface,
    deformed: AbstractSurface,
    st: Float[ArrayLike, "... d"],
    radius: float | Float[ArrayLike, "..."] | None = None,
    samples: int = 8,
):
    """The sample points `neighbors` and `paper` use, for reuse with `strain_from_points`.

    For each parameter point `st`, `samples` parameter offsets are chosen so
    that their reference images lie (to first order) on the tangent circle of
    `radius` (3D units) around `p = reference(st)`; the same parameter points
    are mapped through `deformed`.

    **Returns:** `(p, q, p_def, q_def, frame_ref, frame_def)`: centres (..., 3),
    samples (..., K, 3), deformed centres (..., 3) and samples (..., K, 3),
    and the tangent frames (..., 3, 2) (`e1` along `df/ds`, `e2 = n x e1`).

    **Raises:** `ValueError` as `strain` for bad arguments, and for a degenerate
    `reference` at a point of `st` (no tangent plane: the circle cannot be laid
    out there). Works under `jax.jit`, `jax.grad` and `jax.vmap`; when traced the
    arguments and shapes are checked at trace time and the values (`st` finite and
    in the domain, `radius` positive, a regular reference) by `equinox.error_if`.
    """
    _check_pair(reference, deformed)
    samples = _check_samples(samples)
    st = check_st(st, "st", periodic_s=reference.periodic_s, domain=reference.domain)
    if radius is not None:
        radius = _check_radius(radius)
        _check_broadcast(radius, st)
    st = device_array(st, dtype=jnp.result_type(float))
    # the circle is laid out with the inverse reference Jacobian: undefined where it is singular
    return check_regular(reference, st, _sample_jit(reference, deformed, st, radius, samples), "reference")


def strain_from_points(
    p: Float[ArrayLike, "... 3"],
    q: Float[ArrayLike, "... K 3"],
    p_def: Float[ArrayLike, "... 3"],
    q_def: Float[ArrayLike, "... K 3"],
    frame_ref: Float[ArrayLike, "... 3 2"],
    frame_def: Float[ArrayLike, "... 3 2"],
    method: Literal["neighbors", "paper"] = "neighbors",
) -> StrainField:
    """Strain from precomputed sample points (e.g. grid neighbours during relaxation).

    `q[..., k, :]` corresponds to `q_def[..., k, :]` and `p` to `p_def`; the
    frames are orthonormal tangent frames (3x2, columns `e1`, `e2`, normal
    `e1 x e2`) at `p` and `p_def`. `"neighbors"` fits the least-squares 2x2
    `F` to the edges projected onto the frames; `"paper"` runs Eq. 6–9.
    `F` maps reference to deformed; `E1 >= E2`.

    **Returns:** a `StrainField` of batch shape `p.shape[:-1]`. Works eagerly and
    under `jax.jit`, `jax.grad` and `jax.vmap`; **checked** (eagerly and when
    traced): the method and the shapes only. `"paper"` on concrete inputs (JAX or
    NumPy arrays, read in place: no copy to the device and back) runs the compiled
    loop, as in `strain`; the field's `F`, `frame_ref`, `frame_def` are the loop's
    output and the given frames.
    """
    if method not in ("neighbors", "paper"):
        raise ValueError(f"method must be 'neighbors' or 'paper', got {method!r}")
    # not copied to the device here: the paper loop reads NumPy in place, `neighbors` transfers
    arrays = (p, q, p_def, q_def, frame_ref, frame_def)
    p, q, p_def, q_def, frame_ref, frame_def = (x if hasattr(x, "dtype") else np.asarray(x) for x in arrays)
    if p.shape[-1:] != (3,) or q.shape[:-2] != p.shape[:-1] or q.shape[-1:] != (3,):
        raise ValueError(f"p must be (..., 3) and q (..., K, 3) with the same batch, got {p.shape}, {q.shape}")
    if p_def.shape != p.shape or q_def.shape != q.shape:
        raise ValueError(
            f"p_def and q_def must have the shapes of p and q, got {p_def.shape}, {q_def.shape}"
        )
    for name, fr in (("frame_ref", frame_ref), ("frame_def", frame_def)):
        if fr.shape != p.shape[:-1] + (3, 2):
            raise ValueError(f"{name} must have shape {p.shape[:-1] + (3, 2)}, got {fr.shape}")
    if method == "neighbors":
        return _strain_from_points(p, q, p_def, q_def, frame_ref, frame_def, method)
    return _paper_field(p, q, p_def, q_def, frame_ref, frame_def)
