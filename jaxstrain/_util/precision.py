"""Coordinates that float32 can hold: centring far-away meshes, common power-of-4 scaling, and
an estimate of the strain error that float32 rounding of the coordinates leaves.

Strain does not change when either surface is translated, nor when both are scaled by one
factor. Coordinates far from the origin compared with their extent (a microscope stage
offset of 1e6 nm on a cell of 1e4 nm) lose their differences when rounded to float32, so
they are centred in float64 first. Coordinates of size 1e10 overflow float32 in products of
four of them (the metric's determinant), so both surfaces are scaled by one power of 4
(exact in binary floating point: every rounding is the same, only the exponent moves).
"""

from __future__ import annotations

import warnings

import jax
import numpy as np

from .arrays import device_array

FAR = 16.0  # centre coordinates whose largest magnitude exceeds FAR times their extent
SAFE_EXTENT = (2.0**-20, 2.0**20)  # extents whose fourth powers float32 holds with room
WARN_STRAIN_ERROR = 1e-3  # warn (library) / refuse (command line) above this rounding error


class PrecisionWarning(UserWarning):
    """The floating-point type cannot represent the coordinates well enough for strain."""


def bounds(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The bounding box `(lo, hi)` of #V by 3 points (#V > 0), each (3,). Column by column:
    NumPy's `V.min(axis=0)` over a 3-wide axis is about 7x slower (measured at 5e5 points)."""
    lo = np.array([V[:, i].min() for i in range(V.shape[1])])
    hi = np.array([V[:, i].max() for i in range(V.shape[1])])
    return lo, hi


def extent(V: np.ndarray) -> float:
    """The largest side of the bounding box (0 for one point)."""
    if not len(V):
        return 0.0
    lo, hi = bounds(np.asarray(V))
    return float((hi - lo).max())


def far_origin(V: np.ndarray) -> np.ndarray:
    """The bounding-box centre (float64, (3,)) if `V` lies far from 0 for its extent, else zeros.

    Far: `max |V| > FAR * extent`; there float32 would round differences of coordinates to
    a relative error above `FAR * 6e-8`.
    """
    V = np.asarray(V, dtype=np.float64)
    if not len(V):
        return np.zeros(3)
    lo, hi = bounds(V)
    size = float((hi - lo).max())
    if max(float(hi.max()), -float(lo.min())) > FAR * max(size, np.finfo(np.float64).tiny):
        return 0.5 * (lo + hi)
    return np.zeros(3)


def power_of_four(size: float) -> float:
    """`4**-k` that brings `size` into `[1, 4)`, or 1 when `size` is inside `SAFE_EXTENT` (or 0)."""
    if not np.isfinite(size) or size <= 0 or SAFE_EXTENT[0] <= size <= SAFE_EXTENT[1]:
        return 1.0
    k = int(np.floor(np.log(size) / np.log(4.0)))
    return float(4.0**-k)


def rounding_strain_error(V: np.ndarray, F: np.ndarray, dtype) -> float:
    """About the largest strain error that rounding the coordinates `V` (as given) to `dtype` makes.

    Rounding moves a coordinate by up to `eps * max|V|`; an edge of length `l` then changes
    by a relative `eps * max|V| / l`, and strain by about twice that. The shortest edge of
    the mesh gives the bound. Extents whose fourth power over- or underflows `dtype` give inf.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F)
    if not len(F):
        return rounding_error_from(extent(V), 0.0, np.inf, dtype)
    p = V[F]
    edges = np.linalg.norm(p - np.roll(p, 1, axis=1), axis=-1)
    edges = edges[edges > 0]  # coincident samples (a pole row) are not edges
    shortest = float(edges.min()) if edges.size else np.inf
    return rounding_error_from(extent(V), float(np.abs(V).max()) if len(V) else 0.0, shortest, dtype)


def rounding_error_from(size: float, biggest: float, shortest: float, dtype) -> float:
    """`rounding_strain_error` from a mesh's extent `size`, its largest coordinate magnitude
    `biggest` and its shortest edge of positive length (`inf` if none): inf when the fourth
    power of `size` over- or underflows `dtype`, else `2 eps biggest / shortest`."""
    info = np.finfo(np.dtype(dtype))
    size = float(size)
    if not np.isfinite(size) or (size > 0 and (size**4 >= float(info.max) / 1e6 or size**4 <= float(info.tiny) * 1e6)):
        return float("inf")
    if not np.isfinite(shortest) or shortest <= 0:
        return 0.0
    return 2.0 * float(info.eps) * float(biggest) / float(shortest)


def warn_if_imprecise(V, F, dtype, name: str = "V", *, stacklevel: int = 3) -> float:
    """Warn (`PrecisionWarning`) when `rounding_strain_error` exceeds `WARN_STRAIN_ERROR`;
    returns the estimate."""
    err = rounding_strain_error(V, F, dtype)
    if err > WARN_STRAIN_ERROR:
        warnings.warn(precision_message(name, err, dtype), PrecisionWarning, stacklevel=stacklevel)
    return err


def precision_message(name: str, err: float, dtype) -> str:
    what = np.dtype(dtype).name
    if not np.isfinite(err):
        why = f"their size over- or underflows {what} in strain (products of four coordinates)"
    else:
        why = f"{what} rounding gives strain errors up to about {err:.2g} on the shortest edges"
    return (
        f"{name}: the coordinates cannot be represented well enough: {why}; compute in float64 "
        "(jax.config.update('jax_enable_x64', True); --float64 on the command line)"
    )


def lossy(V, dtype) -> bool:
    """Whether rounding the coordinates `V` (NumPy) to `dtype` loses precision."""
    return bool(np.finfo(np.dtype(dtype)).eps > np.finfo(np.result_type(np.asarray(V).dtype, np.float32)).eps)


def prepare_pair(V_ref, V_def, dtype):
    """`(V_ref, V_def)` as float64 NumPy arrays ready for conversion to `dtype`: each translated
    by its centre when it lies far from 0 (only if `dtype` is less precise than the input) and
    both scaled by one power of 4 when the reference's extent is outside `SAFE_EXTENT`.
    Strain of the pair is unchanged."""
    V_ref = np.asarray(V_ref)
    V_def = np.asarray(V_def)
    rounds = lossy(V_ref, dtype)
    if not rounds and SAFE_EXTENT[0] <= extent(V_ref) <= SAFE_EXTENT[1]:
        return V_ref, V_def
    a = np.asarray(V_ref, dtype=np.float64)
    b = np.asarray(V_def, dtype=np.float64)
    if rounds:  # each by its own centre (strain does not change when either one is translated)
        a, b = a - far_origin(a), b - far_origin(b)
    scale = power_of_four(extent(a))
    if scale != 1.0:
        a, b = a * scale, b * scale
    return a, b


def with_origin(points, surface):
    """`points` (JAX or NumPy) plus the `origin` of a far-away `MeshSurface` (none: unchanged).

    The sum is made in float64 on the host and returned as a float64 JAX array, also without
    `jax_enable_x64` (`float64_array`): in float32 an origin of 1e6 rounds the positions to
    its spacing, 0.06 (a median error of 0.03 on a radius of 1.2). The origin is set only for
    inputs more precise than the computing type (`prepare_pair`), so float64 inputs give
    float64 positions. Under a trace (`jax.jit`, `jax.vmap`) in the points' own type.
    """
    origin = getattr(surface, "origin", None)
    if not (isinstance(origin, tuple) and len(origin) == 3):  # MeshSurface.origin, else nothing
        return points
    if isinstance(points, jax.core.Tracer):
        return points + device_array(origin, dtype=points.dtype)
    return float64_array(np.asarray(points, np.float64) + np.asarray(origin, np.float64))


def float64_array(x) -> jax.Array:
    """`x` as a float64 JAX array, made in a `jax.enable_x64` context so that it stays float64
    where `jax_enable_x64` is off (positions far from the origin, which float32 cannot hold)."""
    with jax.enable_x64(True):
        return jax.device_put(np.asarray(x, np.float64))
