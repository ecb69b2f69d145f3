"""What every command shares: the user-facing error, one-line messages, summaries, output."""

from __future__ import annotations

import sys


class InputError(ValueError):
    """A problem with an input or output file, already phrased for the user."""


def one_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


def field_arrays(field) -> dict:
    import numpy as np

    stretches = np.asarray(field.stretches)  # sliced by NumPy (a JAX slice compiles a program)
    return {
        "E1": np.asarray(field.E1),
        "E2": np.asarray(field.E2),
        "energy": np.asarray(field.energy),
        "J": np.asarray(field.J),
        "stretch1": stretches[..., 0],
        "stretch2": stretches[..., 1],
        "dir1": np.asarray(field.dir1),
        "dir2": np.asarray(field.dir2),
    }


def stats(x) -> dict:
    """min, max, mean, median and standard deviation of an array, as floats (for JSON)."""
    import numpy as np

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
        from .._util.atomic import json_text

        print(json_text(result))
    else:
        for line in lines:
            print(line)


def progress_enabled(args) -> bool:
    if args.progress is not None:
        return args.progress
    return (not args.json) and sys.stderr.isatty()


PROG = "jaxstrain"


def commit(args) -> None:
    """Move every output of the command into place (all or none), before reporting them."""
    args.outputs.commit()


def absolute(points, scale: float):
    """Positions in the input's units (undo the common power-of-4 scale)."""
    import numpy as np

    return np.asarray(points, dtype=np.float64) / scale


STRICT_EXIT = "exit status 3 (--no-strict: 0)"  # a relaxation did not converge, --strict (the default)


def strict_suffix(args) -> str:
    """What ends the warning about a relaxation that did not converge: the exit status it gives."""
    return f"; {STRICT_EXIT}" if args.strict else ""


def unconverged_status(args, failed: bool) -> int:
    """The exit status after a run: 3 where a relaxation did not converge under `--strict` (the
    default), else 0."""
    return 3 if failed and args.strict else 0


def outcome(code) -> str:  # an int or a NumPy integer
    from .._relax._results import RESULT_MESSAGES

    return f"result {code}: {RESULT_MESSAGES.get(int(code), 'unknown result code')}"
