"""The host side of the checked per-face strain programs: input conversion, the rounding
warning and the errors that name the offending entries (`mesh_strain`, `mesh_principal_strains`)."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .._mesh._checks import check_mesh, check_mesh_shapes, raise_or_error_if
from .._util.arrays import device_array
from .._util.precision import (
    SAFE_EXTENT,
    WARN_STRAIN_ERROR,
    PrecisionWarning,
    lossy,
    precision_message,
    prepare_pair,
    rounding_error_from,
    rounding_strain_error,
)

MESSAGES = (  # the flags of `_checked_program`, in order
    "V_ref has NaN or inf coordinates",
    "F has vertex indices out of range [0, #V - 1]",
    "V_ref has zero-area faces of F",
    "V_def has NaN or inf coordinates",
    "V_def has zero-area faces of F",
)


def _prepare(V_ref, V_def, F):
    """Static checks and conversion: `(V_ref, V_def, F, host)` with the arrays as JAX arrays
    (floats in the default precision) and `host` True when the vertices came as NumPy."""
    V_ref, F = check_mesh_shapes(V_ref, F, "V_ref", "F")
    V_def, _ = check_mesh_shapes(V_def, F, "V_def", "F")
    if tuple(V_def.shape) != tuple(V_ref.shape):
        raise ValueError(
            f"V_ref and V_def must have the same shape (same vertices), got {tuple(V_ref.shape)} "
            f"and {tuple(V_def.shape)}"
        )
    dtype = jnp.dtype(jnp.result_type(float))
    # NumPy vertices more precise than the computation are centred each (if far from 0) and
    # scaled both (exact powers of 4) in float64 before rounding; strain is unchanged. Device
    # or traced arrays go to the program as they are. NumPy vertices already in the
    # computation's precision go as they are too, and are prepared only if the program reports
    # an extent float32 cannot hold (`run_checked`).
    host = isinstance(V_ref, np.ndarray) and isinstance(V_def, np.ndarray) and not isinstance(F, jax.core.Tracer)
    if host and lossy(V_ref, dtype):
        with np.errstate(invalid="ignore"):  # NaN vertices: the program's checks name them
            V_ref, V_def = prepare_pair(V_ref, V_def, dtype)
    return _to_device(V_ref, dtype), _to_device(V_def, dtype), _to_device(F, None), host


def _to_device(x, dtype):
    """A JAX array (in `dtype`, or JAX's default integer width); NumPy is converted on the host
    (a transfer, no conversion program to compile)."""
    if isinstance(x, np.ndarray):
        x = x.astype(dtype if dtype is not None else jnp.dtype(jnp.result_type(int)), copy=False)
    return device_array(x, dtype=dtype)


def run_checked(programs, V_ref, V_def, F):
    """`program(V_ref, V_def, F)` (of `_mesh_strain._checked_program`: `programs` for device and
    for NumPy inputs) on the prepared inputs: its output, or the error its flags name; NumPy
    inputs also get the rounding warning."""
    *args, host = _prepare(V_ref, V_def, F)
    program = programs[host]
    out, flags, stats = program(*args)
    if host:
        stats = np.asarray(stats, dtype=np.float64)
        dtype = args[0].dtype
        size = stats[0]
        if np.isfinite(size) and size > 0 and not SAFE_EXTENT[0] <= size <= SAFE_EXTENT[1] and not lossy(V_ref, dtype):
            # an extent whose float32 products overflow: scale both by a power of 4 and run again
            V_ref, V_def = prepare_pair(V_ref, V_def, dtype)
            args = [_to_device(V_ref, dtype), _to_device(V_def, dtype), args[2]]
            out, flags, stats = program(*args)
            stats = np.asarray(stats, dtype=np.float64)
        if not np.asarray(flags).any():
            _warn_rounding(args, stats, dtype)

    def explain():  # the NumPy checks name the offending vertices and faces
        F_np = np.asarray(args[2])
        check_mesh(np.asarray(args[0]), F_np, "V_ref", "F")
        check_mesh(np.asarray(args[1]), F_np, "V_def", "F")

    return raise_or_error_if(out, flags, MESSAGES, explain)


def _warn_rounding(args, stats, dtype):
    """`PrecisionWarning` for each mesh whose coordinates, as the program saw them, round to
    a strain error above `WARN_STRAIN_ERROR`: an extent out of range (from the program), or
    `rounding_strain_error` when the program found a short edge."""
    for k, name in enumerate(("V_ref", "V_def")):
        err = rounding_error_from(stats[k], 0.0, np.inf, dtype)
        if np.isfinite(err) and stats[2 + k]:
            err = rounding_strain_error(np.asarray(args[k]), np.asarray(args[2]), dtype)
        if err > WARN_STRAIN_ERROR:
            warnings.warn(precision_message(name, err, dtype), PrecisionWarning, stacklevel=4)
