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
    """Yield a temporary path in the target's folder; on success move it onto `path`.

    Built on `jaxstrain._io.atomic_output` (the mesh writers' helper): the
    suffix of `path` is kept, so writers that pick a format by extension work;
    on any exception the temporary file is removed and `path` is left as it
    was. Creates the folder if needed and gives the file the usual
    permissions (umask), not `mkstemp`'s 0600.
    """
    from .atomic import atomic_output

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


# -- writing -------------------------------------------------------------------
@contextlib.contextmanager
def atomic_output(path, overwrite: bool = False):
    """Yield a temporary path beside `path` (same suffix); on success move it to `path`.

    Raises `FileExistsError` before writing if `path` exists and not
    `overwrite`; without `overwrite` the final step is a hard link, which
    fails rather than replace a file created meanwhile. On error the
    temporary file is removed and `path` is left untouched.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{str(path)!r} is a directory, not a file")
    if path.exists() and not overwrite:
        raise FileExistsError(f"{str(path)!r} exists; pass overwrite=True to replace it")
    if not path.parent.exists():
        raise FileNotFoundError(f"folder {str(path.parent)!r} of the output does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield tmp
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise FileExistsError(
                    f"{str(path)!r} appeared while writing; pass overwrite=True to replace it"
                ) from None
            except OSError:  # no hard links on this file system
                if path.exists():
                    raise FileExistsError(
                        f"{str(path)!r} exists; pass overwrite=True to replace it"
                    ) from None
                os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
