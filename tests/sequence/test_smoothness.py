"""Temporal smoothness of tracked trajectories (`Track.smoothness`, `second_differences`)."""

import numpy as np
import pytest

from jaxstrain._sequence._smooth import rms_second_difference, second_differences


def test_second_difference_is_exact_for_quadratic_motion_at_uneven_times():
    t = np.array([0.0, 1.0, 2.0, 4.0, 5.0, 7.0])  # frames 3 and 6 missing
    a, b, c = np.array([1.0, 2.0, 3.0]), np.array([0.5, -1.0, 0.2]), np.array([0.1, 0.3, -0.2])
    x = (a + b * t[:, None] + c * t[:, None] ** 2)[:, None, :]  # one point
    d = second_differences(x, t)
    assert np.isnan(d[0, 0]) and np.isnan(d[-1, 0])
    h = 1.0  # the median spacing
    np.testing.assert_allclose(d[1:-1, 0], 2 * h * h * np.linalg.norm(c), rtol=1e-12)
    # on evenly spaced frames it is |x_{k-1} - 2 x_k + x_{k+1}|
    x_even = x[[0, 1, 2]]
    np.testing.assert_allclose(second_differences(x_even, [0, 1, 2])[1, 0],
                               np.linalg.norm(x_even[0, 0] - 2 * x_even[1, 0] + x_even[2, 0]))


def test_a_cycle_wraps_around():
    T, P = 8, 8.0
    t = np.arange(T, dtype=float)
    angle = 2 * np.pi * t / P
    x = np.stack([np.cos(angle), np.sin(angle), 0 * angle], -1)[:, None, :]
    d = second_differences(x, t, periodic=True, period=P)
    np.testing.assert_allclose(d[:, 0], 2 * (1 - np.cos(2 * np.pi / P)), rtol=1e-12)  # every frame
    assert np.all(np.isnan(second_differences(x, t)[[0, -1], 0]))
    np.testing.assert_allclose(rms_second_difference(x, t, True, P), d[0])


def test_a_jump_in_one_frame_is_rough_and_nan_rows_are_left_out():
    t = np.arange(6, dtype=float)
    x = np.zeros((6, 3, 3))
    x[3, 1] = [0.5, 0, 0]  # point 1 jumps at frame 3
    x[:, 2] = np.nan
    rms = rms_second_difference(x, t)
    assert rms[0] == 0 and rms[1] > 0.3 and np.isnan(rms[2])
    with pytest.raises(ValueError, match="one entry per frame"):
        second_differences(x, t[:4])
    with pytest.raises(ValueError, match="period"):
        second_differences(x, t, periodic=True)
