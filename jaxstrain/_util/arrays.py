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


def padded_length(n: int, steps: int = 2) -> int:
    """`n` rounded up to the next length `ceil(2^(k/steps))` (`steps=2`: 8, 12, 16, 23, 32, 46,
    64, ..., steps of at most 41%, lengths up to 8 kept; `steps=1`: powers of 2). Arrays whose
    length depends on the data (a point locator's candidate lists) are padded to it, so that
    similar meshes (frames of one template, an object meshed twice) give arrays of one shape
    and a compiled program that takes them is reused, not compiled again for each mesh (a new
    LV frame cost 2 s of compiles with a warm cache). With steps of 19% the six bundled LV
    frames gave three shapes; with these (powers of 2 for the few candidate slots of a query),
    one."""
    n = int(n)
    if steps == 1:
        return 1 << max(0, n - 1).bit_length()
    if n <= 8:
        return n
    k = int(np.ceil(steps * np.log2(n)))
    while int(np.ceil(2.0 ** (k / steps))) < n:  # rounding of log2
        k += 1
    while int(np.ceil(2.0 ** ((k - 1) / steps))) >= n:
        k -= 1
    return int(np.ceil(2.0 ** (k / steps)))


def pad_rows(x: np.ndarray, n: int, fill=None) -> np.ndarray:
    """`x` with rows appended up to `n` rows: copies of `fill` (default: `x`'s first row)."""
    x = np.asarray(x)
    if len(x) >= n:
        return x
    row = x[:1] if fill is None else np.broadcast_to(np.asarray(fill, x.dtype), (1,) + x.shape[1:])
    return np.concatenate([x, np.repeat(row, n - len(x), axis=0)])
