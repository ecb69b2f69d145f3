"""Shared test fixtures.

`precision` runs a test once in float32 (the default) and once in float64
(`jax_enable_x64` on for that test only). Use it where precision matters.
"""

import os

import jax
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(params=["float32", "float64"])
def precision(request):
    """Yields 'float32' or 'float64'; float64 runs with x64 enabled."""
    if request.param == "float64":
        with jax.enable_x64(True):
            yield request.param
    else:
        yield request.param


def tol(precision, f32, f64):
    """Pick a tolerance by precision."""
    return f32 if precision == "float32" else f64
