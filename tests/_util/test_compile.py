"""Start-up cost: light import (heavy optional dependencies on first use), compiler options."""

import subprocess
import sys

import jax.numpy as jnp
import numpy as np

import jaxstrain
from jaxstrain._util import compile as _compile


def test_import_leaves_optimistix_lineax_igl_scipy_for_first_use():
    code = (
        "import sys, jaxstrain; heavy = [m for m in ('optimistix', 'lineax', 'igl', 'scipy') if m in sys.modules];"
        "print(heavy); assert not heavy;"
        "jaxstrain.parameterize; assert 'igl' in sys.modules;"
        "from jaxstrain import relaxed_energy; assert 'optimistix' in sys.modules"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={"JAXSTRAIN_COMPILATION_CACHE": "0", "PATH": ""})
    assert out.returncode == 0, out.stdout + out.stderr


def test_lazy_names_are_public():
    assert {"relaxed_energy", "parameterize"} <= set(dir(jaxstrain))
    assert callable(jaxstrain.relaxed_energy) and callable(jaxstrain.parameterize)


def test_fast_compile_options_fall_back_to_none_when_jaxlib_lacks_them(monkeypatch):
    from jaxstrain._util import mode

    monkeypatch.setattr(mode, "_one_shot", False)  # an in-process CLI test may have set it
    assert _compile.fast_compile_options() in ({}, _compile.FAST_COMPILE)
    monkeypatch.setattr(_compile, "FAST_COMPILE", {"xla_no_such_option_anywhere": True})
    assert _compile.fast_compile_options() == {}


def test_one_shot_mode_adds_the_compile_speed_options(monkeypatch):
    from jaxstrain._util import mode

    monkeypatch.setattr(mode, "_one_shot", False)
    assert _compile.glue_compile_options() == {}
    normal = _compile.fast_compile_options()
    _compile.set_one_shot()
    try:
        assert _compile.fast_compile_options() == {**normal, **_compile.ONE_SHOT_RELAX}
        assert _compile.glue_compile_options() == _compile.ONE_SHOT_GLUE
    finally:
        _compile.set_one_shot(False)


def test_fast_jit_gives_the_same_values():
    f = _compile.fast_jit(lambda x: jnp.sin(x) * 2.0)
    x = jnp.linspace(0.0, 1.0, 5)
    np.testing.assert_allclose(f(x), jnp.sin(x) * 2.0, rtol=1e-6)
