"""Dask futures gathered in order with a progress bar (the similarity matrix's chunks, a track's
frames)."""

from __future__ import annotations

import jax


def submit(client, fn, *args):
    """`client.submit` of `fn(*args)` as a task of its own key (`pure=False`), run on the worker
    in this process's precision (`jax_enable_x64` as it is here)."""
    return client.submit(_in_precision, fn, bool(jax.config.jax_enable_x64), *args, pure=False)


def _in_precision(fn, x64: bool, *args):
    """A Dask task: `fn(*args)` on the worker's own JAX devices, in the client's precision."""
    with jax.enable_x64(x64):
        return fn(*args)


def gather(client, futures, weights, bar, also=()):
    """The results of `futures` in their order; `bar` (tqdm or `None`) advances by `weights[k]`
    as future k finishes. Then this call's futures and `also` (e.g. its scattered data) are
    cancelled: only its own keys (`pure=False` tasks, unhashed data), which frees the workers'
    memory now."""
    from distributed import as_completed

    position = {f.key: k for k, f in enumerate(futures)}
    try:
        for fut in as_completed(futures):
            if bar is not None:
                bar.update(weights[position[fut.key]])
        return client.gather(futures)
    finally:
        client.cancel(futures)
        for f in also:
            client.cancel(f)
