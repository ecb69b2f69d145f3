"""The preloading thread of stored programs (`_util/preload.py`): `take` never waits forever."""

import json
import threading
import time

import pytest

from jaxstrain._util import preload

BOUND_S = 30.0  # a bound on waits, so that a hang fails the test instead of stopping the suite


def _until(condition) -> bool:
    """Poll `condition` until it holds or `BOUND_S` passes; whether it held."""
    end = time.monotonic() + BOUND_S
    while not condition():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


@pytest.fixture
def slow_store(tmp_path):
    """A store listing two programs, and a loader whose first load waits for `release`."""
    (tmp_path / "recent-test.txt").write_text(json.dumps({"a.jxp": {}, "b.jxp": {}}))
    loading, release = threading.Event(), threading.Event()

    def load(path, options):
        if path.name == "a.jxp":
            loading.set()
            release.wait(BOUND_S)
        return f"program {path.name}"

    yield tmp_path, load, loading, release
    release.set()
    preload.finish(tmp_path, "test", write=False)


def _take_in_thread(name):
    """`preload.take(name)` on a daemon thread; the thread and a list that gets its result."""
    got = []
    thread = threading.Thread(target=lambda: got.append(preload.take(name)), daemon=True)
    thread.start()
    return thread, got


def test_taking_an_entry_the_thread_has_not_reached_gets_it(slow_store):
    # the race of issue 30: `take` popped "b" while the thread was loading "a"; the thread
    # then skipped "b" and never set it ready, and `take` waited forever
    store, load, loading, release = slow_store
    preload.start(store, "test", load)
    assert loading.wait(BOUND_S)
    thread, got = _take_in_thread("b.jxp")
    assert _until(lambda: "b.jxp" not in preload._entries)  # popped before the thread reaches it
    release.set()
    thread.join(BOUND_S)
    assert not thread.is_alive(), "take waited for an entry the thread skipped"
    assert got == ["program b.jxp"]


def test_take_gives_up_after_its_timeout(slow_store, monkeypatch):
    # a thread stuck on an earlier program: the caller loads the file itself (None)
    store, load, loading, release = slow_store
    monkeypatch.setattr(preload, "TAKE_TIMEOUT_S", 0.05)
    preload.start(store, "test", load)
    assert loading.wait(BOUND_S)
    thread, got = _take_in_thread("b.jxp")
    thread.join(BOUND_S)
    assert not thread.is_alive() and got == [None]
    release.set()


def test_a_stopped_thread_sets_every_entry_ready(slow_store):
    # `finish` stops the thread after the program it is loading: the entries it skips are
    # still set ready, so a `take` of one of them does not wait
    store, load, loading, release = slow_store
    preload.start(store, "test", load)
    assert loading.wait(BOUND_S)
    with preload._lock:
        entry = preload._entries["b.jxp"]
    preload._stop.set()
    release.set()
    preload._thread.join(BOUND_S)
    assert entry.ready.is_set() and entry.program is None
