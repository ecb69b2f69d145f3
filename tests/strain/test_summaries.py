"""Summaries of strain over points and time: `area_mean`, `region_means`, `peak`, `strain_rate`."""

import hypothesis.strategies as hst
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings

import jaxstrain as js
from tests.conftest import tol
from tests.strain.test_directional import cylinder_mesh

# the shipped heart cycle: frames 0..24 of a beat, 5, 10 and 14 missing
HEART_FRAMES = np.array([k for k in range(25) if k not in (5, 10, 14)], dtype=float)


def _face_areas(V, F):
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)


# ---------------------------------------------------------------- means


def test_region_means_by_hand():
    values = jnp.asarray([[1.0, 2.0, 3.0, 4.0, np.nan], [0.0, 1.0, np.nan, 5.0, 1.0]])
    areas = jnp.asarray([1.0, 1.0, 2.0, 2.0, 3.0])
    labels = jnp.asarray([0, 1, 1, -1, 2])
    means = js.region_means(values, areas, labels, 4)
    expected = [[1.0, (2 + 6) / 3, np.nan, np.nan], [0.0, 1.0, 1.0, np.nan]]
    np.testing.assert_allclose(means, expected, rtol=1e-6)
    np.testing.assert_allclose(js.region_means(values, areas, labels), np.asarray(expected)[:, :3], rtol=1e-6)
    np.testing.assert_allclose(js.area_mean(values, areas), [(1 + 2 + 6 + 8) / 6, (1 + 10 + 3) / 7], rtol=1e-6)
    assert np.isnan(float(js.area_mean(jnp.full(3, np.nan), jnp.ones(3))))


@settings(max_examples=20, deadline=None)
@given(seed=hst.integers(0, 2**31 - 1))
def test_region_means_equal_a_loop_over_regions(seed):
    rng = np.random.default_rng(seed)
    values = rng.normal(size=(3, 40))
    values[rng.uniform(size=values.shape) < 0.2] = np.nan
    areas = rng.uniform(0.1, 2.0, 40)
    labels = rng.integers(-1, 5, 40)
    means = np.asarray(js.region_means(values, areas, labels, 5))
    for r in range(5):
        for k in range(3):
            keep = (labels == r) & ~np.isnan(values[k])
            want = np.sum(areas[keep] * values[k, keep]) / np.sum(areas[keep]) if keep.any() else np.nan
            np.testing.assert_allclose(means[k, r], want, rtol=1e-5, atol=1e-6)


def test_area_mean_of_J_is_the_area_ratio(precision):
    """sum_f J_f A_f = the deformed area: the area-weighted mean J is the ratio of total areas."""
    rng = np.random.default_rng(7)
    V, F = cylinder_mesh(ns=16, nt=6)
    V_def = V * np.array([1.2, 0.9, 1.1]) + 0.03 * rng.normal(size=V.shape)
    dtype = np.float64 if precision == "float64" else np.float32
    field = js.mesh_strain(V.astype(dtype), V_def.astype(dtype), F)
    areas = _face_areas(V, F)
    t = tol(precision, 1e-5, 1e-12)
    np.testing.assert_allclose(js.area_mean(field.J, areas), _face_areas(V_def, F).sum() / areas.sum(), rtol=t)


def test_region_means_need_num_regions_under_jit():
    values, areas, labels = jnp.ones((2, 4)), jnp.ones(4), jnp.asarray([0, 1, 1, 0])
    with pytest.raises(ValueError, match="num_regions"):
        jax.jit(js.region_means)(values, areas, labels)
    jitted = jax.jit(js.region_means, static_argnums=3)(values, areas, labels, 2)
    np.testing.assert_allclose(jitted, 1.0)


# ---------------------------------------------------------------- peak


def test_peak_by_hand():
    times = jnp.asarray([0.0, 0.1, 0.25, 0.4])
    curves = jnp.asarray([[0.0, 0.0], [-0.1, 0.3], [-0.2, np.nan], [0.15, 0.1]])  # (T, regions)
    value, time = js.peak(curves, times)
    np.testing.assert_allclose(value, [0.15, 0.3], rtol=1e-6)
    np.testing.assert_allclose(time, [0.4, 0.1], rtol=1e-6)
    value, time = js.peak(curves, times, kind="min")
    np.testing.assert_allclose(value, [-0.2, 0.0], rtol=1e-6)
    np.testing.assert_allclose(time, [0.25, 0.0], rtol=1e-6)
    value, time = js.peak(curves.T, times, axis=1, kind="abs")
    np.testing.assert_allclose(value, [-0.2, 0.3], rtol=1e-6)
    np.testing.assert_allclose(time, [0.25, 0.1], rtol=1e-6)
    value, time = js.peak(jnp.asarray([1.0, 3.0, 3.0]))  # frame numbers; the first on ties
    assert (float(value), float(time)) == (3.0, 1.0)
    value, time = js.peak(jnp.full((3, 2), np.nan))
    assert np.all(np.isnan(value)) and np.all(np.isnan(time))
    with pytest.raises(ValueError, match="kind"):
        js.peak(curves, kind="median")


# ---------------------------------------------------------------- strain rate


def _uneven_times(rng, n):
    return np.cumsum(rng.uniform(0.2, 1.5, n)) - 1.0


@settings(max_examples=20, deadline=None)
@given(seed=hst.integers(0, 2**31 - 1), n=hst.integers(3, 9))
def test_strain_rate_is_exact_on_a_quadratic(seed, n):
    rng = np.random.default_rng(seed)
    times = _uneven_times(rng, n)
    a, b, c = rng.normal(size=(3, 2))  # two curves on axis 1
    values = a + b * times[:, None] + c * times[:, None] ** 2
    rate = js.strain_rate(values, times)
    np.testing.assert_allclose(rate, b + 2 * c * times[:, None], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(js.strain_rate(values.T, times, axis=1), np.asarray(rate).T, atol=1e-6)


def test_strain_rate_quadratic_precision_and_tensor_values(precision):
    rng = np.random.default_rng(8)
    times = HEART_FRAMES * 0.04  # seconds
    coeff = rng.normal(size=(3, 5, 2, 2))  # a green tensor per point: (T, n, 2, 2)
    tt = times[:, None, None, None]
    values = coeff[0] + coeff[1] * tt + coeff[2] * tt**2
    rate = js.strain_rate(values, times)
    assert rate.shape == values.shape
    t = tol(precision, 2e-3, 1e-9)
    np.testing.assert_allclose(rate, coeff[1] + 2 * coeff[2] * tt, atol=t)


def test_two_frames_give_the_difference_quotient():
    rate = js.strain_rate(jnp.asarray([0.1, 0.4]), jnp.asarray([1.0, 1.5]))
    np.testing.assert_allclose(rate, [0.6, 0.6], rtol=1e-6)


def test_periodic_rate_is_the_central_rate_of_the_cycle_unrolled():
    """Wrapping around equals the central difference on the cycle repeated before and after."""
    rng = np.random.default_rng(9)
    times, period = HEART_FRAMES, 25.0
    values = rng.normal(size=(len(times), 3))
    periodic = np.asarray(js.strain_rate(values, times, periodic=True, period=period))
    unrolled = js.strain_rate(np.vstack([values] * 3), np.concatenate([times - period, times, times + period]))
    np.testing.assert_allclose(periodic, np.asarray(unrolled)[len(times) : 2 * len(times)], rtol=1e-5, atol=1e-5)
    # frame numbers: the period defaults to the number of frames
    even = rng.normal(size=7)
    np.testing.assert_allclose(
        js.strain_rate(even, periodic=True), js.strain_rate(even, np.arange(7.0), periodic=True, period=7.0)
    )


def test_periodic_rate_of_a_sine_converges_at_second_order():
    errors = []
    for n in (25, 50, 100):
        times = (np.arange(n) + np.random.default_rng(n).uniform(-0.3, 0.3, n)) / n  # uneven
        values = np.sin(2 * np.pi * (times - times[0]))
        rate = js.strain_rate(jnp.asarray(values, jnp.float32), times, periodic=True, period=1.0)
        errors.append(np.max(np.abs(np.asarray(rate) - 2 * np.pi * np.cos(2 * np.pi * (times - times[0])))))
    assert errors[0] < 1.0 and errors[1] < errors[0] / 3 and errors[2] < errors[1] / 3


@pytest.mark.bad_shapes
def test_strain_rate_checks_its_times():
    values = jnp.zeros(4)
    with pytest.raises(ValueError, match="increasing"):
        js.strain_rate(values, jnp.asarray([0.0, 1.0, 1.0, 2.0]))
    with pytest.raises(ValueError, match="period="):
        js.strain_rate(values, jnp.arange(4.0), periodic=True)
    with pytest.raises(ValueError, match="span"):
        js.strain_rate(values, jnp.arange(4.0), periodic=True, period=3.0)
    with pytest.raises(ValueError, match="one entry per frame"):
        js.strain_rate(values, jnp.arange(3.0))
    with pytest.raises(ValueError, match="at least 2"):
        js.strain_rate(jnp.zeros(1))


# ---------------------------------------------------------------- transformations


def test_jit_and_vmap_agree_with_eager():
    rng = np.random.default_rng(10)
    times = jnp.asarray(HEART_FRAMES)
    values = jnp.asarray(rng.normal(size=(len(HEART_FRAMES), 30)), jnp.float32)
    areas, labels = jnp.asarray(rng.uniform(0.5, 1.0, 30), jnp.float32), jnp.asarray(rng.integers(0, 4, 30))
    rate = js.strain_rate(values, times, periodic=True, period=25.0)
    jit_rate = jax.jit(lambda v, t, p: js.strain_rate(v, t, periodic=True, period=p))(values, times, 25.0)
    np.testing.assert_allclose(jit_rate, rate, atol=1e-6)
    vmapped = jax.vmap(lambda v: js.strain_rate(v, times, periodic=True, period=25.0), in_axes=1, out_axes=1)(values)
    np.testing.assert_allclose(vmapped, rate, atol=1e-6)

    means = js.region_means(values, areas, labels, 4)
    np.testing.assert_allclose(jax.jit(js.region_means, static_argnums=3)(values, areas, labels, 4), means, atol=1e-6)
    np.testing.assert_allclose(jax.vmap(lambda v: js.region_means(v, areas, labels, 4))(values), means, atol=1e-6)
    np.testing.assert_allclose(jax.vmap(js.area_mean, in_axes=(0, None))(values, areas), js.area_mean(values, areas), atol=1e-6)

    peak = js.peak(means, times, kind="min")
    for other in (jax.jit(lambda m, t: js.peak(m, t, kind="min"))(means, times),
                  jax.vmap(lambda m: js.peak(m, times, kind="min"), in_axes=1)(means)):
        np.testing.assert_allclose(other[0], peak[0], atol=1e-6)
        np.testing.assert_allclose(other[1], peak[1], atol=1e-6)

    grad = jax.grad(lambda v: js.area_mean(js.strain_rate(v, times), areas).sum())(values)
    assert np.all(np.isfinite(grad))
