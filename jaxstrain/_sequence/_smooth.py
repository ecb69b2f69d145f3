"""Temporal smoothness of tracked trajectories: the second difference in time of each position."""

from __future__ import annotations

import numpy as np


def second_differences(xyz, times, periodic: bool = False, period: float | None = None) -> np.ndarray:
    """Length of the second difference in time of each trajectory, in surface units.

    For frame k with neighbours k-1 and k+1 at spacings `h1 = t_k - t_{k-1}`, `h2 = t_{k+1} - t_k`,
    the second divided difference `2 / (h1 + h2) * ((x_{k+1} - x_k) / h2 - (x_k - x_{k-1}) / h1)`
    (exact for positions quadratic in time, whatever the spacing) times `h^2`, `h` the median
    spacing of the frames: on evenly spaced frames it is `x_{k-1} - 2 x_k + x_{k+1}`, and frames
    missing from a sequence do not count as jumps.

    **Arguments:**

    - `xyz` (T, n, 3): positions of n points in T frames (NaN rows stay NaN).
    - `times` (T,): strictly increasing times.
    - `periodic`, `period`: a cycle wraps around (frame 0 follows frame T-1, `period` after
      frame 0); otherwise the first and last frames have no second difference (NaN).

    **Returns:** (T, n) lengths.
    """
    x = np.asarray(xyz, np.float64)
    t = np.asarray(times, np.float64)
    n = x.shape[0]
    if t.shape != (n,):
        raise ValueError(f"times must have one entry per frame ({n},), got {t.shape}")
    if n < 3:
        return np.full(x.shape[:2], np.nan)
    if periodic:
        if period is None:
            raise ValueError("a periodic sequence needs its period")
        t_prev = np.concatenate([[t[-1] - period], t[:-1]])
        t_next = np.concatenate([t[1:], [t[0] + period]])
        x_prev, x_next = np.roll(x, 1, axis=0), np.roll(x, -1, axis=0)
    else:
        t_prev, t_next = np.concatenate([[np.nan], t[:-1]]), np.concatenate([t[1:], [np.nan]])
        x_prev = np.concatenate([np.full_like(x[:1], np.nan), x[:-1]])
        x_next = np.concatenate([x[1:], np.full_like(x[:1], np.nan)])
    h1, h2 = t - t_prev, t_next - t
    spacing = np.diff(np.concatenate([t, [t[0] + period]])) if periodic else np.diff(t)
    h = float(np.median(spacing))
    w = (2.0 * h * h / (h1 + h2))[:, None, None]
    d2 = w * ((x_next - x) / h2[:, None, None] - (x - x_prev) / h1[:, None, None])
    return np.linalg.norm(d2, axis=-1)


def rms_second_difference(xyz, times, periodic: bool = False, period: float | None = None) -> np.ndarray:
    """Per point, the root mean square over frames of `second_differences` (n,) (NaN frames left
    out; NaN for a point with none)."""
    d = second_differences(xyz, times, periodic, period)
    finite = np.isfinite(d)
    count = finite.sum(axis=0)
    total = np.where(finite, d * d, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.sqrt(total / np.maximum(count, 1)), np.nan)
