"""The persistent compilation cache: on by default in a fresh process, opt-out, user setting kept."""

import os
import subprocess
import sys

import jax
import pytest

from jaxstrain._util import cache as _cache

PROBE = (
    "import jax, jaxstrain; "
    "jax.config.update('jax_persistent_cache_min_compile_time_secs', 0); "
    "jax.jit(lambda x: x * 3 + 1)(2.0).block_until_ready(); "
    "print('DIR', jax.config.jax_compilation_cache_dir)"
)


def _run(tmp_path, **env):
    full = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", _cache.ENV)}
    full.update(XDG_CACHE_HOME=str(tmp_path / "xdg"), JAX_PLATFORMS="cpu", **env)
    out = subprocess.run([sys.executable, "-c", PROBE], env=full, capture_output=True, text=True,
                         timeout=120, check=True)
    return out.stdout.split("DIR", 1)[1].strip()


def test_default_cache_is_written_under_xdg_cache_home(tmp_path):
    used = _run(tmp_path)
    assert used == str(tmp_path / "xdg" / "jaxstrain" / "xla")
    assert any((tmp_path / "xdg" / "jaxstrain" / "xla").iterdir())  # the compiled probe


def test_opt_out_and_explicit_directory(tmp_path):
    assert _run(tmp_path, **{_cache.ENV: "0"}) in ("", "None")
    assert not (tmp_path / "xdg" / "jaxstrain").exists()
    assert _run(tmp_path, **{_cache.ENV: str(tmp_path / "mine")}) == str(tmp_path / "mine")


def test_a_cache_the_user_configured_is_kept(tmp_path):
    assert _run(tmp_path, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "theirs")) == str(tmp_path / "theirs")


def test_unwritable_directory_disables_quietly(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    before = jax.config.jax_compilation_cache_dir
    assert _cache.enable_compilation_cache(blocker / "sub") is None
    assert jax.config.jax_compilation_cache_dir == before


@pytest.mark.parametrize("value", ["0", "off", "False"])
def test_off_values(monkeypatch, value):
    monkeypatch.setenv(_cache.ENV, value)
    assert _cache._enable_default() is None


def test_the_library_cache_keeps_every_program_and_a_programs_folder_beside_it(tmp_path):
    """A tiny program (far below JAX's 1 s threshold) is stored; a cache the user names keeps its
    lowered programs in the sibling `<dir>-programs`."""
    code = (
        "import jax, jaxstrain; from jaxstrain._util import programs;"
        "jax.jit(lambda x: x * 5 - 2)(3.0).block_until_ready();"
        "print('MIN', jax.config.jax_persistent_cache_min_compile_time_secs, 'PROG', programs.directory())"
    )
    full = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", _cache.ENV)}
    full.update(JAX_PLATFORMS="cpu", **{_cache.ENV: str(tmp_path / "mine")})
    out = subprocess.run([sys.executable, "-c", code], env=full, capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert "MIN 0.0" in out and f"PROG {tmp_path / 'mine-programs'}" in out
    assert any((tmp_path / "mine").iterdir())
