"""Ctrl-C (issue 19, case 5): exit 130, one line, no partial files, at every stage: while importing,
while XLA compiles (a SIGINT there segfaulted, exit -11), and while a relaxation runs as one XLA
program with --no-progress (it was seen only after the relaxation ended, 92 s later at 600x400)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from jaxstrain._cli._parts import heart_frame

HEART0, HEART8 = heart_frame(0), heart_frame(8)


def _script() -> list[str]:
    exe = shutil.which("jaxstrain", path=str(Path(sys.executable).parent))
    return [exe] if exe else [sys.executable, "-m", "jaxstrain"]


class _Run:
    """The console script in a subprocess, its stderr read line by line as it comes."""

    def __init__(self, argv, tmp_path):
        env = dict(os.environ, JAXSTRAIN_COMPILATION_CACHE="0", JAX_LOG_COMPILES="1", JAX_PLATFORMS="cpu")
        # as a command typed at a terminal: a pytest started in the background (a shell's `&`,
        # some CI runners) ignores SIGINT and its children inherit that, so reset it to the
        # default and exec the command in the same process (no preexec_fn: fork in a
        # multithreaded process)
        reset = "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); os.execv(sys.argv[1], sys.argv[1:])"
        command = [sys.executable, "-c", reset] + _script()  # _script's program is an absolute path
        self.proc = subprocess.Popen(
            command + [str(a) for a in argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, env=env, cwd=tmp_path,
        )
        self.lines: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, predicate, timeout: float = 400.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and self.proc.poll() is None:
            if predicate(self):
                return True
            time.sleep(0.02)
        return False

    def threads(self) -> int:
        try:
            status = Path(f"/proc/{self.proc.pid}/status").read_text()
        except OSError:
            return 0
        return int(next(x.split()[1] for x in status.splitlines() if x.startswith("Threads:")))

    def interrupt(self, sig=signal.SIGINT) -> tuple[int, float, list[str]]:
        t0 = time.monotonic()
        self.proc.send_signal(sig)
        self.proc.wait(timeout=60)
        seconds = time.monotonic() - t0
        self.reader.join(timeout=10)
        ours = [x for x in self.lines if x.startswith("jaxstrain") or "Traceback" in x or "Error" in x]
        return self.proc.returncode, seconds, ours


def _check(run: _Run, out_dir: Path):
    code, seconds, lines = run.interrupt()
    assert code == 130, (code, run.lines[-20:])
    assert lines == ["jaxstrain: interrupted (no output written)"], run.lines[-20:]
    assert seconds < 5.0, seconds
    assert sorted(p.name for p in out_dir.iterdir()) == []  # no output, no temporary file


def _relax_argv(out_dir: Path, grid=(24, 20)):
    # --holes keep: the strip's level program at this grid (--holes auto caps the raw two-valve LV)
    return ["relax", HEART0, HEART8, "-o", out_dir / "r.npz", "--grid", *grid, "--no-progress", "--holes", "keep"]


@pytest.fixture
def out_dir(tmp_path):
    d = tmp_path / "out"
    d.mkdir()
    return d


def test_interrupt_while_importing(tmp_path, out_dir):
    """A traceback came out of the imports. The command runs in a worker thread (a second
    thread in the process) from its first import on: interrupt as soon as it exists."""
    run = _Run(_relax_argv(out_dir), tmp_path)
    assert run.wait_for(lambda r: r.threads() >= 2, timeout=60)
    assert not any("Compiling" in x for x in run.lines)  # still importing / reading
    _check(run, out_dir)


def test_interrupt_while_compiling(tmp_path, out_dir):
    """A SIGINT during XLA compilation gave a segfault (exit -11) with the cache off."""
    run = _Run(_relax_argv(out_dir, grid=(23, 19)), tmp_path)
    started = run.wait_for(lambda r: any("Compiling jit(relax_and_measure)" in x for x in r.lines))
    assert started, run.lines[-20:]
    time.sleep(0.5)
    assert not any("Finished XLA compilation of jit(relax_and_measure)" in x for x in run.lines)
    _check(run, out_dir)


@pytest.mark.slow
def test_interrupt_while_the_relaxation_runs_without_progress(tmp_path, out_dir):
    """With --no-progress the relaxation is one XLA program; Ctrl-C is seen at once anyway."""
    run = _Run(_relax_argv(out_dir, grid=(160, 120)), tmp_path)
    done = run.wait_for(lambda r: any("Finished XLA compilation of jit(relax_and_measure)" in x for x in r.lines))
    assert done, run.lines[-20:]
    time.sleep(1.0)
    assert run.proc.poll() is None  # still relaxing
    _check(run, out_dir)


def test_sigterm_removes_the_temporaries_as_ctrl_c_does(tmp_path, out_dir):
    """Issue 30, case 12: SIGTERM (a timeout, a batch scheduler) left the zero-byte temporaries
    `.r.XXXX.npz` / `.r.XXXX.png` that the command reserves before computing. Now as Ctrl-C:
    one line, no output, no temporary file, status 143 (128 + 15)."""
    run = _Run(_relax_argv(out_dir, grid=(22, 18)), tmp_path)
    reserved = run.wait_for(lambda r: len(list(out_dir.iterdir())) == 2)  # .npz and .png
    assert reserved, (sorted(p.name for p in out_dir.iterdir()), run.lines[-20:])
    code, _, lines = run.interrupt(signal.SIGTERM)
    assert code == 143, (code, run.lines[-20:])
    assert lines == ["jaxstrain: terminated (no output written)"], run.lines[-20:]
    assert sorted(p.name for p in out_dir.iterdir()) == []
