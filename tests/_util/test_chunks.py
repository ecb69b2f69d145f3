"""Chunked evaluation: the same values and gradients as one call, for batches that do not divide."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain import shapes
from jaxstrain._util.chunks import map_chunked


def _fn(x, y):
    return {"sum": jnp.sin(x[:, 0]) * y, "outer": x[:, :, None] * y[:, None, None]}


@pytest.mark.parametrize("n", [1, 32, 33, 37, 64, 101])
def test_map_chunked_equals_one_call(n):
    """Above 8 chunks the batch is split (with padding when it does not divide)."""
    rng = np.random.default_rng(n)
    x, y = jnp.asarray(rng.normal(size=(n, 3))), jnp.asarray(rng.normal(size=n))
    got, want = map_chunked(_fn, x, y, chunk=4), _fn(x, y)
    for k in want:
        assert got[k].shape == want[k].shape
        np.testing.assert_allclose(got[k], want[k], rtol=1e-6)


def test_map_chunked_gradient_ignores_padding():
    x = jnp.linspace(0.0, 1.0, 111).reshape(37, 3)
    y = jnp.arange(37.0)

    def loss(x, chunk):
        return jnp.sum(map_chunked(_fn, x, y, chunk=chunk)["sum"] ** 2)

    np.testing.assert_allclose(jax.grad(loss)(x, 4), jax.grad(loss)(x, 100), rtol=1e-6)


def test_paper_strain_in_chunks_equals_strain_in_one_call(monkeypatch):
    """The paper evaluator over a batch of more than 8 chunks (with a remainder) gives the
    values of one call, with a per-point radius."""
    method = "paper"
    import jaxstrain._util.chunks as chunks

    ref = shapes.cylinder(1.0, 2.0)
    dfm = shapes.skewed(shapes.cylinder(1.2, 1.8), 0.08, 0.05)
    rng = np.random.default_rng(0)
    st = jnp.asarray(np.stack([rng.uniform(0, 1, 77), rng.uniform(0.05, 0.95, 77)], -1).reshape(7, 11, 2))
    radius = jnp.asarray(rng.uniform(0.01, 0.02, (7, 11)))
    whole = js.strain(ref, dfm, st, method, radius=radius)
    monkeypatch.setattr(chunks, "CHUNK", 8)  # 77 points: 10 chunks, 3 padded
    jax.clear_caches()
    parts = js.strain(ref, dfm, st, method, radius=radius)
    jax.clear_caches()
    for name in ("F", "E1", "E2", "dir1_def", "frame_def"):
        np.testing.assert_allclose(getattr(parts, name), getattr(whole, name), rtol=1e-5, atol=1e-6)


def test_mesh_strain_in_chunks_equals_one_call(monkeypatch):
    """Per-face strain split into chunks of faces (with a remainder) gives the same values."""
    import jaxstrain._strain._mesh_strain as ms
    from tests.mesh_fixtures import heart

    V0, F = heart(0)
    V8, _ = heart(8)
    whole = js.mesh_strain(V0, V8, F)
    E1, E2 = js.mesh_principal_strains(V0, V8, F)
    monkeypatch.setattr(ms, "MESH_CHUNK", 37)
    jax.clear_caches()
    try:
        assert F.shape[0] > 8 * 37 and F.shape[0] % 37
        parts = js.mesh_strain(V0, V8, F)
        P1, P2 = js.mesh_principal_strains(V0, V8, F)
    finally:
        jax.clear_caches()
    for name in ("F", "E1", "E2", "J"):
        np.testing.assert_allclose(getattr(parts, name), getattr(whole, name), rtol=1e-5, atol=1e-6)
    # principal directions near isotropic strain amplify rounding (two programs fuse differently:
    # measured up to 4e-6 in float32, on 3 of 9216 components)
    for name in ("dir1", "dir2_def"):
        np.testing.assert_allclose(getattr(parts, name), getattr(whole, name), rtol=0, atol=2e-5)
    np.testing.assert_allclose(P1, E1, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(P2, E2, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("threads", [2, 3])
def test_split_over_threads_equals_one_call(threads, monkeypatch):
    import jaxstrain._util.chunks as chunks

    monkeypatch.setattr(chunks, "PARALLEL_MIN", 8)
    rng = np.random.default_rng(threads)
    x, y = jnp.asarray(rng.normal(size=(31, 3))), jnp.asarray(rng.normal(size=31))
    got, want = chunks.split_over_threads(_fn, x, y, threads=threads), _fn(x, y)
    for k in want:
        assert got[k].shape == want[k].shape
        np.testing.assert_allclose(got[k], want[k], rtol=1e-6)
    # traced: one call (threads cannot run a trace)
    traced = jax.jit(lambda x, y: chunks.split_over_threads(_fn, x, y, threads=threads)["sum"])(x, y)
    np.testing.assert_allclose(traced, want["sum"], rtol=1e-6)


def test_paper_strain_and_strain_from_points_in_threads_equal_one_call(monkeypatch):
    import jaxstrain._util.chunks as chunks

    monkeypatch.setenv("JAXSTRAIN_PAPER_KERNEL", "jax")  # the JAX formulation is what splits
    ref = shapes.cylinder(1.0, 2.0)
    dfm = shapes.skewed(shapes.cylinder(1.2, 1.8), 0.08, 0.05)
    rng = np.random.default_rng(1)
    st = jnp.asarray(np.stack([rng.uniform(0, 1, 45), rng.uniform(0.05, 0.95, 45)], -1).reshape(5, 9, 2))
    whole = js.strain(ref, dfm, st, "paper", radius=0.02)
    pts = js.sample_circle(ref, dfm, st, radius=0.02)
    whole_pts = js.strain_from_points(*pts, method="paper")
    monkeypatch.setattr(chunks, "PARALLEL_MIN", 4)
    monkeypatch.setattr(chunks, "usable_cores", lambda: 2)
    parts = js.strain(ref, dfm, st, "paper", radius=0.02)
    parts_pts = js.strain_from_points(*pts, method="paper")
    for name in ("F", "E1", "E2", "dir1_def", "frame_ref"):
        assert getattr(parts, name).shape == getattr(whole, name).shape
        np.testing.assert_allclose(getattr(parts, name), getattr(whole, name), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(getattr(parts_pts, name), getattr(whole_pts, name), rtol=1e-5, atol=1e-6)
