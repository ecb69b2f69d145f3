"""Running many pair distances: chunks of pairs, vmapped, sharded over local devices or sent to Dask.

Every chunk has the same number of pairs (the last one is padded by repeating
its last pair), so one program is compiled per process and the local and the
Dask paths compute bit-identical values on identical hardware.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._surfaces._gridsurface import GridSurface
from .._util.arrays import device_array
from ._plan import map_pairs, pair_distance


def _batch_impl(ref_points, def_points, cons, plan, sequential: bool):
    """Distances of a chunk of pairs (`map_pairs`: `lax.map` on CPU, `vmap` on accelerators;
    `sequential` is chosen by the platform of the devices the chunk runs on)."""
    periodic = plan.periodic_s

    def one(pq):
        return pair_distance(GridSurface(pq[0], periodic), GridSurface(pq[1], periodic), cons, plan)

    return map_pairs(one, (ref_points, def_points), sequential)


_batch = eqx.filter_jit(_batch_impl)
_sharded_cache: dict = {}


def _sharded(plan, devices):
    """`_batch` with the pair axis split over `devices` (one vmapped slice per device)."""
    key = (plan, tuple(d.id for d in devices), devices[0].platform)
    fn = _sharded_cache.get(key)
    if fn is None:
        P = jax.sharding.PartitionSpec
        mesh = jax.sharding.Mesh(np.asarray(devices), ("pairs",))
        body = jax.shard_map(
            lambda p, q, c: _batch_impl(p, q, c, plan, devices[0].platform == "cpu"),
            mesh=mesh,
            in_specs=(P("pairs"), P("pairs"), P()),
            out_specs=P("pairs"),
            check_vma=False,
        )
        fn = _sharded_cache[key] = jax.jit(body)
    return fn


def _resolve_devices(devices):
    if devices is None:
        devices = jax.local_devices()
    devices = list(devices)
    if not devices or not all(isinstance(d, jax.Device) for d in devices):
        raise ValueError(f"devices must be a non-empty list of jax.Device, got {devices!r}")
    return devices


def default_chunk_size(devices) -> int:
    """Pairs per chunk: 16 per CPU device (a vmapped loop runs until its slowest pair), 256 per accelerator."""
    per = 16 if devices[0] is None or devices[0].platform == "cpu" else 256
    return per * len(devices)


def _check_chunk_size(chunk_size, devices) -> int:
    if chunk_size is None:
        return default_chunk_size(devices)
    if (
        not isinstance(chunk_size, (int, np.integer))
        or isinstance(chunk_size, bool)
        or chunk_size < 1
    ):
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    n = len(devices)
    return int(math.ceil(chunk_size / n) * n)  # a multiple of the device count


def _padded(index: np.ndarray, size: int) -> np.ndarray:
    if len(index) == size:
        return index
    return np.concatenate([index, np.full(size - len(index), index[-1], index.dtype)])


def run_chunk(pool, ref_idx, def_idx, cons, plan, devices=None):
    """Distances for one chunk of pairs `pool[ref_idx[k]] -> pool[def_idx[k]]` (NumPy in and out).

    **Returns:** `(distance, result, iterations)` NumPy arrays, one entry per pair.
    """
    devices = _resolve_devices(devices)
    dtype = jnp.result_type(float)
    cons = jax.tree.map(
        lambda x: device_array(x, dtype if jnp.issubdtype(x.dtype, jnp.floating) else None), cons
    )
    p = np.asarray(pool[ref_idx], dtype)
    q = np.asarray(pool[def_idx], dtype)
    if len(devices) > 1:
        out = _sharded(plan, devices)(p, q, cons)
    else:
        p, q = jax.device_put((p, q), devices[0])
        out = _batch(p, q, cons, plan, devices[0].platform == "cpu")
    return tuple(np.asarray(o) for o in out)


def run_pairs(
    pool,
    ref_idx,
    def_idx,
    cons,
    plan,
    *,
    chunk_size=None,
    progress=False,
    client=None,
    devices=None,
):
    """Distances for all pairs `pool[ref_idx[k]] -> pool[def_idx[k]]`, in chunks.

    **Arguments:** `pool` (N, ms, mt, 3) sample points of every shape; `ref_idx`,
    `def_idx` (k,) indices into it; `cons`, `plan` from `make_plan`;
    `chunk_size`, `progress`, `client`, `devices` as in `similarity_matrix`.

    **Returns:** `(distance, result, iterations)`, NumPy arrays of length k.
    """
    pool = np.asarray(pool)
    ref_idx, def_idx = np.asarray(ref_idx, np.int64), np.asarray(def_idx, np.int64)
    total = len(ref_idx)
    out = (np.zeros(0), np.zeros(0, np.int64), np.zeros(0, np.int64))
    if total == 0:
        return out
    if client is None:
        devices = _resolve_devices(devices)
        size = _check_chunk_size(chunk_size, devices)
    else:
        if devices is not None:
            raise ValueError(
                "devices= applies to the local path; Dask workers use their own devices"
            )
        size = _check_chunk_size(chunk_size, [None])  # default: 16 pairs per task
    cons_np = jax.tree.map(np.asarray, cons)
    return run_chunked(
        ref_idx,
        def_idx,
        size,
        lambda r, d: run_chunk(pool, r, d, cons, plan, devices),
        progress=progress,
        client=client,
        pool=pool,
        task=(run_chunk, (cons_np, plan)),
        pad=True,
    )


def run_chunked(ref_idx, def_idx, size, local, *, progress, client, pool, task, pad):
    """Pairs `ref_idx[k] -> def_idx[k]` in chunks of `size`: `local(r, d)` for each chunk on this
    machine, or (`client=`) one Dask task `task[0](pool, r, d, *task[1])` per chunk (in this
    process's precision), `pool` scattered to the workers once. `pad`: the last chunk is padded
    to `size` (one program).

    **Returns:** the chunks' result tuples, concatenated entry by entry (length of `ref_idx`).
    """
    total = len(ref_idx)
    starts = list(range(0, total, size))
    take = _padded if pad else (lambda index, size: index)
    chunks = [
        (take(ref_idx[a : a + size], size), take(def_idx[a : a + size], size)) for a in starts
    ]
    counts = [min(size, total - a) for a in starts]
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, desc="similarity", unit="pair")
    try:
        if client is None:
            results = []
            for (r, d), n in zip(chunks, counts, strict=True):
                results.append(local(r, d))
                if bar is not None:
                    bar.update(n)
        else:
            results = _run_dask(client, pool, chunks, counts, task, bar)
    finally:
        if bar is not None:
            bar.close()
    return tuple(
        np.concatenate([res[k][:n] for res, n in zip(results, counts, strict=True)])
        for k in range(len(results[0]))
    )


def _run_dask(client, pool, chunks, counts, task, bar):
    from .._util.tasks import gather, submit

    fn, args = task
    # hash=False: a key of its own. A content-hashed key is shared with any other scatter of
    # the same array (an earlier or concurrent call, the user's own); cancelling it below
    # then cancelled theirs too and their tasks failed ("lost dependencies", FutureCancelledError).
    # In a list: a list given alone is scattered element by element
    (pool_f,) = client.scatter([pool], broadcast=True, hash=False)
    futures = [submit(client, fn, pool_f, r, d, *args) for r, d in chunks]
    return gather(client, futures, counts, bar, also=(pool_f,))
