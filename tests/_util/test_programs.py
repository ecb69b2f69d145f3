"""The store of lowered programs: the same results as the plain jit, a file per key that a new
wrapper (a new process) loads instead of tracing, no storing of what has no stable key."""

import json
import subprocess
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxstrain as js
from jaxstrain import shapes
from jaxstrain._util import programs

pytestmark = pytest.mark.skipif(not programs._can_serialise(), reason="flatbuffers not installed")


def _field(surface, st, scale):
    """A jaxstrain-like program: a Module argument, a static dict, a Module-free output tree."""
    return {"p": surface(st) * scale["k"], "j": surface.jacobian(st)}, jnp.sum(st)


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setattr(programs, "_DIR", tmp_path)
    return tmp_path


def _args():
    g = js.GridSurface.from_surface(shapes.cylinder(1.0, 2.0), (12, 8))
    st = jnp.asarray(np.random.default_rng(0).random((5, 2)), jnp.float32)
    return g, st, {"k": jnp.float32(2.0)}


def _equal(a, b):
    return jax.tree.structure(a) == jax.tree.structure(b) and all(
        bool(jnp.array_equal(x, y)) and x.dtype == y.dtype for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )


def test_same_result_and_a_new_wrapper_loads_the_file(store, monkeypatch):
    args = _args()
    want = eqx.filter_jit(_field)(*args)
    got = programs.stored_jit(_field)(*args)
    assert _equal(got, want)
    files = list(store.iterdir())
    assert len(files) == 1 and files[0].suffix == ".jxp"
    monkeypatch.setattr(programs, "_export", lambda *a: pytest.fail("traced again"))
    assert _equal(programs.stored_jit(_field)(*args), want)


def test_a_different_shape_or_static_value_is_another_program(store):
    f = programs.stored_jit(_field)
    g, st, scale = _args()
    f(g, st, scale)
    f(g, st[:3], scale)  # another shape
    f(js.GridSurface(g.points, periodic_s=False), st, scale)  # another static field
    assert len(list(store.iterdir())) == 3


def _points(surface, st):
    return surface(st), surface.jacobian(st)


def test_a_repeated_call_skips_the_key_and_gives_the_same_result(store, monkeypatch):
    """The same Module object and points of the same type: the last call's key is taken as it is
    (it held all that decides the program); anything else computes the key."""
    g, st, _ = _args()
    f = programs.stored_jit(_points)
    f(g, st)
    keys = []
    real = programs._call_key
    monkeypatch.setattr(programs, "_call_key", lambda *a: keys.append(a[0]) or real(*a))
    st2 = st[::-1] + 0.01
    assert _equal(f(g, st2), eqx.filter_jit(_points)(g, st2)) and not keys
    f(g, st[:3])  # another shape
    f(js.GridSurface(g.points, periodic_s=False), st)  # another object (another static field)
    f(js.GridSurface(g.points, periodic_s=g.periodic_s), st)  # an equal one: keyed again, same program
    f(g, np.asarray(st))  # a NumPy argument
    assert len(keys) == 4 and len(list(store.iterdir())) == 3


def test_statics_without_a_stable_value_are_not_stored(store):
    ps = shapes.cylinder(1.0, 2.0)  # a ParametricSurface: its function is static
    st = _args()[1]
    out = programs.stored_jit(_field)(ps, st, {"k": jnp.float32(1.0)})
    assert _equal(out, eqx.filter_jit(_field)(ps, st, {"k": jnp.float32(1.0)}))
    assert not list(store.iterdir())
    with pytest.raises(programs._NotStorable):
        programs._plain(lambda x: x)
    with pytest.raises(programs._NotStorable):
        programs._plain(np.ones(3))


def test_a_damaged_file_is_rebuilt(store):
    args = _args()
    want = programs.stored_jit(_field)(*args)
    (path,) = store.iterdir()
    path.write_bytes(b"not a program")
    assert _equal(programs.stored_jit(_field)(*args), want)
    assert path.read_bytes().startswith(programs.FORMAT)


def test_under_a_trace_and_without_a_store_it_is_the_plain_function(monkeypatch):
    args = _args()
    f = programs.stored_jit(_field)
    want = eqx.filter_jit(_field)(*args)
    traced = jax.jit(lambda st: f(args[0], st, args[2]))(args[1])  # inlined: fused with its caller
    assert jax.tree.structure(traced) == jax.tree.structure(want)
    for x, y in zip(jax.tree.leaves(traced), jax.tree.leaves(want), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-5)
    monkeypatch.setattr(programs, "_DIR", None)
    assert _equal(f(*args), want)


def test_a_bound_method_of_a_library_module_is_keyed_by_name(store):
    r = js.GridSurface.from_surface(shapes.cylinder(1.0, 2.0), (12, 6))
    d = js.GridSurface.from_surface(shapes.twisted_cylinder(1.1, 2.0, 0.2), (12, 6))
    res = js.relax(r, d, grid=(8, 5), max_iterations=3, throw=False)
    apply = programs.stored_jit(lambda m, st: m(st), name="apply")
    st = jnp.full((4, 2), 0.5, jnp.float32)
    assert _equal(apply(res.map, st), res.map(st))
    assert len([p for p in store.iterdir() if p.name.startswith("apply-")]) == 1


def test_a_closure_without_a_name_is_not_stored(store):
    """Closures of one name may close over different functions: the key would not tell them apart."""
    for k in (2.0, 3.0):
        f = programs.stored_jit(lambda x, k=k: x * k)
        assert float(f(jnp.float32(1.0))) == k
    assert not list(store.iterdir())


def test_a_second_process_does_not_trace(tmp_path):
    """Two processes on one cache: the second loads the relaxation program (no export)."""
    code = (
        "import jaxstrain as js, jax.numpy as jnp; from jaxstrain import shapes;"
        "from jaxstrain._util import programs;"
        "orig = programs._export;"
        "programs._export = lambda *a: (print('EXPORT', flush=True), orig(*a))[1];"
        "r = js.GridSurface.from_surface(shapes.cylinder(1.0, 2.0), (12, 6));"
        "d = js.GridSurface.from_surface(shapes.twisted_cylinder(1.1, 2.0, 0.2), (12, 6));"
        "res = js.relax(r, d, grid=(8, 5), max_iterations=3, throw=False);"
        "print('PHI', float(jnp.sum(res.phi)))"
    )
    env = {"XDG_CACHE_HOME": str(tmp_path), "JAX_PLATFORMS": "cpu", "PATH": "", "PYTHONPATH": ":".join(sys.path)}
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
            for _ in range(2)]
    for r in runs:
        assert r.returncode == 0, r.stderr
    assert "EXPORT" in runs[0].stdout and "EXPORT" not in runs[1].stdout
    assert runs[0].stdout.split("PHI")[1] == runs[1].stdout.split("PHI")[1]


def test_a_command_loads_its_last_runs_programs_on_a_second_thread(store, monkeypatch):
    # what `jaxstrain relax` does: the programs its last run used (a list beside them) load on
    # a thread at its start, and a call finds its program there instead of loading the file
    from jaxstrain._util import preload

    args = _args()
    preload.start(store, "test", programs.preload_program)  # no list yet: nothing to load
    want = programs.stored_jit(_field)(*args)
    preload.finish(store, "test")
    listed = json.loads((store / "recent-test.txt").read_text())
    assert [p.name for p in store.glob("*.jxp")] == list(listed)

    fresh = programs.stored_jit(_field)  # a new process's wrapper
    preload.start(store, "test", programs.preload_program)
    preload._thread.join()  # loaded (the thread reads the file with `_load`)
    monkeypatch.setattr(programs, "_load", lambda *a: pytest.fail("loaded the file again"))
    monkeypatch.setattr(programs, "_export", lambda *a: pytest.fail("traced again"))
    assert _equal(fresh(*args), want)
    preload.finish(store, "test", write=False)


def test_a_listed_program_that_is_gone_or_stale_is_loaded_as_usual(store):
    from jaxstrain._util import preload

    (store / "recent-test.txt").write_text(json.dumps({"_field-00000000-abc.jxp": {}, "x.jxp": {}}))
    preload.start(store, "test", programs.preload_program)
    args = _args()
    assert _equal(programs.stored_jit(_field)(*args), eqx.filter_jit(_field)(*args))
    preload.finish(store, "test")
    assert list(json.loads((store / "recent-test.txt").read_text())) == [p.name for p in store.glob("*.jxp")]


def test_arrays_on_another_device_run_there(tmp_path):
    """A stored program compiles ahead of time for the first device; arrays committed to
    another (or under `jax.default_device`) run through a jit of it on theirs instead."""
    code = (
        "import jax, jax.numpy as jnp, numpy as np, jaxstrain as js;"
        "import trimesh; t = trimesh.creation.icosphere(2); s = js.MeshSurface(t.vertices, t.faces);"
        "x = np.asarray(s.uv[:7]); d1 = jax.devices()[1]; p0 = s(x);"
        "p1 = jax.device_put(s, d1)(jax.device_put(x, d1));"
        "ctx = jax.default_device(d1); ctx.__enter__(); p2 = s(x); ctx.__exit__(None, None, None);"
        "print('DEV', p1.devices() == {d1}, p2.devices() == {d1}, bool(jnp.all(jax.device_put(p0, d1) == p1)))"
    )
    env = {"XDG_CACHE_HOME": str(tmp_path), "JAX_PLATFORMS": "cpu", "PATH": "", "PYTHONPATH": ":".join(sys.path),
           "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "DEV True True True" in r.stdout
