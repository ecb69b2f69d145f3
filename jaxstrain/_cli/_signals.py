"""The command line's signals: Ctrl-C and SIGTERM end a run alike, temporaries removed."""

from __future__ import annotations

import contextlib
import os
import signal
import sys

from ._common import PROG


class _Terminated(BaseException):
    """SIGTERM (a timeout, a batch scheduler), raised in the main thread by its handler."""


def _raise_terminated(signum, frame):
    raise _Terminated


@contextlib.contextmanager
def _sigterm_raises():
    """While the command runs, SIGTERM raises `_Terminated` in this (the main) thread, so that
    it ends the run as Ctrl-C does; nothing where SIGTERM is ignored or off the main thread."""
    try:
        previous = signal.getsignal(signal.SIGTERM)
        if previous is not signal.SIG_IGN:
            signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:  # not the main thread: signals are not ours to handle
        previous = None
    try:
        yield
    finally:
        if previous not in (None, signal.SIG_IGN):
            signal.signal(signal.SIGTERM, previous)


def _interrupted(exit_now: bool, status: int = 130, what: str = "interrupted") -> int:
    """Ctrl-C (status 130) or SIGTERM (`status` 143, `what` "terminated"): remove every
    temporary output file, print one line, return or exit with `status`."""
    if exit_now:
        for sig in (signal.SIGINT, signal.SIGTERM):  # a second signal must not cut the cleanup
            signal.signal(sig, signal.SIG_IGN)
    atomic = sys.modules.get("jaxstrain._util.atomic")
    if atomic is not None:
        atomic.discard_all()
    with contextlib.suppress(Exception):
        sys.stdout.flush()
    lead = "\n" if sys.stderr.isatty() else ""  # off the line of a progress bar or ^C
    print(f"{lead}{PROG}: {what} (no output written)", file=sys.stderr, flush=True)
    if exit_now:
        os._exit(status)
    return status
