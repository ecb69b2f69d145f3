"""Atomic file output: write to a temporary file beside the target, then rename."""

from __future__ import annotations

import contextlib
import json
import os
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
    """Yield a temporary path in the target's folder; on success move it onto `path`.

    Built on `jaxstrain._io.atomic_output` (the mesh writers' helper): the
    suffix of `path` is kept, so writers that pick a format by extension work;
    on any exception the temporary file is removed and `path` is left as it
    was. Creates the folder if needed and gives the file the usual
    permissions (umask), not `mkstemp`'s 0600.
    """
    from ._io import atomic_output

    path = check_output(path, overwrite)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path, overwrite) as tmp:
        os.chmod(tmp, 0o666 & ~_umask())
        yield tmp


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
