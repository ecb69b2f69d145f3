"""What every command shares: the user-facing error, one-line messages, summaries, output."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


class InputError(ValueError):
    """A problem with an input or output file, already phrased for the user."""


def one_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


def check_output_path(path, overwrite: bool, suffixes=None) -> Path:
    from .._util.atomic import check_output

    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise InputError(
            f"{p}: unsupported output format {p.suffix or '(no extension)'!r}; "
            f"use one of {', '.join(suffixes)}"
        )
    try:
        return check_output(p, overwrite)
    except FileExistsError as err:
        raise FileExistsError(f"{p}: output exists; pass --overwrite to replace it") from err


def field_arrays(field) -> dict:
    return {
        "E1": np.asarray(field.E1),
        "E2": np.asarray(field.E2),
        "energy": np.asarray(field.energy),
        "J": np.asarray(field.J),
        "stretch1": np.asarray(field.stretches[..., 0]),
        "stretch2": np.asarray(field.stretches[..., 1]),
        "dir1": np.asarray(field.dir1),
        "dir2": np.asarray(field.dir2),
    }


def stats(x) -> dict:
    """min, max, mean, median and standard deviation of an array, as floats (for JSON)."""
    x = np.asarray(x, float)
    return {
        "min": float(np.min(x)),
        "max": float(np.max(x)),
        "mean": float(np.mean(x)),
        "median": float(np.median(x)),
        "std": float(np.std(x)),
    }


def emit(args, result: dict, lines: list[str]) -> None:
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for line in lines:
            print(line)


def progress_enabled(args) -> bool:
    if args.progress is not None:
        return args.progress
    return (not args.json) and sys.stderr.isatty()


PROG = "jaxstrain"
