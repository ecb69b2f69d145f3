"""similarity_matrix beyond one device: a Dask LocalCluster and several JAX devices in one process."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import jaxstrain
from jaxstrain import shapes
from tests.similarity._dask import local_client

GRID = (8, 5)
KW = dict(grid=GRID, max_iterations=40, chunk_size=4)


def _family():
    cyl = shapes.cylinder(1.0, 2.0)
    return [cyl, shapes.skewed(cyl, 0.05, 0.03), shapes.cylinder(1.1, 2.0)]


@pytest.mark.slow  # measured 99 s on the shared 2-core machine (cluster start + a compile per worker)
def test_dask_local_cluster_matches_local():
    pytest.importorskip("distributed")
    family = _family()
    local, info_local = jaxstrain.similarity_matrix(family, return_info=True, **KW)
    with local_client(processes=True) as client:
        remote, info_remote = jaxstrain.similarity_matrix(
            family, client=client, return_info=True, **KW
        )
        assert len(client.scheduler_info()["workers"]) == 2
    # same chunks, same program: bit-identical
    np.testing.assert_array_equal(remote, local)
    np.testing.assert_array_equal(info_remote["iterations"], info_local["iterations"])
    assert remote[0, 2] > 1e-3


def test_dask_repeated_and_concurrent_calls_on_one_client():
    """Each call scatters under its own key: a second call, two calls at once and the user's
    own scattered copy of the same data all survive a call's clean-up (threads, so it is quick)."""
    pytest.importorskip("distributed")
    from concurrent.futures import ThreadPoolExecutor

    from jaxstrain._similarity._pairs import as_grid_surfaces

    family = _family()
    local = jaxstrain.similarity_matrix(family, **KW)
    with local_client(processes=False) as client:
        mine = client.scatter(np.asarray(as_grid_surfaces(family, GRID).points), broadcast=True)
        for _ in range(2):
            np.testing.assert_array_equal(
                jaxstrain.similarity_matrix(family, client=client, **KW), local
            )
        with ThreadPoolExecutor(2) as pool:
            both = list(
                pool.map(lambda kw: jaxstrain.similarity_matrix(family, client=client, **kw), [KW] * 2)
            )
        for D in both:
            np.testing.assert_array_equal(D, local)
        assert mine.status == "finished"


def test_dask_rejects_devices():
    # the check comes before the client is used
    with pytest.raises(ValueError, match="devices"):
        jaxstrain.similarity_matrix(_family(), client=object(), devices=[object()], **KW)


SCRIPT = textwrap.dedent(
    """
    import json, jax, numpy as np, jaxstrain
    from jaxstrain import shapes
    assert len(jax.devices()) == 2, jax.devices()
    cyl = shapes.cylinder(1.0, 2.0)
    family = [cyl, shapes.skewed(cyl, 0.05, 0.03), shapes.cylinder(1.1, 2.0)]
    kw = dict(grid=(8, 5), max_iterations=40, chunk_size=4)
    both = jaxstrain.similarity_matrix(family, **kw)
    one = jaxstrain.similarity_matrix(family, devices=jax.devices()[:1], **kw)
    print(json.dumps({"both": both.tolist(), "one": one.tolist()}))
    """
)


@pytest.mark.slow  # measured 138 s on the shared 2-core machine (fresh process, two compiles)
def test_sharded_over_two_host_devices():
    env = dict(
        os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu"
    )
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    both, one = np.asarray(res["both"]), np.asarray(res["one"])
    # each device runs half the chunk: equal to rounding (copies converge to noise ~1e-10)
    np.testing.assert_allclose(both, one, rtol=1e-5, atol=1e-9)
    assert both[0, 2] > 1e-3
