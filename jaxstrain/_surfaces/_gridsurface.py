"""Surfaces given by samples on a regular parameter grid, interpolated by bicubic splines."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._util.arrays import device_array
from ._domain import grid_points
from ._surface import AbstractSurface


def grid_st(shape: tuple[int, int], periodic_s: bool = False) -> np.ndarray:
    """Parameter points of an `ms x mt` grid, shape (ms, mt, 2).

    Grid convention (shared with `relax`): a periodic surface has
    `s_i = i / ms` (no duplicate seam column), otherwise `s_i = i / (ms - 1)`;
    `t_j = j / (mt - 1)`.
    """
    ms, mt = _check_shape(shape, periodic_s)
    return grid_points(ms, mt, periodic_s)


def _min_size(periodic: bool) -> int:
    return 3 if periodic else 2


def _check_shape(shape, periodic_s: bool) -> tuple[int, int]:
    try:
        ms, mt = (int(n) for n in shape)
        ok = tuple(shape) == (ms, mt)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"shape must be a pair of integers (ms, mt), got {shape!r}")
    if ms < _min_size(periodic_s) or mt < 2:
        raise ValueError(
            f"shape must be at least ({_min_size(periodic_s)}, 2) "
            f"({'periodic' if periodic_s else 'non-periodic'} in s), got {(ms, mt)}"
        )
    return ms, mt


_SPREAD_RTOL = 1e-6


def _check_spread(points: np.ndarray) -> None:
    """Raise `ValueError` for samples (ms, mt, 3) that span no surface.

    Degenerate: all samples one point, all on one line, or no change along `s`
    (every column the same curve) or along `t`; each relative to the samples'
    extent (tolerance `1e-6`, above float32 rounding). Local degeneracies (a
    pole row, a collapsed edge) are allowed: `strain` flags them where it is
    evaluated.
    """
    centred = (points - points.mean(axis=(0, 1))).reshape(-1, 3)
    sv = np.linalg.svd(centred, compute_uv=False)
    scale = max(float(np.abs(points).max()), np.finfo(np.float64).tiny)
    if sv[0] <= _SPREAD_RTOL * scale:
        raise ValueError(
            f"points are all the same point (extent {sv[0]:.3g}, at most 1e-6 of their magnitude "
            f"{scale:.3g}): a constant surface has no tangent plane (far from 0, subtract their centre)"
        )
    if sv[1] <= _SPREAD_RTOL * sv[0]:
        raise ValueError(
            f"points all lie on one line (second extent {sv[1]:.3g} of {sv[0]:.3g}): no tangent plane"
        )
    extent = float(np.ptp(centred, axis=0).max())
    for axis, name in ((0, "s"), (1, "t")):
        change = float(np.abs(np.diff(points, axis=axis)).max())
        if change <= _SPREAD_RTOL * extent:
            raise ValueError(
                f"points do not change along {name} (largest step {change:.3g}): the grid is a curve, "
                f"not a surface (f_{name} = 0)"
            )


def _warn_if_imprecise(points: np.ndarray) -> None:
    """`PrecisionWarning` when rounding the samples to the float type moves them by more than
    about 1e-3 of the grid spacing (samples far from 0 for their extent: subtract their centre)."""
    from .._util.precision import warn_if_imprecise

    ms, mt = points.shape[:2]
    idx = np.arange(ms * mt).reshape(ms, mt)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:]], -1).reshape(-1, 3)
    warn_if_imprecise(points.reshape(-1, 3), quads, jnp.result_type(float), "points", stacklevel=5)


@functools.lru_cache(maxsize=64)
def _prefilter(m: int, periodic: bool) -> np.ndarray:
    """Map (m_ext, m) from m samples to the uniform cubic B-spline coefficients one axis needs.

    Cell `i` (between samples `i` and `i + 1`) uses rows `i .. i + 3`, which
    hold the coefficients `c_{i-1} .. c_{i+2}`. Periodic: `m` cells, the
    coefficients wrap. Otherwise `m - 1` cells, `m + 2` coefficients with
    not-a-knot end conditions (continuous third derivative at the second and
    the second-last sample; exact for cubics, `O(h^4)` up to the boundary),
    natural end conditions below 4 samples.
    """
    if periodic:
        A = np.zeros((m, m))
        for i in range(m):
            A[i, (i - 1) % m] += 1.0 / 6.0
            A[i, i] += 4.0 / 6.0
            A[i, (i + 1) % m] += 1.0 / 6.0
        inv = np.linalg.inv(A)
        rows = [(k - 1) % m for k in range(m + 3)]  # c_{-1} .. c_{m+1}
        return inv[rows]
    n = m + 2  # unknowns c_{-1} .. c_m, stored at index k + 1
    A = np.zeros((n, n))
    for i in range(m):
        A[i, i : i + 3] = (1.0 / 6.0, 4.0 / 6.0, 1.0 / 6.0)
    if m >= 4:
        A[m, 0:5] = (1.0, -4.0, 6.0, -4.0, 1.0)  # jump of f''' at sample 1
        A[m + 1, n - 5 : n] = (1.0, -4.0, 6.0, -4.0, 1.0)  # jump of f''' at sample m - 2
    else:
        A[m, 0:3] = (1.0, -2.0, 1.0)  # f'' = 0 at sample 0
        A[m + 1, n - 3 : n] = (1.0, -2.0, 1.0)  # f'' = 0 at sample m - 1
    B = np.zeros((n, m))
    B[:m] = np.eye(m)
    return np.linalg.solve(A, B)


def _basis(a):
    """Uniform cubic B-spline weights and their derivatives at fraction `a` in [0, 1]."""
    a2, a3 = a * a, a * a * a
    w = jnp.stack([(1 - a) ** 3, 3 * a3 - 6 * a2 + 4, -3 * a3 + 3 * a2 + 3 * a + 1, a3]) / 6.0
    dw = jnp.stack([-3 * (1 - a) ** 2, 9 * a2 - 12 * a, -9 * a2 + 6 * a + 3, 3 * a2]) / 6.0
    return w, dw


def spline_batch(what: str, batch, patch, *per_point):
    """Points and/or Jacobians of bicubic B-spline patches, shared by the square's and the cubed
    sphere's grid surfaces: `patch(*x)` gives one point's `(block, a, b, na, nb, jacobian)` (its
    (4, 4, 3) coefficients, the cell fractions `(a, b)`, the cells `na`, `nb` per unit parameter,
    and `jacobian(f_a, f_b)` the Jacobian from the patch's derivatives), vmapped over the flat
    per-point arrays and reshaped to `batch`: the points or the Jacobians (`what` `"point"`,
    `"jacobian"`), or both."""

    def one(*x):
        block, a, b, na, nb, jacobian = patch(*x)
        (wa, dwa), (wb, dwb) = _basis(a), _basis(b)
        out = [jnp.einsum("a,b,abk->k", wa, wb, block)] if what in ("point", "both") else []
        if what in ("jacobian", "both"):
            fa, fb = jnp.einsum("a,b,abk->k", dwa * na, wb, block), jnp.einsum("a,b,abk->k", wa, dwb * nb, block)
            out.append(jacobian(fa, fb))
        return tuple(out)

    out = tuple(o.reshape(batch + o.shape[1:]) for o in jax.vmap(one)(*per_point))
    return out if what == "both" else out[0]


def _cell(x, m: int, periodic: bool):
    """Cell index, fraction and cells per unit for parameter `x` on an axis of `m` samples."""
    ncell = m if periodic else m - 1
    u = (jnp.mod(x, 1.0) if periodic else x) * ncell
    i = jnp.clip(jnp.floor(u), 0, ncell - 1)
    return i.astype(jnp.int32), u - i, ncell


class GridSurface(AbstractSurface):
    """A surface given by points on a regular `ms x mt` parameter grid, bicubic in between.

    The samples are interpolated by a tensor-product cubic spline (uniform
    cubic B-splines, periodic in `s` on a tube, not-a-knot ends otherwise):
    the surface passes through every sample, is `C^2` (the Jacobian is
    continuous, also across the seam of a tube) and reproduces a smooth
    surface to `O(h^4)` in position and `O(h^3)` in the Jacobian, `h` the grid
    spacing. The surface is linear in `points`.

    Grid convention (as `relax`): periodic `s_i = i / ms` (no duplicate seam
    column), otherwise `s_i = i / (ms - 1)`; `t_j = j / (mt - 1)`. Outside
    `[0,1]` in a non-periodic direction the end cubic is extrapolated.

    `points` is a pytree leaf: a batch of `GridSurface`s stacked along a
    leading axis (`jax.tree.map(lambda *p: jnp.stack(p), *surfaces)`) can be
    `jax.vmap`ped, and the surface can be differentiated with respect to
    `points`.

    **Arguments:**

    - `points`: samples (ms, mt, 3) on the grid; at least 3 x 2 (periodic) or
      2 x 2; finite; spanning a surface (`ValueError` for samples that are one
      point, on one line, or constant along `s` or `t`).
    - `periodic_s`: `True` for a tube (`s` wraps).
    """

    points: Float[Array, "ms mt 3"]
    periodic_s: bool = eqx.field(static=True)

    def __init__(self, points: Float[ArrayLike, "ms mt 3"], periodic_s: bool = False):
        self.periodic_s = bool(periodic_s)
        if not isinstance(points, jax.core.Tracer):
            arr = np.asarray(points)
            if arr.ndim != 3 or arr.shape[-1] != 3:
                raise ValueError(f"points must have shape (ms, mt, 3), got {arr.shape}")
            if not np.issubdtype(arr.dtype, np.number):
                raise ValueError(f"points must be numeric, got dtype {arr.dtype}")
            if not np.all(np.isfinite(arr)):
                raise ValueError("points contains NaN or inf")
        shape = jnp.shape(points)
        if len(shape) != 3 or shape[-1] != 3:
            raise ValueError(f"points must have shape (ms, mt, 3), got {shape}")
        _check_shape(shape[:2], self.periodic_s)
        if not isinstance(points, jax.core.Tracer):
            _check_spread(np.asarray(points, dtype=np.float64))
            _warn_if_imprecise(np.asarray(points, dtype=np.float64))
        self.points = device_array(points, dtype=jnp.result_type(float))

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape `(ms, mt)`."""
        return tuple(self.points.shape[-3:-1])

    @classmethod
    def from_surface(cls, surface: AbstractSurface, shape: tuple[int, int]) -> GridSurface:
        """Sample any surface on an `ms x mt` grid (same periodicity) and interpolate it.

        **Arguments:**

        - `surface`: any `AbstractSurface` (`ParametricSurface`, `MeshSurface`, ...).
        - `shape`: grid shape `(ms, mt)`.

        **Returns:** a `GridSurface` with `points = surface(parameter_grid(*shape, periodic_s))`.
        """
        if not isinstance(surface, AbstractSurface):
            raise ValueError(f"surface must be an AbstractSurface, got {type(surface).__name__}")
        if surface.domain == "sphere":
            raise ValueError(
                "GridSurface samples the square or the strip; a surface on the sphere has "
                "SphereGridSurface.from_surface (MeshSurface.to_grid_surface does it for meshes)"
            )
        st = grid_st(shape, surface.periodic_s)
        return cls(
            surface(device_array(st, dtype=jnp.result_type(float))), periodic_s=surface.periodic_s
        )

    @classmethod
    def stack(cls, surfaces) -> GridSurface:
        """One batched `GridSurface` (points (n, ms, mt, 3)) from n of the same grid shape and periodicity.

        The result is for `jax.vmap` (`jax.vmap(lambda g: g(st))(stacked)`); index it
        back with `jax.tree.map(lambda p: p[k], stacked)`.
        """
        surfaces = list(surfaces)
        if not surfaces or not all(isinstance(g, GridSurface) for g in surfaces):
            raise ValueError("stack needs a non-empty sequence of GridSurfaces")
        kinds = {(g.points.shape, g.periodic_s) for g in surfaces}
        if len(kinds) > 1:
            raise ValueError(f"stack needs one grid shape and periodicity, got {sorted(kinds)}")
        dtype = jnp.result_type(float)
        return jax.tree.map(lambda *p: jnp.stack([device_array(x, dtype) for x in p]), *surfaces)

    def grid(self) -> np.ndarray:
        """Parameter points of the samples, shape (ms, mt, 2)."""
        return grid_st(self.shape, self.periodic_s)

    def coefficients(self) -> Float[Array, "ns_ext nt_ext 3"]:
        """B-spline coefficients, with the periodic wrap or the end coefficients appended."""
        return _coefficients(self.points, self.periodic_s)

    def _point(self, st):
        return _evaluate(self.points, device_array(st), self.periodic_s, "point")

    def _jacobian(self, st):
        return _evaluate(self.points, device_array(st), self.periodic_s, "jacobian")

    def __call__(self, st: Float[ArrayLike, "... 2"]) -> Float[Array, "... 3"]:
        """Points `f(st)`, shape `st.shape[:-1] + (3,)`."""
        return _evaluate(self.points, device_array(st), self.periodic_s, "point")

    def jacobian(self, st: Float[ArrayLike, "... 2"]) -> Float[Array, "... 3 2"]:
        """Jacobians `[df/ds, df/dt]`, shape (..., 3, 2)."""
        return _evaluate(self.points, device_array(st), self.periodic_s, "jacobian")

    def point_and_jacobian(self, st):
        """`(f(st), Jf(st))` in one pass."""
        return _evaluate(self.points, device_array(st), self.periodic_s, "both")


def _coefficients(points, periodic: bool):
    ms, mt = points.shape[-3:-1]
    Ps = device_array(_prefilter(ms, periodic), points.dtype)
    Pt = device_array(_prefilter(mt, False), points.dtype)
    return jnp.einsum("ai,ijk,bj->abk", Ps, points, Pt)


@functools.partial(jax.jit, static_argnames=("periodic", "what"))
def _evaluate(points, st, periodic: bool, what: str):
    """Spline points and/or Jacobians at `st` (..., 2); one coefficient solve for the batch."""
    ms, mt = points.shape[-3:-1]
    coef = _coefficients(points, periodic)

    def patch(x):
        i, a, ns = _cell(x[0], ms, periodic)
        j, b, nt = _cell(x[1], mt, False)
        block = jax.lax.dynamic_slice(coef, (i, j, jnp.zeros_like(i)), (4, 4, 3))
        return block, a, b, ns, nt, lambda fs, ft: jnp.stack([fs, ft], axis=-1)

    return spline_batch(what, st.shape[:-1], patch, st.reshape(-1, 2))
