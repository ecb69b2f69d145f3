"""Atomic file output: write to a temporary file beside the target, then rename."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path


def check_output(path, overwrite: bool = False) -> Path:
    """Refuse to replace an existing `path` unless `overwrite`; raises `FileExistsError`."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: output exists (use --overwrite to replace it)")
    if path.exists() and path.is_dir():
        raise IsADirectoryError(f"{path}: output is a directory")
    return path


@contextlib.contextmanager
def atomic_path(path, overwrite: bool = True):
    """Yield a temporary path in the target's folder; on success rename it onto `path`.

    The suffix of `path` is kept (writers that pick a format by extension
    work). On any exception the temporary file is removed and `path` is left
    as it was.
    """
    path = check_output(path, overwrite)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path, text: str, overwrite: bool = True) -> None:
    """Write `text` to `path` atomically."""
    with atomic_path(path, overwrite) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write(text)


def write_json(path, data, overwrite: bool = True) -> None:
    """Write `data` as indented JSON to `path` atomically."""
    write_text(path, json.dumps(data, indent=2, sort_keys=False) + "\n", overwrite)
