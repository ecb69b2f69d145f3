"""The compiled paper evaluator (`_paper_kernel`): the same numbers as the JAX `paper_F`,
at every batch size (blocks of LANES points, the split over threads), in both precisions;
the public functions use it on concrete inputs and fall back to JAX under a trace."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain import shapes
from jaxstrain._strain import _evaluate, _paper_kernel
from jaxstrain._strain._paper import paper_F
from tests.conftest import tol

pytestmark = pytest.mark.skipif(not _paper_kernel.available(), reason="numba not installed")


def _frames(rng, n):
    Q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    return Q * np.sign(np.linalg.det(Q))[:, None, None]


def _points(rng, n, K, stretch=0.4, noise=0.02):
    """Centres, samples on a noisy circle around them, their images under a random rotation,
    in-plane stretch and bending, and the tangent frames."""
    R, Rt = _frames(rng, n), _frames(rng, n)
    B, Bt = R[..., :2], Rt[..., :2]
    ang = 2 * np.pi * np.arange(K) / K
    x = np.stack([np.cos(ang), np.sin(ang)], -1)[None] + noise * rng.normal(size=(n, K, 2))
    r = 10.0 ** rng.uniform(-3, 1, size=(n, 1, 1))  # radii over four decades
    F = np.eye(2) + stretch * rng.uniform(-1, 1, size=(n, 2, 2))
    F[np.linalg.det(F) < 0.3] = np.eye(2)
    z = 0.1 * np.sum(x * x, -1, keepdims=True)  # curvature: out of the tangent plane
    p, pt = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    q = p[:, None] + r * (np.einsum("nij,nkj->nki", B, x) + z * R[:, None, :, 2])
    y = np.einsum("nij,nkj->nki", F, x)
    qt = pt[:, None] + r * (np.einsum("nij,nkj->nki", Bt, y) + 0.5 * z * Rt[:, None, :, 2])
    return p, q, pt, qt, B, Bt


def _jax_F(p, q, pt, qt, B, Bt):
    """The JAX `paper_F` in the inputs' precision."""
    with jax.enable_x64(np.result_type(p, q, pt, qt, B, Bt) == np.float64):
        a, b = jnp.asarray(q - p[..., None, :]), jnp.asarray(qt - pt[..., None, :])
        return np.asarray(jax.jit(paper_F)(a, b, jnp.asarray(B), jnp.asarray(Bt)))


@pytest.mark.parametrize("K", [4, 6, 8, 12])
def test_kernel_equals_jax_paper_F(precision, K):
    """Random rotations, stretches up to 1.4, bending and noisy samples, radii 1e-3..10."""
    dtype = np.float32 if precision == "float32" else np.float64
    pts = [x.astype(dtype) for x in _points(np.random.default_rng(K), 300, K)]
    got = _paper_kernel.host_paper_F(*pts)
    assert got.dtype == dtype and got.shape == (300, 2, 2)
    want = _jax_F(*pts)
    np.testing.assert_allclose(got, want, atol=tol(precision, 3e-5, 1e-12))


@pytest.mark.parametrize("n", [1, 63, 64, 65, 200])
def test_kernel_every_block_size_and_thread_split(n, monkeypatch):
    """Partial blocks, and batches split over threads (PARALLEL_MIN lowered), agree with JAX."""
    pts = _points(np.random.default_rng(n), n, 8)
    want = _jax_F(*pts)
    np.testing.assert_allclose(_paper_kernel.host_paper_F(*pts), want, atol=1e-12)
    monkeypatch.setattr(_paper_kernel, "PARALLEL_MIN", 16)
    monkeypatch.setattr(_paper_kernel, "usable_cores", lambda: 3)
    np.testing.assert_allclose(_paper_kernel.host_paper_F(*pts), want, atol=1e-12)


def test_kernel_any_batch_shape_and_mixed_dtypes():
    p, q, pt, qt, B, Bt = _points(np.random.default_rng(1), 12, 8)
    qt32 = qt.astype(np.float32)  # promoted to float64 with the others
    want = _jax_F(p, q, pt, qt32.astype(np.float64), B, Bt).reshape(3, 4, 2, 2)
    got = _paper_kernel.host_paper_F(p.reshape(3, 4, 3), q.reshape(3, 4, 8, 3), pt.reshape(3, 4, 3),
                                     qt32.reshape(3, 4, 8, 3), B.reshape(3, 4, 3, 2), Bt.reshape(3, 4, 3, 2))
    assert got.shape == (3, 4, 2, 2) and got.dtype == np.float64
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_kernel_degenerate_inputs_match_jax():
    """Collapsed deformed samples, coincident reference samples, NaN: the same outputs as JAX."""
    p, q, pt, qt, B, Bt = _points(np.random.default_rng(2), 3, 8)
    qt[0] = pt[0]  # the deformed circle collapses to its centre
    q[1] = p[1]  # so does the reference one
    q[2, 3, 1] = np.nan
    got, want = _paper_kernel.host_paper_F(p, q, pt, qt, B, Bt), _jax_F(p, q, pt, qt, B, Bt)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(np.nan_to_num(got), np.nan_to_num(want), atol=1e-12)


@pytest.fixture
def cylinder_pair():
    return shapes.cylinder(radius=1.0, length=2.0), shapes.cylinder(radius=1.3, length=2.4)


def test_public_functions_use_the_kernel_and_agree_with_jax(cylinder_pair, monkeypatch, precision):
    ref, dfm = cylinder_pair
    st = np.stack(np.meshgrid(np.linspace(0.05, 0.95, 7), np.linspace(0.1, 0.9, 5)), -1)
    calls = []
    real = _paper_kernel.host_paper_F
    monkeypatch.setattr(_evaluate, "host_paper_F", lambda *a: calls.append(1) or real(*a))
    fast = js.strain(ref, dfm, st, "paper")
    pts = js.sample_circle(ref, dfm, st)
    fast_pts = js.strain_from_points(*pts, method="paper")
    assert len(calls) == 2
    monkeypatch.setenv("JAXSTRAIN_PAPER_KERNEL", "jax")
    assert not _paper_kernel.available()
    slow, slow_pts = js.strain(ref, dfm, st, "paper"), js.strain_from_points(*pts, method="paper")
    assert len(calls) == 2
    for a, b in ((fast, slow), (fast_pts, slow_pts)):
        assert a.shape == (5, 7) and a.E1.dtype == b.E1.dtype
        for name, x in a.as_dict().items():
            np.testing.assert_allclose(x, getattr(b, name), atol=tol(precision, 2e-5, 1e-12), err_msg=name)
    np.testing.assert_allclose(fast.E1, (1.3**2 - 1) / 2, atol=tol(precision, 1e-4, 1e-4))


def test_traced_calls_use_jax_and_differentiate(cylinder_pair, monkeypatch):
    """Under jit/grad the JAX formulation runs (the kernel is not traceable); same values."""
    ref, dfm = cylinder_pair
    monkeypatch.setattr(_evaluate, "host_paper_F", lambda *a: pytest.fail("kernel called under a trace"))
    st = jnp.array([[0.3, 0.4], [0.6, 0.5]])
    jitted = jax.jit(lambda s: js.strain(ref, dfm, s, "paper").E1)(st)
    g = jax.grad(lambda s: jnp.sum(js.strain(ref, dfm, s, "paper").energy))(st)
    assert np.all(np.isfinite(g))
    monkeypatch.undo()
    np.testing.assert_allclose(jitted, js.strain(ref, dfm, st, "paper").E1, atol=2e-5)


def test_surface_closing_over_a_traced_parameter_uses_jax():
    """A shape parameter traced inside a surface's function (not a leaf of the surface) is
    found from the sample points: jit and grad run the JAX formulation."""
    st = jnp.array([[0.3, 0.4], [0.6, 0.5], [0.1, 0.8]])

    def energy(R):
        return jnp.sum(js.strain(shapes.cylinder(1.0, 2.0), shapes.cylinder(R, 2.0), st, "paper").energy)

    eager = energy(1.3)  # concrete: the compiled loop
    np.testing.assert_allclose(jax.jit(energy)(1.3), eager, rtol=1e-5)
    g = jax.grad(energy)(1.3)
    E = (1.3**2 - 1) / 2  # circumferential strain; d(3 E^2)/dR = 6 E R
    np.testing.assert_allclose(g, 6 * E * 1.3, rtol=1e-3)
