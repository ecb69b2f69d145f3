"""Surfaces f: D -> R^3 on a parameter domain D (the unit square, the periodic strip or the unit
sphere) given by a JAX-traceable function."""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._util.arrays import device_array
from .._util.linalg import normalize
from ._sphere import DOMAINS, check_sphere_points, offsets_on_sphere, sphere_jacobian


def batched(fn, x, core_ndim: int = 1):
    """Apply a single-point function `fn` over any leading batch shape of `x` (vmap)."""
    x = device_array(x)
    batch = x.shape[: x.ndim - core_ndim]
    flat = x.reshape((-1,) + x.shape[x.ndim - core_ndim :])
    out = jax.vmap(fn)(flat)
    return jax.tree_util.tree_map(lambda o: o.reshape(batch + o.shape[1:]), out)


def frame_from_jacobian(J: Float[ArrayLike, "... 3 2"]) -> Float[Array, "... 3 2"]:
    """Orthonormal tangent frame `(e1, e2)` from a surface Jacobian `[df/ds, df/dt]`.

    `e1 = df/ds / |df/ds|`, `n = normalize(df/ds x df/dt)`, `e2 = n x e1`.
    """
    fs, ft = J[..., 0], J[..., 1]
    e1 = normalize(fs)
    n = normalize(jnp.cross(fs, ft))
    e2 = jnp.cross(n, e1)
    return jnp.stack([e1, e2], axis=-1)


def normal_from_jacobian(J: Float[ArrayLike, "... 3 2"]) -> Float[Array, "... 3"]:
    """Unit normal `normalize(df/ds x df/dt)`."""
    return normalize(jnp.cross(J[..., 0], J[..., 1]))


def wrap_parameters(st, periodic_s: bool, on_sphere: bool):
    """`st` in the parameter domain: `s` modulo 1 on a periodic surface, normalised on the
    sphere, otherwise as it is (`AbstractSurface.wrap`)."""
    st = device_array(st)
    if on_sphere:
        return normalize(st)
    if not periodic_s:
        return st
    return _wrap_s(st)


@jax.jit
def _wrap_s(st):
    """`s` modulo 1 (one program: eagerly, the update would dispatch three)."""
    return st.at[..., 0].set(jnp.mod(st[..., 0], 1.0))


class AbstractSurface(eqx.Module):
    """What the strain evaluators and the relaxation need from a surface.

    A surface maps parameters `st` in its domain (leading batch dims allowed) to points in R^3.
    Subclasses implement `_point(st)` and `_jacobian(st)` for one point; `periodic_s` says
    whether `s` wraps (a tube). `domain` is `"square"` (`st` in `[0,1]^2`), `"strip"` (periodic
    in `s`) or `"sphere"` (a closed genus-0 surface: parameter points are unit 3-vectors, shape
    (3,), and the Jacobian (3, 2) is taken in the canonical tangent frame of the sphere, see
    `jaxstrain._surfaces._sphere`). Subclasses on the sphere declare an `on_sphere` field.
    """

    periodic_s: eqx.AbstractVar[bool]
    on_sphere = False  # a field (static, True) in surfaces on the sphere domain

    @property
    def domain(self) -> str:
        """`"square"`, `"strip"` (periodic in `s`) or `"sphere"` (unit 3-vectors)."""
        if self.on_sphere:
            return "sphere"
        return "strip" if self.periodic_s else "square"

    @property
    def param_dim(self) -> int:
        """Length of one parameter point: 2 on the square and the strip, 3 on the sphere."""
        return 3 if self.on_sphere else 2

    def _point(self, st):
        raise NotImplementedError

    def _jacobian(self, st):
        raise NotImplementedError

    def wrap(self, st: Float[ArrayLike, "... d"]) -> Float[Array, "... d"]:
        """Take `s` modulo 1 on a periodic surface, normalise on the sphere; otherwise return `st`."""
        return wrap_parameters(st, self.periodic_s, self.on_sphere)

    def chart_points(self, st: Float[ArrayLike, "... d"], delta: Float[ArrayLike, "... K 2"]) -> Float[Array, "... K d"]:
        """Parameter points displaced from `st` by `delta` in the coordinates of the Jacobian.

        On the square and the strip `wrap(st + delta)`; on the sphere `normalize(st + T delta)`
        with `T` the canonical tangent frame at `st` (to first order, `f(chart_points(st, delta)) =
        f(st) + J(st) delta` in both cases).
        """
        st = device_array(st)
        if self.on_sphere:
            return offsets_on_sphere(st, delta)
        return self.wrap(st[..., None, :] + delta)

    def __call__(self, st: Float[ArrayLike, "... d"]) -> Float[Array, "... 3"]:
        """Points `f(st)`, shape `st.shape[:-1] + (3,)`."""
        return batched(self._point, st)

    def jacobian(self, st: Float[ArrayLike, "... d"]) -> Float[Array, "... 3 2"]:
        """Jacobians `[df/ds, df/dt]` (on the sphere: along the canonical tangent frame), (..., 3, 2)."""
        return batched(self._jacobian, st)

    def point_and_jacobian(self, st):
        """`(f(st), Jf(st))` in one pass."""
        return batched(lambda x: (self._point(x), self._jacobian(x)), st)

    def normal(self, st: Float[ArrayLike, "... d"]) -> Float[Array, "... 3"]:
        """Unit normals `normalize(f_s x f_t)`, shape (..., 3)."""
        return normal_from_jacobian(self.jacobian(st))

    def frame(self, st: Float[ArrayLike, "... d"]) -> Float[Array, "... 3 2"]:
        """Orthonormal tangent frames, columns `e1` (along df/ds) and `e2 = n x e1`, (..., 3, 2)."""
        return frame_from_jacobian(self.jacobian(st))


class ParametricSurface(AbstractSurface):
    """A surface given by a JAX-traceable function of one parameter point.

    **Arguments:**

    - `fn`: maps one parameter point to a point, shape (3,): on the square and the strip `st`,
      shape (2,), in `[0,1]^2`; on the sphere a unit 3-vector, shape (3,). Must be traceable by
      JAX (no NumPy on traced values, no Python control flow on them). The library vmaps it; the
      Jacobian comes from `jax.jacfwd` (on the sphere along the canonical tangent frame).
    - `periodic_s`: `True` for a tube, where `fn(s + 1, t) == fn(s, t)`.
    - `domain`: `"square"`, `"strip"` (the same as `periodic_s=True`) or `"sphere"`; default
      from `periodic_s`.

    **Example:** a unit cylinder of length 2,
    `ParametricSurface(lambda st: jnp.array([jnp.cos(2*jnp.pi*st[0]), jnp.sin(2*jnp.pi*st[0]), 2*st[1]]), periodic_s=True)`;
    an ellipsoid on the sphere, `ParametricSurface(lambda p: p * jnp.array([1.0, 2.0, 3.0]), domain="sphere")`.
    """

    fn: Callable = eqx.field(static=True)
    periodic_s: bool = eqx.field(static=True)
    on_sphere: bool = eqx.field(static=True)

    def __init__(self, fn: Callable, periodic_s: bool = False, domain: str | None = None):
        periodic_s, on_sphere = _domain_flags(periodic_s, domain)
        self.fn = fn
        self.periodic_s = periodic_s
        self.on_sphere = on_sphere

    def __check_init__(self):
        if not callable(self.fn):
            raise ValueError(f"fn must be callable, got {type(self.fn).__name__}")
        d = self.param_dim
        what = "a unit 3-vector p with shape (3,)" if self.on_sphere else "st with shape (2,)"
        try:
            out = jax.eval_shape(self.fn, jax.ShapeDtypeStruct((d,), jnp.result_type(float)))
        except Exception as err:  # noqa: BLE001 - report any tracing failure
            raise ValueError(
                f"fn must be a JAX-traceable function of {what}; tracing it failed: "
                f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
            ) from err
        if not hasattr(out, "shape") or tuple(out.shape) != (3,):
            shape = getattr(out, "shape", type(out).__name__)
            raise ValueError(f"fn must return a point of shape (3,), got {shape}")

    def _point(self, st):
        return device_array(self.fn(st))

    def _jacobian(self, st):
        if self.on_sphere:
            return sphere_jacobian(self.fn, device_array(st))
        return jax.jacfwd(self.fn)(st)


def _domain_flags(periodic_s, domain) -> tuple[bool, bool]:
    """`(periodic_s, on_sphere)` from the `periodic_s` and `domain` arguments (checked)."""
    if domain is None:
        return bool(periodic_s), False
    if domain not in DOMAINS:
        raise ValueError(f"domain must be one of {DOMAINS}, got {domain!r}")
    if periodic_s and domain != "strip":
        raise ValueError(f"periodic_s=True is the 'strip' domain, not {domain!r}")
    return domain == "strip", domain == "sphere"


def reparameterize(surface: ParametricSurface, phi: Callable) -> ParametricSurface:
    """The same surface with a new parameterisation: `st -> surface.fn(phi(st))`.

    `phi` maps the domain to itself (JAX-traceable; on the sphere unit vectors to unit vectors);
    use it to build a deliberately wrong initial correspondence (for example a skewed grid,
    paper Fig. 8).
    """
    fn = surface.fn
    return ParametricSurface(lambda st: fn(phi(st)), domain=surface.domain)


def check_st(
    st, name: str = "st", *, periodic_s: bool = False, domain: str | None = None
) -> np.ndarray | jax.Array:
    """Validate parameter points at the API boundary.

    Raises `ValueError` naming `name` when the last axis is not 2 (3 on the sphere), values are
    not finite, or (outside a periodic `s`) they lie outside `[0,1]^2`; on the sphere
    (`domain="sphere"`) when they are not unit 3-vectors. Traced `st` (inside
    `jit`/`grad`/`vmap`): the shape is checked, and the values are returned through
    `equinox.error_if` (an error at run time; not on the sphere); use the result.
    """
    if domain == "sphere":
        return check_sphere_points(st, name)
    if isinstance(st, jax.core.Tracer):
        if st.ndim < 1 or st.shape[-1] != 2:
            raise ValueError(f"{name} must have shape (..., 2), got {st.shape}")
        tol = 1e-6
        lo = st[..., 1:] if periodic_s else st
        bad = ~jnp.all(jnp.isfinite(st)) | jnp.any(lo < -tol) | jnp.any(lo > 1 + tol)
        which = "t" if periodic_s else "st"
        return eqx.error_if(st, bad, f"{name} must be finite and lie in [0,1]^2 ({which} checked)")
    arr = np.asarray(st)
    if arr.ndim < 1 or arr.shape[-1] != 2:
        raise ValueError(f"{name} must have shape (..., 2), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
    if arr.size and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    tol = 1e-6
    lo = arr[..., 1:] if periodic_s else arr
    if arr.size and (lo.min() < -tol or lo.max() > 1 + tol):
        which = "t" if periodic_s else "st"
        raise ValueError(
            f"{name} must lie in [0,1]^2 ({which} out of range: min {lo.min():.6g}, max {lo.max():.6g})"
        )
    return st


def degenerate_points(J: Float[ArrayLike, "... 3 2"]) -> jax.Array:
    """`True` where a Jacobian `[f_s, f_t]` has no tangent plane (rank below 2 to rounding) or is not finite.

    Degenerate means `|f_s x f_t| <= 64 eps (|f_s|^2 + |f_t|^2) / 2`, `eps` the
    machine epsilon of `J`'s dtype: scale-free, it catches `f_s = 0`, `f_t = 0`,
    parallel tangents and aspect ratios beyond about `1 / (64 eps)` (1.3e5 in
    float32).
    """
    fs, ft = J[..., 0], J[..., 1]
    area = jnp.linalg.norm(jnp.cross(fs, ft), axis=-1)
    scale = 0.5 * (jnp.sum(fs * fs, axis=-1) + jnp.sum(ft * ft, axis=-1))
    rtol = 64 * jnp.finfo(J.dtype).eps
    finite = jnp.all(jnp.isfinite(J), axis=(-2, -1))
    return ~finite | (area <= rtol * scale)


@eqx.filter_jit
def _degenerate_at(surface, st):
    return degenerate_points(surface.jacobian(device_array(st, jnp.result_type(float))))


def check_regular(surface: AbstractSurface, st, value, name: str = "reference"):
    """Flag parameter points where `surface` has no tangent plane (see `degenerate_points`).

    Concrete `surface` and `st`: raises `ValueError` naming `name`, how many
    points are degenerate and the first one; otherwise returns `value` (the
    result computed at `st`). Traced (inside `jit`, `grad`, `vmap`): returns
    `value` (any pytree) through `equinox.error_if`, which raises at run time
    when a point is degenerate and the result is used.
    """
    msg = f"{name} is degenerate (no tangent plane: f_s x f_t = 0, or a non-finite Jacobian) at st"
    bad = _degenerate_at(surface, st)
    if isinstance(bad, jax.core.Tracer):  # inside a trace (even with concrete surface and st)
        return eqx.error_if(value, jnp.any(bad), msg)
    bad = np.asarray(bad)
    if bad.any():
        flat = np.asarray(st).reshape(-1, surface.param_dim)
        first = flat[int(np.flatnonzero(bad.ravel())[0])]
        raise ValueError(
            f"{msg}: {int(bad.sum())} of {bad.size} points, first at st = "
            f"({', '.join(f'{x:.6g}' for x in first)}); strain needs a regular reference "
            "(a pole or a collapsed edge has no strain there)"
        )
    return value


class TransformedSurface(AbstractSurface):
    """`x -> matrix @ base(st) + offset`: a surface moved by an affine map of R^3.

    `matrix` (3, 3) and `offset` (3,) are array fields (not static), so a
    jitted strain evaluation does not recompile when they change and JAX can
    differentiate with respect to them. A rotation gives a rigid motion, a
    multiple of the identity a uniform scale. Same parameter domain as `base`.
    """

    base: AbstractSurface
    matrix: Float[Array, "3 3"]
    offset: Float[Array, "3"]
    periodic_s: bool = eqx.field(static=True)
    on_sphere: bool = eqx.field(static=True)

    def __init__(self, base: AbstractSurface, matrix=None, offset=None):
        if not isinstance(base, AbstractSurface):
            raise ValueError(f"base must be a surface, got {type(base).__name__}")
        dtype = jnp.result_type(float)
        self.base = base
        self.matrix = jnp.eye(3, dtype=dtype) if matrix is None else device_array(matrix, dtype)
        self.offset = jnp.zeros(3, dtype) if offset is None else device_array(offset, dtype)
        self.periodic_s = base.periodic_s
        self.on_sphere = base.on_sphere
        if self.matrix.shape != (3, 3):
            raise ValueError(f"matrix must have shape (3, 3), got {self.matrix.shape}")
        if self.offset.shape != (3,):
            raise ValueError(f"offset must have shape (3,), got {self.offset.shape}")

    def _point(self, st):
        return self.matrix @ self.base._point(st) + self.offset

    def _jacobian(self, st):
        return self.matrix @ self.base._jacobian(st)
