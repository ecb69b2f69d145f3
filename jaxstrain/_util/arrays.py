"""Host values onto the device without a compiled program.

`jnp.asarray(x, dtype)` with a NumPy array `x` of another dtype (int64 -> int32, float64 ->
float32) converts it on the device with a jitted `convert_element_type`, one program per shape;
`jnp.arange` is a jitted `iota`, and even `jnp.asarray(x)` of a NumPy array is a jitted `stage`
(jax 0.10). In a long-lived process that costs nothing after the first
call, but a command-line run pays each one again: a trace, a lowering and a read from the
compilation cache, 5-15 ms each (measured: about 40 of them in one `jaxstrain relax --holes cap`
on the LV frames). These helpers convert host values with NumPy and copy the result with
`jax.device_put`, which compiles nothing.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def device_array(x, dtype=None) -> jax.Array:
    """`jnp.asarray(x, dtype)`, converting NumPy arrays and NumPy scalars on the host; everything
    else (JAX arrays, tracers, Python scalars and lists) goes to `jnp.asarray` as it is."""
    if not isinstance(x, (np.ndarray, np.generic)) or isinstance(x, np.ma.MaskedArray):
        return jnp.asarray(x, dtype)
    a = np.asarray(x)
    target = jax.dtypes.canonicalize_dtype(a.dtype if dtype is None else jnp.dtype(dtype))
    return jax.device_put(a.astype(target, copy=False))


def device_arange(n: int, dtype=jnp.int32) -> jax.Array:
    """`jnp.arange(n, dtype=dtype)` built on the host."""
    return device_array(np.arange(int(n)), dtype)
