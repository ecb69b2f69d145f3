"""Host-side array helpers: the padded lengths that let similar meshes share compiled programs."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jaxstrain._util.arrays import pad_rows, padded_length


@given(st.integers(0, 10**7))
def test_padded_length_covers_n_in_bounded_steps(n):
    p = padded_length(n)
    assert p >= n
    assert p == n if n <= 8 else p <= np.ceil(np.sqrt(2) * n)  # a step of at most 41%
    assert padded_length(p) == p  # a padded length is its own bucket
    two = padded_length(n, steps=1)
    assert two >= max(n, 1) and two & (two - 1) == 0 and two < 2 * max(n, 1)


@given(st.integers(9, 10**6))
def test_nearby_lengths_share_a_bucket(n):
    # everything between a bucket's predecessor and the bucket maps to it (monotone, no gaps)
    p = padded_length(n)
    assert padded_length(n - 1) <= p  # monotone
    assert all(padded_length(m) == p for m in range(n, min(p, n + 50) + 1))


def test_pad_rows():
    x = np.arange(6).reshape(3, 2)
    np.testing.assert_array_equal(pad_rows(x, 5), [[0, 1], [2, 3], [4, 5], [0, 1], [0, 1]])
    np.testing.assert_array_equal(pad_rows(x, 4, (0, 9)), [[0, 1], [2, 3], [4, 5], [0, 9]])
    np.testing.assert_array_equal(pad_rows(np.arange(3), 5, 0), [0, 1, 2, 0, 0])
    np.testing.assert_array_equal(pad_rows(x, 2), x)  # never shortened


@pytest.mark.parametrize("n,want", [(9, 12), (12, 12), (13, 16), (6789, 8192), (24438, 32768), (1025, 1449)])
def test_padded_length_values(n, want):
    assert padded_length(n) == want
