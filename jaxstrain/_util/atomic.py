"""Atomic file output: write to a temporary file beside the target, then rename.

Every file the library or the command line writes goes through `atomic_output`:

- the temporary file is created in the target's folder and given the mode a plain
  `open()` would give (`0o666` less the umask), not `mkstemp`'s 0600;
- a missing folder is an error (one rule for every format; nothing creates folders
  except the demo's `--out`);
- an existing target is replaced only with `overwrite`; a directory is never replaced;
- on any exception the temporary file is removed and the target is left as it was.

`OutputSet` groups the outputs of one command: every path is checked and reserved (a
temporary file created, which proves the folder writable) before anything is computed,
writers write into the reserved temporaries, and `commit` moves them all into place at
the end, so a command leaves all of its outputs or none. `discard_all` removes every
live temporary file (the command line calls it on Ctrl-C).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
import threading
from pathlib import Path

_LOCK = threading.RLock()  # held while temporaries are created, committed or discarded
_LIVE: set[str] = set()  # temporary files not yet moved into place or removed
_SETS: list[OutputSet] = []  # every open output set (of any thread)
_LOCAL = threading.local()  # .active: this thread's open output sets, innermost last
_REPLACE = "pass overwrite=True (--overwrite on the command line) to replace it"
_EXISTS = f"output exists; {_REPLACE}"


def file_mode() -> int:
    """The mode `open(path, "w")` gives a new file: `0o666` less the process umask."""
    return 0o666 & ~_umask()


def _umask() -> int:
    try:  # Linux >= 4.7: read it without changing it (os.umask is process-wide, not thread-safe)
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    with _LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def check_output(path, overwrite: bool = False) -> Path:
    """Check that `path` can be written: raises `IsADirectoryError`, `FileExistsError`
    (exists and not `overwrite`) or `FileNotFoundError` / `NotADirectoryError` (no such folder)."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path}: output is a directory, not a file")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: {_EXISTS}")
    parent = path.parent
    if not parent.exists():
        raise FileNotFoundError(f"{path}: folder {str(parent)!r} of the output does not exist")
    if not parent.is_dir():
        raise NotADirectoryError(f"{path}: {str(parent)!r} is not a folder")
    return path


def _active() -> list:
    if not hasattr(_LOCAL, "active"):
        _LOCAL.active = []
    return _LOCAL.active


def _new_temporary(path: Path) -> str:
    """A temporary file beside `path` (same suffix, usual permissions), registered as live."""
    with _LOCK:
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
        except OSError as err:
            raise type(err)(
                err.errno, f"{path}: cannot write in folder {str(path.parent)!r} ({err.strerror})"
            ) from None
        _LIVE.add(tmp)
    try:
        os.fchmod(fd, file_mode())
    finally:
        os.close(fd)
    return tmp


def _remove(tmp: str) -> None:
    with _LOCK:
        _LIVE.discard(tmp)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def _move_into_place(tmp: str, path: Path, overwrite: bool) -> None:
    """Rename `tmp` onto `path`; without `overwrite` a hard link, which fails rather than
    replace a file created meanwhile."""
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise FileExistsError(f"{path}: appeared while writing; {_REPLACE}") from None
    except OSError:  # no hard links on this file system
        if path.exists():
            raise FileExistsError(f"{path}: {_EXISTS}") from None
        os.replace(tmp, path)
        return
    os.unlink(tmp)


def discard_all() -> int:
    """Remove every live temporary file and cancel every open `OutputSet` (no later commit);
    returns how many files were removed.

    For an interrupt: waits for a commit in progress (a few renames) to finish first, so
    the outputs are then either all in place or none.
    """
    with _LOCK:
        for output_set in _SETS:
            output_set.cancelled = True
        n = 0
        for tmp in list(_LIVE):
            _remove(tmp)
            n += 1
        return n


class OutputSet:
    """The outputs of one command, written all or none.

    `reserve(path)` checks a path (not a directory, overwrite rule, folder exists and is
    writable) and creates its temporary file, before any computing. Inside `with
    output_set:` every `atomic_output` (so `write_mesh`, `save_figure`, ...) writes into
    the reserved temporary of its path (or reserves it then); `commit()` moves them all
    into place. Leaving the block without `commit()` (an error) removes the temporaries.
    """

    def __init__(self, overwrite: bool = False):
        self.overwrite = bool(overwrite)
        self.cancelled = False
        self._items: dict[Path, str] = {}

    def _check_cancelled(self) -> None:
        if self.cancelled:
            raise KeyboardInterrupt("the command was interrupted; its outputs are discarded")

    def _key(self, path) -> Path:
        return Path(os.path.abspath(path))

    def reserve(self, path, what: str = "output") -> Path:
        """Check `path` and create its temporary file now; returns `path` as a `Path`.

        Raises `ValueError` if two outputs of the command are one file.
        """
        self._check_cancelled()
        path = Path(path)
        key = self._key(path)
        if key in self._items:
            raise ValueError(f"{path}: two outputs of this command are the same file ({what})")
        check_output(path, self.overwrite)
        self._items[key] = _new_temporary(path)
        return path

    def temporary(self, path) -> str:
        """The temporary file of `path` (reserved now if it was not)."""
        key = self._key(path)
        if key not in self._items:
            self.reserve(path)
        return self._items[key]

    @property
    def paths(self) -> list[Path]:
        return list(self._items)

    def commit(self) -> None:
        """Move every temporary file into place (in reservation order)."""
        done: list[Path] = []
        with _LOCK:
            self._check_cancelled()
            try:
                for key, tmp in self._items.items():
                    _move_into_place(tmp, key, self.overwrite)
                    _LIVE.discard(tmp)
                    done.append(key)
            except BaseException:
                if not self.overwrite:  # remove what this commit created
                    for key in done:
                        with contextlib.suppress(OSError):
                            os.unlink(key)
                raise
            finally:
                self._items = {k: t for k, t in self._items.items() if k not in done}
                self.discard()

    def discard(self) -> None:
        """Remove the temporary files (nothing is moved into place)."""
        for tmp in self._items.values():
            _remove(tmp)
        self._items = {}

    def __enter__(self) -> OutputSet:
        with _LOCK:
            _SETS.append(self)
        _active().append(self)
        return self

    def __exit__(self, *exc) -> None:
        with contextlib.suppress(ValueError):
            _active().remove(self)
        with _LOCK, contextlib.suppress(ValueError):
            _SETS.remove(self)
        self.discard()


def reserve(path, overwrite: bool = False, what: str = "output") -> Path:
    """Reserve `path` in this thread's open `OutputSet` (checks it and creates its temporary
    file), or only `check_output` it when no set is open."""
    if _active():
        return _active()[-1].reserve(path, what)
    return check_output(path, overwrite)


@contextlib.contextmanager
def atomic_output(path, overwrite: bool = False):
    """Yield a temporary path beside `path` (same suffix); on success move it to `path`.

    Raises `FileExistsError` before writing if `path` exists and not
    `overwrite`, `FileNotFoundError` if its folder does not exist and
    `IsADirectoryError` for a directory; without `overwrite` the final step
    is a hard link, which fails rather than replace a file created meanwhile.
    The file gets the usual permissions (umask). On error the temporary file
    is removed and `path` is left untouched. Inside an active `OutputSet` the
    temporary file is the set's (its overwrite rule applies) and is moved
    into place by the set's `commit`.
    """
    path = Path(path)
    if _active():
        yield _active()[-1].temporary(path)
        return
    check_output(path, overwrite)
    tmp = _new_temporary(path)
    try:
        yield tmp
        with _LOCK:
            _move_into_place(tmp, path, overwrite)
            _LIVE.discard(tmp)
    finally:
        _remove(tmp)


@contextlib.contextmanager
def atomic_path(path, overwrite: bool = True):
    """`atomic_output` with `overwrite=True` by default (figures, summaries)."""
    with atomic_output(path, overwrite) as tmp:
        yield tmp


def write_text(path, text: str, overwrite: bool = True, *, newline: str | None = None) -> None:
    """Write `text` to `path` atomically."""
    with atomic_path(path, overwrite) as tmp, open(tmp, "w", encoding="utf-8", newline=newline) as fh:
        fh.write(text)


def json_safe(value):
    """`value` with every non-finite float (NaN, inf) replaced by `None` (JSON `null`) and NumPy
    scalars and arrays turned into Python numbers and lists."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, str | bytes):  # NumPy / JAX
        return json_safe(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return value


def json_text(data, indent: int | None = 2) -> str:
    """Strict JSON (`null` for NaN and inf, never the non-standard `NaN`)."""
    return json.dumps(json_safe(data), indent=indent, allow_nan=False)


def write_json(path, data, overwrite: bool = True) -> None:
    """Write `data` as indented strict JSON to `path` atomically."""
    write_text(path, json_text(data) + "\n", overwrite)
