"""A Dask `LocalCluster` of two single-threaded workers and its client, for the Dask tests."""

import contextlib

import pytest


@contextlib.contextmanager
def local_client(processes: bool):
    """`distributed.Client` of a 2-worker `LocalCluster` (`processes=False`: threads, quick);
    the test is skipped without `distributed`."""
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=processes, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        yield client
