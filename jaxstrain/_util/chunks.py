"""Evaluate a pointwise function over a large batch in cache-sized chunks.

XLA CPU materialises every unfused intermediate as a full-batch array. For the
paper evaluator that is hundreds of arrays per point batch (per-face strain: 18
gathers); at 10^6 points each lives in main memory, and both became memory bound
(measured: `paper` 0.44 M points/s on one core unchunked, 1.85 M/s in chunks of
2048; on 2 cores 0.49 -> 1.26 M/s, sampling included). `map_chunked` runs the
function on chunks with `lax.map`, so the intermediates of one chunk stay in cache.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
from jax import lax

CHUNK = 8192  # points per chunk (best of 2048..32768 for the paper evaluator on 2 cores: XLA
#               still splits a chunk's loops over the threads)


def map_chunked(fn, *arrays, chunk: int | None = None):
    """`fn(*arrays)` for arrays sharing a leading batch axis of length N, computed chunk by chunk.

    `fn` must act pointwise along the leading axis (row i of the result depends
    only on row i of the inputs). Batches of at most `8 * chunk` rows run in one
    call (below that the loop costs more than the cache misses it saves: measured
    on 10^4 faces). Larger ones are padded to a whole number of chunks by repeating the
    last row (so the padding is valid input), mapped with `lax.map`, and the
    padding is dropped. Differentiable and jit/vmap friendly.
    """
    chunk = CHUNK if chunk is None else chunk
    n = arrays[0].shape[0]
    if n <= 8 * chunk:
        return fn(*arrays)
    m, padded = _pad_rows(arrays, chunk)
    out = lax.map(lambda xs: fn(*xs), tuple(x.reshape((m, chunk) + x.shape[1:]) for x in padded))
    return jax.tree.map(lambda y: y.reshape((m * chunk,) + y.shape[2:])[:n], out)


def _pad_rows(arrays, size: int):
    """`(m, padded)`: the arrays' rows padded to `m * size` (the smallest whole number of
    `size`-row parts) by repeating the last row, so the padding is valid input."""
    n = arrays[0].shape[0]
    m = -(-n // size)
    pad = m * size - n
    if not pad:
        return m, tuple(arrays)
    return m, tuple(jnp.concatenate([x, jnp.broadcast_to(x[-1:], (pad,) + x.shape[1:])]) for x in arrays)


PARALLEL_MIN = 1 << 16  # rows: below this one call (threads do not pay off)
_pool, _pool_size = None, 0


def _forget_pool():  # a forked child has the pool object but not its threads
    global _pool, _pool_size
    _pool, _pool_size = None, 0


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def thread_pool(size: int):
    """The library's thread pool, grown to at least `size` threads (created on first use)."""
    global _pool, _pool_size
    if _pool is None or _pool_size < size:
        import concurrent.futures

        _pool, _pool_size = concurrent.futures.ThreadPoolExecutor(size, thread_name_prefix="jaxstrain"), size
    return _pool


def usable_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def split_over_threads(fn, *arrays, threads: int | None = None):
    """`fn(*arrays)` for concrete arrays sharing a leading axis, as equal parts run at once.

    A chunked program (`map_chunked`) runs its chunks one after another, and XLA uses
    little more than one core for each (measured for the paper evaluator on 2 cores:
    1.45 M points/s in one call, 2.2 M/s as two halves from two Python threads; XLA
    releases the GIL while it runs). With `threads` (default: the usable cores) of at
    least 2 and at least `PARALLEL_MIN` rows, the rows are split into that many equal
    parts (the last padded by repeating the last row, so one program serves all),
    `fn` runs on each from a thread pool, and the results are concatenated. Under a
    trace (`jit`, `grad`, `vmap`) or for small batches it is one call of `fn`.
    """
    n = arrays[0].shape[0]
    t = usable_cores() if threads is None else threads
    if t < 2 or n < PARALLEL_MIN or any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(arrays)):
        return fn(*arrays)
    m, padded = _pad_rows(arrays, -(-n // t))  # m <= t parts of equal length
    size = padded[0].shape[0] // m
    pool = thread_pool(m)
    futures = [
        pool.submit(lambda i=i: jax.block_until_ready(fn(*(x[i * size:(i + 1) * size] for x in padded))))
        for i in range(m)
    ]
    outs = [f.result() for f in futures]
    return jax.tree.map(lambda *ys: jnp.concatenate(ys)[:n], *outs)
