"""The paper evaluator (`_paper.paper_F`) as one compiled CPU loop (numba), for speed.

XLA CPU runs `paper_F` as hundreds of separate loops over a batch (measured: ~620
loop fusions per chunk of points, one per unfused group of its thousands of scalar
operations a point), and the launches and the in-cache traffic of those loops, not
the arithmetic, set its speed (1.3-1.9 M points/s on 2 cores). Here the same
arithmetic in the input's precision (one difference of order: the normalisation
against under/overflow is applied to the moments and sums instead of the edges),
so the two agree to rounding (tested), runs on blocks of `LANES` points in a
per-thread scratch array: every step is one loop over the block's points that
LLVM vectorises, and the block stays in cache. Large batches are split over the
usable cores (numba releases the GIL).

The loops are in `_paper_loops` (numba, imported and compiled on first use; cached on
disk after). It serves concrete arrays only (`host_paper_F`: NumPy in, NumPy out): under a
JAX trace (`jit`, `grad`, `vmap`) the callers use the JAX `paper_F`, which is
differentiable. A `jax.pure_callback` was measured and rejected: it copies
every input into a new array (110 ms of 210 at 10^6 points) and, run from
XLA's thread, loses a `jax.enable_x64` context (float64 inputs arrived as
float32). Without numba, or with `JAXSTRAIN_PAPER_KERNEL=jax` in the
environment, `available()` is false and the JAX `paper_F` runs everywhere.
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np

from .._util.chunks import thread_pool, usable_cores
from ._paper import NEWTON, REALIGNMENTS

_HAS_NUMBA = importlib.util.find_spec("numba") is not None  # a dependency; the fallback is documented

PARALLEL_MIN = 2048  # rows per thread at least (measured, 2 cores: 10^4 rows 2.55 -> 1.53 ms on two;
#                     1024 rows on two threads 0.13 ms slower than on one)


def available() -> bool:
    """Whether the compiled loop is used (numba importable, not switched off by
    `JAXSTRAIN_PAPER_KERNEL=jax`); read at each call."""
    return _HAS_NUMBA and os.environ.get("JAXSTRAIN_PAPER_KERNEL", "numba") != "jax"


def _run_rows(arrays, out, newton):
    """Fill `out` (N, 2, 2) over all rows, split over the usable cores for large N."""
    from ._paper_loops import _paper_F_rows  # numba: imported (and compiled) on first use

    n = out.shape[0]
    dt = out.dtype.type
    args = (*arrays, REALIGNMENTS, newton, out)
    consts = dt(1), dt(0.5), dt(0), dt(1 / arrays[1].shape[1])
    parts = min(usable_cores(), max(1, n // PARALLEL_MIN))
    if parts < 2:
        _paper_F_rows(*args, 0, n, *consts)
        return
    bounds = [n * j // parts for j in range(parts + 1)]
    pool = thread_pool(parts)
    futures = [pool.submit(_paper_F_rows, *args, lo, hi, *consts) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
    for f in futures:
        f.result()


ALIGN = 64  # bytes: XLA CPU can use a host buffer in place when it is aligned to this


def aligned_empty(shape, dtype) -> np.ndarray:
    """`np.empty(shape, dtype)` starting on an `ALIGN`-byte boundary."""
    dtype = np.dtype(dtype)
    size = int(np.prod(shape)) * dtype.itemsize
    buf = np.empty(size + ALIGN, np.uint8)
    off = (-buf.ctypes.data) % ALIGN
    return buf[off:off + size].view(dtype).reshape(shape)


def aliased_device_array(x: np.ndarray, dtype):
    """A JAX array of `x` (a fresh NumPy result of this module, not used again) in `dtype`.

    An aligned array of the right dtype becomes a JAX CPU array in place
    (`jax.device_put(..., may_alias=True)`: no copy, it keeps `x` alive); anything else
    is copied.
    """
    import jax

    if x.dtype == np.dtype(dtype) and x.ctypes.data % ALIGN == 0 and x.flags.c_contiguous:
        return jax.device_put(x, may_alias=True)
    from .._util.arrays import device_array

    return device_array(x, dtype)


def host_paper_F(p, q, pt, qt, B, Bt):
    """`paper_F(q - p, qt - pt, B, Bt)` by the compiled loop: NumPy in, NumPy out.

    Centres `p`, `pt` (..., 3), samples `q`, `qt` (..., K, 3), frames `B`, `Bt`
    (..., 3, 2) of any common leading batch shape (concrete arrays: not under a
    JAX trace); returns `F` (..., 2, 2), reference -> deformed, in their common
    precision (at least float32).
    """
    dtype = np.result_type(*(np.asarray(x).dtype for x in (p, q, pt, qt, B, Bt)), np.float32)
    batch, K = p.shape[:-1], q.shape[-2]
    arrays = [
        np.ascontiguousarray(np.asarray(x, dtype).reshape((-1,) + tail))
        for x, tail in ((p, (3,)), (q, (K, 3)), (pt, (3,)), (qt, (K, 3)), (B, (3, 2)), (Bt, (3, 2)))
    ]
    out = aligned_empty((arrays[0].shape[0], 2, 2), dtype)  # aliased_device_array can take it without a copy
    _run_rows(arrays, out, NEWTON.get(np.dtype(dtype).itemsize, 5))
    return out.reshape(batch + (2, 2))
