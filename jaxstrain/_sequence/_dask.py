"""`track(..., client=)`: the independent relaxations of a sequence as Dask tasks, as
`similarity_matrix(..., client=)` sends its pairs. The direct method's frames are independent
(one task each); the blend's two compositions around the cycle are two chains (one task each);
the other methods are one chain of legs, each leg starting where the previous one ended."""

from __future__ import annotations

# methods whose relaxations `client=` spreads, and what is spread
SPREAD = {"direct": "one task per frame", "blend": "one task per way around the cycle"}


def check_client(client, method: str) -> None:
    """A `client` only for the methods with independent relaxations (`SPREAD`)."""
    if client is not None and method not in SPREAD:
        raise ValueError(
            f"client= spreads independent relaxations over Dask workers; method {method!r} is one "
            "chain of legs (each starts where the previous one ended): use method='direct' (one "
            "task per frame) or 'blend' (one task per way around the cycle), or no client"
        )


def run_tasks(fn, calls, client, bar, weights=None) -> list:
    """`fn(*args)` for each `args` in `calls`, in order: here one after the other, or with
    `client` one Dask task each (results gathered in the order of `calls`). `bar` (tqdm or
    `None`) advances by `weights[k]` (default 1) as call k finishes."""
    weights = [1] * len(calls) if weights is None else list(weights)
    if client is None:
        out = []
        for args, w in zip(calls, weights, strict=True):
            out.append(fn(*args))
            if bar is not None:
                bar.update(w)
        return out
    from .._util.tasks import gather, submit

    futures = [submit(client, fn, *args) for args in calls]
    return gather(client, futures, weights, bar)
