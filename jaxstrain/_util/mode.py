"""Whether this process is one-shot (the command line): each program it compiles runs once,
so compile speed matters more than run speed (see `compile.ONE_SHOT_RELAX`)."""

from __future__ import annotations

_one_shot = False


def set_one_shot(on: bool = True) -> None:
    """Prefer short compiles over fast runs. Programs are cached per option set, so the modes
    do not mix."""
    global _one_shot
    _one_shot = bool(on)


def one_shot() -> bool:
    """Whether `set_one_shot` is on."""
    return _one_shot
