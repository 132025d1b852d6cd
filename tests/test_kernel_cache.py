"""The kernel compiled once: one process under the lock, the others wait; a failed compile said once."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import pytest

from gameflight.errors import EngineError
from gameflight.sim import kernel, kernel_cache


@pytest.fixture
def fresh_state(monkeypatch):
    """This process as if it had not loaded the kernel yet (restored afterwards)."""
    monkeypatch.setattr(kernel_cache, "_STATE", None)


def test_a_failed_compile_raises_its_reason_once_and_then_at_once(fresh_state, monkeypatch):
    calls = []

    def broken():
        calls.append(1)
        raise RuntimeError("Failed in nopython mode pipeline (step: nopython frontend)\nmore detail")

    monkeypatch.setattr(kernel, "warm_up", broken)
    with pytest.raises(EngineError, match=r"failed to compile \(numba\): RuntimeError: Failed in nopython mode"):
        kernel_cache.ensure_compiled()
    with pytest.raises(EngineError, match="Failed in nopython mode") as second:
        kernel_cache.ensure_compiled()
    assert calls == [1]  # the second call did not try again
    assert "more detail" not in str(second.value)  # one line: the reason, not numba's whole report


def test_a_failure_learnt_from_another_process_is_not_tried_again(fresh_state, monkeypatch):
    monkeypatch.setattr(kernel, "warm_up", lambda: pytest.fail("must not compile"))
    kernel_cache.mark_failed("the SITL engine failed to compile (numba): TypingError: x")
    with pytest.raises(EngineError, match="TypingError: x"):
        kernel_cache.ensure_compiled()


def _hold_the_lock() -> subprocess.Popen:
    """A real second process that takes the lock (as one compiling would) and keeps it until a line on stdin."""
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import fcntl, sys, time\n"
            f"fh = open({kernel_cache.lock_path()!r}, 'a+')\n"
            "fcntl.flock(fh, fcntl.LOCK_EX)\n"
            "print('held', flush=True)\n"
            "sys.stdin.readline()\n",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert holder.stdout.readline().strip() == "held"
    return holder


def test_a_fresh_environment_waits_for_the_process_that_compiles_and_then_loads_its_cache(fresh_state, monkeypatch):
    """No cache yet, another process holds the lock: this one says "wait", blocks until the other lets go (its
    cache written), and then loads it without compiling again."""
    cache = {"written": False}
    monkeypatch.setattr(kernel, "compiled_in_cache", lambda: cache["written"])
    holder = _hold_the_lock()
    try:
        said: list[str] = []
        done = threading.Event()
        worker = threading.Thread(target=lambda: (kernel_cache.ensure_compiled(notify=said.append), done.set()))
        worker.start()
        deadline = time.monotonic() + 30.0
        while "wait" not in said and time.monotonic() < deadline:
            time.sleep(0.01)
        assert said == ["wait"]
        assert not done.wait(0.3)  # still blocked: the other process holds the lock
        cache["written"] = True  # what the other process did before it let go
        holder.stdin.write("\n")
        holder.stdin.flush()
        assert done.wait(120.0)
        worker.join()
        assert kernel_cache._STATE is True
    finally:
        holder.kill()
        holder.wait()


def test_with_a_cache_loading_takes_no_turn(fresh_state, monkeypatch):
    """Loads need no turn-taking: with the cache written, a held lock does not delay this process."""
    monkeypatch.setattr(kernel, "compiled_in_cache", lambda: True)
    holder = _hold_the_lock()
    try:
        said: list[str] = []
        kernel_cache.ensure_compiled(notify=said.append)
        assert said == [] and kernel_cache._STATE is True
    finally:
        holder.kill()
        holder.wait()
