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


@pytest.fixture(autouse=True, scope="module")
def _fresh_jax_caches():
    """Drop JAX's compiled programs after each test module.

    One process compiling the whole suite's programs kept every executable loaded, and XLA's CPU
    backend segfaulted in a compile after about 600 tests (its code memory is never returned;
    JAX issue 27201). Programs shared by a module's tests are still compiled once."""
    yield
    jax.clear_caches()


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "bad_shapes: passes arrays of wrong shape or dtype on purpose to test the library's own "
        "message, so the jaxtyping checker (on for every other test) is off for it",
    )


@pytest.fixture(autouse=True)
def _shape_checks(request):
    """The jaxtyping hook checks every annotated shape; `bad_shapes` tests turn it off."""
    if request.node.get_closest_marker("bad_shapes") is None:
        yield
        return
    import jaxtyping

    jaxtyping.config.update("jaxtyping_disable", True)
    try:
        yield
    finally:
        jaxtyping.config.update("jaxtyping_disable", False)
