"""What users plot from strain fields: area-weighted means (global and per region), peak and
time to peak, and strain rate over a sequence's times."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Integer

PEAK_KINDS = ("max", "min", "abs")


def _float(x):
    x = jnp.asarray(x)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.result_type(float))


def area_mean(
    values: Float[ArrayLike, "*batch n"],
    weights: Float[ArrayLike, "*#batch n"],
) -> Float[Array, "*batch"]:
    """Weighted (area-weighted) mean over the last axis, leaving NaN values out.

    **Arguments:**

    - `values` (..., n): a per-face or per-vertex quantity (`E1`, `E2`, `J`, `E_ll`, ...), the
      points on the last axis, e.g. (T, #F) for T frames.
    - `weights` (n,) or (..., n): the weight of each point, broadcast against `values`: the
      reference face areas for per-face values, vertex areas (a third of the areas of the faces
      around each vertex) for per-vertex values.

    **Returns:** (...): `sum(w v) / sum(w)` over the points whose value and weight are not NaN;
    NaN where no point with positive total weight is left (e.g. `E_ll` on a cap normal to the
    axis). The mean of a Green strain is not the Green strain of a mean length change: average
    the quantity you report (e.g. `engineering_ll` for GLS).

    Works eagerly and under `jax.jit`, `jax.vmap` and `jax.grad`.
    """
    values = _float(values)
    return region_means(values, weights, jnp.zeros(values.shape[-1], dtype=jnp.int32), 1)[..., 0]


def region_means(
    values: Float[ArrayLike, "*batch n"],
    weights: Float[ArrayLike, "*#batch n"],
    labels: Integer[ArrayLike, " n"],
    num_regions: int | None = None,
) -> Float[Array, "*batch regions"]:
    """Weighted (area-weighted) mean of each labelled region, leaving NaN values out.

    **Arguments:**

    - `values` (..., n), `weights` (n,) or (..., n): as `area_mean`.
    - `labels` (n,): the region of each point, an integer in `[0, num_regions)` (e.g. the 17
      AHA segments as 0..16); points with any other label (e.g. -1) are in no region.
    - `num_regions`: the number of regions (a Python int; needed under `jax.jit`). Default:
      `max(labels) + 1`, read from concrete `labels`.

    **Returns:** (..., num_regions): the mean of each region, as `area_mean` of its points (NaN
    for a region with no point left).

    Works eagerly and under `jax.jit`, `jax.vmap` and `jax.grad`.
    """
    values = _float(values)
    weights = jnp.asarray(weights, dtype=values.dtype)
    labels = jnp.asarray(labels)
    if not jnp.issubdtype(labels.dtype, jnp.integer):
        raise ValueError(f"labels must be integers, got {labels.dtype}")
    if labels.shape != values.shape[-1:]:
        raise ValueError(f"labels must have one entry per point {values.shape[-1:]}, got {labels.shape}")
    if num_regions is None:
        if isinstance(labels, jax.core.Tracer):
            raise ValueError("region_means needs num_regions when the labels are traced (under jax.jit)")
        num_regions = int(np.max(np.asarray(labels), initial=-1)) + 1
    member = (labels[:, None] == jnp.arange(num_regions)).astype(values.dtype)  # (n, regions)
    weights = jnp.broadcast_to(weights, jnp.broadcast_shapes(weights.shape, values.shape))
    keep = ~(jnp.isnan(values) | jnp.isnan(weights))
    w = jnp.where(keep, weights, 0.0)
    total = w @ member
    mean = jnp.where(keep, w * values, 0.0) @ member / jnp.where(total > 0, total, 1.0)
    return jnp.where(total > 0, mean, jnp.nan)


def peak(
    values: Float[ArrayLike, "..."],
    times: Float[ArrayLike, " T"] | None = None,
    *,
    axis: int = 0,
    kind: str = "max",
) -> tuple[Float[Array, "..."], Float[Array, "..."]]:
    """Peak value over a time axis and the time at which it is reached.

    **Arguments:**

    - `values` (..., T, ...): e.g. per-frame means (T,) or regional curves (T, regions).
    - `times` (T,): the frames' times (default `0, 1, ..., T-1`: frame numbers).
    - `axis`: the time axis of `values` (default 0).
    - `kind`: `"max"` (default: the largest value, e.g. of `E1`), `"min"` (the most negative,
      e.g. of longitudinal strain, whose clinical peak is its most negative value) or `"abs"`
      (the value of largest magnitude, returned with its sign).

    **Returns:** `(value, time)`, each of `values`' shape without `axis`: the peak (NaN values
    left out; the first frame on ties) and `times` at that frame. Time to peak is `time` minus
    the reference frame's time (e.g. end-diastole). Both NaN where every value is NaN.

    Works eagerly and under `jax.jit` and `jax.vmap`.
    """
    if kind not in PEAK_KINDS:
        raise ValueError(f"kind must be one of {PEAK_KINDS}, got {kind!r}")
    values = jnp.moveaxis(_float(values), axis, 0)
    times = _times(times, values.shape[0], values.dtype)
    key = {"max": values, "min": -values, "abs": jnp.abs(values)}[kind]
    key = jnp.where(jnp.isnan(values), -jnp.inf, key)
    index = jnp.argmax(key, axis=0)
    found = jnp.any(~jnp.isnan(values), axis=0)
    value = jnp.take_along_axis(values, index[None], axis=0)[0]
    return jnp.where(found, value, jnp.nan), jnp.where(found, times[index], jnp.nan)


def _times(times, n, dtype):
    if times is None:
        return jnp.arange(n, dtype=dtype)
    times = jnp.asarray(times, dtype=dtype)
    if times.shape != (n,):
        raise ValueError(f"times must have one entry per frame ({n},), got {times.shape}")
    return times


def _check_times(times, periodic, period):
    """Strictly increasing times (and a period longer than their span), checked where concrete."""
    if isinstance(times, jax.core.Tracer) or isinstance(period, jax.core.Tracer):
        return
    t = np.asarray(times, dtype=np.float64)
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ValueError(f"times must be finite and strictly increasing, got {t}")
    if periodic and not float(period) > t[-1] - t[0]:
        raise ValueError(f"period {float(period)} must exceed the span of the times, {t[-1] - t[0]}")


def _stencils(n, periodic):
    """Per frame: the indices of the frames its derivative uses, and each one's period offset
    (-1, 0, +1: the frame's time shifted by that many periods)."""
    i = np.arange(n)
    if periodic:
        index = np.stack([(i - 1) % n, i, (i + 1) % n], axis=1)
        shift = np.stack([-(i == 0).astype(int), 0 * i, (i == n - 1).astype(int)], axis=1)
    elif n == 2:
        index, shift = np.array([[0, 1], [0, 1]]), np.zeros((2, 2), dtype=int)
    else:
        index = np.stack([i - 1, i, i + 1], axis=1)
        index[0], index[-1] = [0, 1, 2], [n - 3, n - 2, n - 1]  # one-sided at the ends
        shift = np.zeros_like(index)
    return index, shift


def _lagrange_derivative_weights(nodes, x):
    """Weights `w_j` with `sum_j w_j f(nodes_j) = p'(x)`, `p` the polynomial through the nodes
    (..., K): `L_j'(x) = sum_{m != j} prod_{k != j, m} (x - t_k) / prod_{k != j} (t_j - t_k)`."""
    K = nodes.shape[-1]
    t = [nodes[..., k] for k in range(K)]
    weights = []
    for j in range(K):
        denominator = 1.0
        for k in range(K):
            if k != j:
                denominator = denominator * (t[j] - t[k])
        numerator = 0.0
        for m in range(K):
            if m != j:
                term = 1.0
                for k in range(K):
                    if k not in (j, m):
                        term = term * (x - t[k])
                numerator = numerator + term
        weights.append(numerator / denominator)
    return jnp.stack(weights, axis=-1)


def strain_rate(
    values: Float[ArrayLike, "..."],
    times: Float[ArrayLike, " T"] | None = None,
    *,
    axis: int = 0,
    periodic: bool = False,
    period: float | Float[ArrayLike, ""] | None = None,
) -> Float[Array, "..."]:
    """Rate of change over time by finite differences, for unevenly spaced times too.

    At each frame, the derivative of the parabola through the frame and its two neighbours
    (central inside; at the ends of a non-periodic sequence the first or last three frames,
    one-sided): second order, exact for values quadratic in time, whatever the spacing. A
    sequence of two frames gets the difference quotient at both. A periodic sequence wraps
    around: the last frame's next neighbour is the first one, one `period` later.

    **Arguments:**

    - `values` (..., T, ...): any per-frame quantity (`E1`, regional means, the `green` tensor
      (T, n, 2, 2), ...), the frames on `axis`.
    - `times` (T,): strictly increasing times of the frames (default `0, 1, ..., T-1`), e.g. in
      seconds or milliseconds; frames may be missing.
    - `axis`: the time axis of `values` (default 0).
    - `periodic`: whether the sequence is a cycle (e.g. a heart beat).
    - `period`: the cycle's length in the unit of `times`: the time from the first frame to
      its repetition (needed when `periodic` with `times`; default `T` with frame numbers). A
      beat of 25 frames 0..24 has period 25 even where some frames are missing.

    **Returns:** the rate, `values`' shape, in 1 / (unit of `times`) (e.g. 1/s for a Green
    strain over seconds). NaN values make their neighbours' rates NaN.

    **Checks:** concrete times must be finite and strictly increasing and the period longer
    than their span (`ValueError`); traced times are not checked.

    Works eagerly and under `jax.jit`, `jax.vmap` and `jax.grad` (`periodic` static).
    """
    values = jnp.moveaxis(_float(values), axis, 0)
    n = values.shape[0]
    if n < 2:
        raise ValueError(f"strain_rate needs at least 2 frames, got {n}")
    if periodic and period is None:
        if times is not None:
            raise ValueError("a periodic sequence with times needs its period (period=...)")
        period = n
    times = _times(times, n, values.dtype)
    _check_times(times, periodic, period)
    index, shift = _stencils(n, periodic)
    nodes = times[index]
    if periodic:
        nodes = nodes + jnp.asarray(shift, values.dtype) * jnp.asarray(period, values.dtype)
    weights = _lagrange_derivative_weights(nodes, times)  # (T, K)
    weights = weights.reshape(weights.shape + (1,) * (values.ndim - 1))
    rate = sum(weights[:, k] * values[index[:, k]] for k in range(index.shape[1]))
    return jnp.moveaxis(rate, 0, axis)
