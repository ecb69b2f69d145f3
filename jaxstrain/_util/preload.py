"""Stored programs loaded on a second thread while a command reads its inputs.

A warm `jaxstrain relax` spends about 0.5 s making its stored programs (`programs.stored_jit`)
ready: reading and deserialising each file, lowering a call of it, and loading the compiled
executable from the XLA cache (the relaxation's alone 0.3 s). None of it depends on the inputs
once the program is known, and the command's first second goes to reading, repairing and
parameterising the meshes on the host. So a command names the programs its last successful run
used (a list next to the programs, `recent-<command>.txt`: file names and compiler options) and
loads them on a second thread at its start (`start`); a `stored_jit` call whose file is among
them waits for that thread's copy (`take`) instead of loading the file itself. A run on other
shapes finds none of them: the thread's work is wasted, not wrong (each call still looks its
program up by the key of its own arguments). `finish` stops the thread (after the program it is
loading) and writes the list of what this run used.

Only the command line uses this (a one-shot process, whose JAX settings are global: a thread does
not see another's `jax.enable_x64` context).
"""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Callable
from pathlib import Path

_lock = threading.Lock()
_entries: dict[str, _Entry] = {}  # file name -> the thread's copy, while it loads them
_used: dict[str, dict] = {}  # file name -> compiler options, of the programs this process used
_stop = threading.Event()
_thread: threading.Thread | None = None
TAKE_TIMEOUT_S = 60.0  # the longest `take` waits for the thread; then the caller loads it itself


class _Entry:
    def __init__(self):
        self.ready = threading.Event()
        self.program = None


def note_used(name: str, options: dict) -> None:
    """Record that this process used the stored program in file `name`."""
    with _lock:
        _used[name] = dict(options)


def take(name: str):
    """The program of file `name` as the preloading thread made it (waiting for it), or `None`
    where that thread does not have it (not in its list, or it failed) or has not made it within
    `TAKE_TIMEOUT_S` seconds (the caller then loads the file itself)."""
    with _lock:
        entry = _entries.pop(name, None)
    if entry is None or not entry.ready.wait(TAKE_TIMEOUT_S):
        return None
    return entry.program


def _list_path(directory: Path, command: str) -> Path:
    return directory / f"recent-{command}.txt"


def start(directory: Path | None, command: str, load: Callable[[Path, dict], object]) -> None:
    """Load (with `load(path, options)`, which returns a compiled program or `None`) the programs
    the last run of `command` used, on a daemon thread. Nothing without a list or a store."""
    global _thread
    if directory is None or _thread is not None:
        return
    _stop.clear()
    with _lock:
        _used.clear()  # this command's own list (an earlier command of this process may differ)
    try:
        wanted = json.loads(_list_path(directory, command).read_text())
        items = [(str(n), dict(o)) for n, o in wanted.items()]
    except (OSError, ValueError, TypeError, AttributeError):  # no list yet, or a damaged one
        return
    queue = [(name, options, _Entry()) for name, options in items]
    with _lock:
        for name, _, entry in queue:
            _entries[name] = entry

    def work():
        # the thread keeps its own copy of the entries: one that `take` has popped (and waits
        # for) is still loaded, and every entry is set ready, also one skipped or failed
        for name, options, entry in queue:
            try:
                if not _stop.is_set():  # `finish` stops it
                    entry.program = load(directory / name, options)
            except Exception:  # noqa: BLE001 - the caller loads or exports it itself
                entry.program = None
            finally:
                entry.ready.set()

    _thread = threading.Thread(target=work, name="jaxstrain preload", daemon=True)
    _thread.start()


def finish(directory: Path | None, command: str, write: bool = True) -> None:
    """Stop the preloading thread (after the program it is loading) and, with `write` (a run
    that succeeded), write the list of the programs this run used for the next run of `command`
    (atomically; a read-only store keeps its old list)."""
    global _thread
    _stop.set()
    if _thread is not None:
        _thread.join()
        _thread = None
    with _lock:
        _entries.clear()
        used = dict(_used)
    if directory is None or not used or not write:
        return
    path = _list_path(directory, command)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(used))  # in the order of use: the order to load them
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
