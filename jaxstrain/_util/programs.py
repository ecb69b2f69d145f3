"""Lowered programs kept on disk, so that a new process neither traces nor lowers them again.

The persistent XLA cache (`cache.py`) skips the *compile* of a program a new process has
seen before, but JAX still traces the Python function and lowers it to StableHLO first,
to compute the cache key: for the relaxation level program that was 1.1 s of a 1.4 s
warm start (measured on 2 cores, 24x20 grid; loading the compiled program 0.23 s). A
`stored_jit` function keeps the lowered program (`jax.export`, serialised) next to the
XLA cache, keyed by everything that decides what tracing produces; a process that finds
it deserialises it and lowers only a call of it (0.04 s), whose compile is then an XLA
cache hit.

The key covers: the function's name, the source of every jaxstrain module, the versions
of jax, jaxlib, equinox, lineax, optimistix and numpy, the JAX settings that change what tracing
produces (`jax_enable_x64`, default dtypes and precision, ...), the backend and device,
the compiler options, and the call's arguments: the tree structure, shape, dtype and weak
type of every array and the value of every static (non-array) part. A call is stored only
when every static part is a plain value (bool, int, float, str, None, tuples, lists and
dicts of them, frozen dataclasses of them, dtypes, and the tree nodes of jaxstrain's
array containers): a function, say, has no stable value to key by, so such a call (a
`ParametricSurface`'s function) runs as an ordinary `equinox.filter_jit`. So does every call
under a trace, with `jax_disable_jit`, without `flatbuffers` (which `jax.export`'s
serialisation needs), when the store is off, and when the program cannot be exported (host
callbacks, e.g. `equinox.error_if`). A file that cannot be read or does not match its key
is rebuilt; files are written atomically (a temporary file, then a rename). A program compiles
ahead of time for its exported argument types (one XLA key whichever thread compiles it: the
command line loads programs on a second thread, `preload.py`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import inspect
import os
import pickle
import sys
import threading
import types
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

from . import preload
from .arrays import device_array
from .mode import in_trace, one_shot
from .repeats import Repeat, call_state

FORMAT = b"jaxstrain-program-1\n"
_DIR: Path | None = None  # set by cache.enable_compilation_cache (the library's own cache)
_PLAIN_NODE_MODULES = ("jaxstrain.",)  # tree nodes whose static data may be keyed by value
_BOUND_METHOD = "equinox._module._prebuilt.BoundMethod"  # a Module's method (e.g. `result.map`)


def set_directory(path: Path | None) -> None:
    """Where `stored_jit` keeps programs (`None`: not on disk)."""
    global _DIR
    _DIR = None if path is None else Path(path)


def directory() -> Path | None:
    return _DIR


class _NotStorable(Exception):
    pass


@functools.cache
def _source_digest() -> str:
    """sha256 of every jaxstrain module's source (any change of the code is a new key)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


@functools.cache
def _can_serialise() -> bool:
    return importlib.util.find_spec("flatbuffers") is not None


@functools.cache
def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "-"


_SETTINGS = (
    "jax_enable_x64",
    "jax_default_dtype_bits",
    "jax_default_matmul_precision",
    "jax_numpy_dtype_promotion",
    "jax_numpy_rank_promotion",
    "jax_enable_checks",
    "jax_debug_nans",
    "jax_debug_infs",
    "jax_softmax_custom_jvp",
    "jax_dynamic_shapes",
)


def _environment() -> tuple:
    settings = tuple((name, repr(getattr(jax.config, name, None))) for name in _SETTINGS)
    device = jax.devices()[0]
    return (
        _source_digest(),
        tuple(_version(d) for d in ("jax", "jaxlib", "equinox", "lineax", "optimistix", "numpy")),
        sys.version_info[:2],
        settings,
        jax.default_backend(),
        device.platform,
        getattr(device, "device_kind", ""),
        jax.device_count(),
    )


def _plain(x):
    """A stable, value-based description of a static value; `_NotStorable` for anything else."""
    if x is None or isinstance(x, (bool, int, float, str, complex)):
        return (type(x).__name__, repr(x))
    if isinstance(x, (np.integer, np.floating, np.bool_)):
        return (type(x).__name__, repr(x.item()))
    if isinstance(x, np.dtype) or (isinstance(x, type) and issubclass(x, np.generic)):
        return ("dtype", str(np.dtype(x)))
    if isinstance(x, (tuple, list)):
        return (type(x).__name__, tuple(_plain(v) for v in x))
    if isinstance(x, dict):
        return ("dict", tuple((_plain(k), _plain(v)) for k, v in x.items()))
    digest = getattr(x, "_digest", None)  # a library value compared by a digest of its content
    if isinstance(digest, bytes) and type(x).__module__.startswith(_PLAIN_NODE_MODULES):
        return (f"{type(x).__module__}.{type(x).__qualname__}", digest.hex())  # (MeshSurface.repair)
    if dataclasses.is_dataclass(x) and not isinstance(x, type) and not isinstance(x, eqx.Module):
        if not type(x).__dataclass_params__.frozen:
            raise _NotStorable(type(x).__name__)
        cls = type(x)
        return (
            f"{cls.__module__}.{cls.__qualname__}",
            tuple((f.name, _plain(getattr(x, f.name))) for f in dataclasses.fields(x)),
        )
    if isinstance(x, types.FunctionType) and _is_library_function(x):
        return ("function", x.__module__, x.__qualname__)
    raise _NotStorable(type(x).__name__)


def _is_library_function(f) -> bool:
    """A jaxstrain function found by its module and name, closing over nothing (so its code,
    in the source digest, is all it is: e.g. `RelaxResult.map` of a bound method)."""
    inner = inspect.unwrap(f)  # a decorator's wrapper (e.g. a type checker's) closes over `inner`
    if not f.__module__.startswith(_PLAIN_NODE_MODULES) or inner.__closure__ or "<" in f.__qualname__:
        return False
    obj = sys.modules.get(f.__module__)
    for part in f.__qualname__.split("."):
        obj = getattr(obj, part, None)
    return obj is f


def _describe_tree(treedef) -> tuple:
    """The structure of `treedef`, with the static data of each node described by value."""
    data = treedef.node_data()
    if data is None:
        return ("leaf",)
    cls, aux = data
    name = f"{cls.__module__}.{cls.__qualname__}"
    if issubclass(cls, eqx.Module):
        if not cls.__module__.startswith(_PLAIN_NODE_MODULES) and name != _BOUND_METHOD:
            raise _NotStorable(name)
        aux = _module_statics(aux)
    elif cls in (tuple, list, dict, type(None)):
        aux = _plain(aux)
    else:
        raise _NotStorable(name)
    return (name, aux, tuple(_describe_tree(c) for c in treedef.children()))


def _module_statics(aux):
    """An equinox Module's flattening data: its static fields (and sentinels for absent ones)."""
    out = []
    for v in aux if isinstance(aux, tuple) else (aux,):
        if type(v).__name__ == "_Missing":  # equinox's marker of a field not in the static part
            out.append(("missing",))
        else:
            out.append(_plain(v))
    return tuple(out)


def _call_key(name: str, options: dict, dyn_tree, leaves, static) -> str:
    static_leaves, static_tree = jax.tree.flatten(static)
    avals = tuple(
        (tuple(x.shape), str(x.dtype), bool(getattr(x, "weak_type", False))) for x in leaves
    )
    parts = (
        FORMAT,
        name,
        _environment(),
        _plain(options),
        _describe_tree(dyn_tree),
        avals,
        _describe_tree(static_tree),
        tuple(_plain(v) for v in static_leaves),
    )
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:40]


class _Program:
    """A deserialised (or freshly exported) program and the skeleton of its output tree.

    Compiled ahead of time for the exported argument types (`compile`, once, under a lock), so
    that the XLA cache key is the same whichever thread compiled it (`preload` loads programs on
    a second thread) and whatever the arguments' placement (a `jax.jit` call is keyed by whether
    each array is committed to a device too)."""

    def __init__(self, exported, out_tree, options):
        self.exported = exported
        self.out_tree = out_tree
        self.compiled = None
        self.lock = threading.Lock()
        self.jit = jax.jit(exported.call, compiler_options=options or None)  # other devices call it

    def compile(self):
        with self.lock:
            if self.compiled is None:
                self.compiled = self.jit.lower(*self.exported.in_avals).compile()
        return self.compiled

    def __call__(self, leaves):
        if _default_placement(leaves):
            return jax.tree.unflatten(self.out_tree, self.compile()(*leaves))
        return jax.tree.unflatten(self.out_tree, self.jit(*leaves))  # compiled for their device


def _default_placement(leaves) -> bool:
    """Whether the arrays run where the ahead-of-time program does: on the first device (or
    not committed to one), with no `jax.default_device` set. Elsewhere a `jax.jit` of the
    program compiles for their device."""
    if jax.config.jax_default_device is not None:
        return False
    first = jax.devices()[0]
    return all(not x.committed or x.sharding.device_set == {first} for x in leaves)


def preload_program(path: Path, options: dict):
    """The compiled program of a stored file (for `preload`), or `None` when it is missing, from
    other sources or damaged."""
    stem, digest, key = (path.name[: -len(".jxp")].rsplit("-", 2) + ["", ""])[:3]
    if not path.name.endswith(".jxp") or digest != _source_digest()[:8] or not stem:
        return None
    program = _load(path, key, options)
    if program is not None:
        program.compile()
    return program


def _load(path: Path, key: str, options: dict):
    try:
        blob = path.read_bytes()
    except OSError:
        return None
    try:
        header, rest = blob[: len(FORMAT) + 41], blob[len(FORMAT) + 41 :]
        if header != FORMAT + key.encode() + b"\n":
            return None
        skeleton, serialised = pickle.loads(rest)
        leaves, out_tree = jax.tree.flatten(skeleton)
        if leaves != list(range(len(leaves))):
            return None
        return _Program(jax.export.deserialize(bytearray(serialised)), out_tree, options)
    except Exception:  # noqa: BLE001 - a damaged or foreign file is rebuilt
        return None


def _store(path: Path, key: str, exported, out_tree) -> None:
    skeleton = jax.tree.unflatten(out_tree, list(range(out_tree.num_leaves)))
    data = FORMAT + key.encode() + b"\n" + pickle.dumps((skeleton, bytes(exported.serialize())))
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError:  # a read-only cache: run without storing
        tmp.unlink(missing_ok=True)
        return
    # programs of this function built from other jaxstrain sources can never be used again
    stem, digest = path.name.rsplit("-", 2)[:2]
    for old in path.parent.glob(f"{stem}-*.jxp"):
        if old.name.rsplit("-", 2)[1] != digest:
            old.unlink(missing_ok=True)


def stored_jit(
    fn=None, *, compiler_options: dict | Callable[[], dict] | None = None, one_shot_only: bool = False, name: str | None = None
):
    """`equinox.filter_jit(fn, compiler_options=...)` whose lowered programs are kept on disk.

    `compiler_options` may be a dict or a function returning one (called at each call,
    so that importing compiles nothing). A closure is stored only with a `name` unique in its
    module (the key holds the name, not the closed-over values). Same results as the plain jit (the same
    StableHLO, compiled by the same XLA); see the module docstring for when a call is
    stored and what its key holds. Under a trace the function is inlined (no compiler
    options: they apply to top-level programs only). With `one_shot_only`, only a
    one-shot process (`compile.set_one_shot`: the command line) uses the store; elsewhere
    the call is a plain jit (no key to compute: small programs called often, e.g. the
    per-face strain).
    """
    if fn is None:
        return functools.partial(
            stored_jit, compiler_options=compiler_options, one_shot_only=one_shot_only, name=name
        )
    # closures of one name may close over different functions: without a unique `name` they
    # are never stored (the key holds the name, not what they close over)
    base = inspect.unwrap(fn)  # through decorators (e.g. a runtime type checker's wrapper)
    storable = name is not None or ("<locals>" not in base.__qualname__ and not base.__closure__)
    name = f"{fn.__module__}.{name if name is not None else fn.__qualname__}"
    file_stem = name.rsplit(".", 1)[-1].replace("<", "").replace(">", "")
    jits: dict[tuple, object] = {}
    programs: dict[str, _Program | None] = {}
    inline = eqx.filter_jit(fn)

    def options() -> dict:
        opts = compiler_options() if callable(compiler_options) else compiler_options
        return dict(opts or {})

    def plain_jit(*args, **kwargs):
        opts = options()
        key = tuple(sorted(opts.items()))
        if key not in jits:
            jits[key] = eqx.filter_jit(fn, compiler_options=opts or None)
        return jits[key](*args, **kwargs)

    last: list = [None]  # the last stored call (`Repeat`: the next may repeat it)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if last[0] is not None and not kwargs:  # a repeat of the last stored call: its key
            leaves, key = last[0].leaves(args, call_state(options, _environment, _DIR)), last[0].key
            if leaves is not None and programs.get(key) is not None:
                return programs[key](leaves)
        leaves_all = jax.tree.leaves((args, kwargs))
        if in_trace() or any(isinstance(x, jax.core.Tracer) for x in leaves_all):
            return inline(*args, **kwargs)
        if (
            _DIR is None
            or not storable
            or kwargs
            or jax.config.jax_disable_jit
            or (one_shot_only and not one_shot())
            or not _can_serialise()
        ):
            return plain_jit(*args, **kwargs)
        dyn, static = eqx.partition(args, eqx.is_array)
        leaves, dyn_tree = jax.tree.flatten(dyn)
        leaves = [x if isinstance(x, jax.Array) else device_array(x) for x in leaves]  # NumPy
        try:
            key = _call_key(name, options(), dyn_tree, leaves, static)
        except _NotStorable:
            return plain_jit(*args)
        if key not in programs:
            path = _DIR / f"{file_stem}-{_source_digest()[:8]}-{key}.jxp"
            program = preload.take(path.name) or _load(path, key, options())
            if program is None:
                program = _export(fn, dyn_tree, static, leaves, options(), path, key)
            if program is not None:
                preload.note_used(path.name, options())
            programs[key] = program
        program = programs[key]
        if program is None:  # not exportable: the ordinary jit
            return plain_jit(*args)
        last[0] = Repeat.of(args, key, call_state(options, _environment, _DIR))
        return program(leaves)

    return wrapper


def _export(fn, dyn_tree, static, leaves, options, path: Path, key: str):
    out_tree = []

    def flat(*xs):
        out = fn(*eqx.combine(jax.tree.unflatten(dyn_tree, xs), static))
        ys, tree = jax.tree.flatten(out)
        if not all(isinstance(y, jax.core.Tracer) for y in ys):  # static outputs: plain jit
            raise _NotStorable("non-array output")
        out_tree.append(tree)
        return ys

    try:
        specs = [jax.ShapeDtypeStruct(x.shape, x.dtype, weak_type=getattr(x, "weak_type", False)) for x in leaves]
        exported = jax.export.export(jax.jit(flat))(*specs)
    except Exception:  # noqa: BLE001 - e.g. host callbacks, non-array outputs: not exportable
        return None
    _store(path, key, exported, out_tree[0])
    return _Program(exported, out_tree[0], options)
