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


def test_a_process_waits_for_the_one_that_holds_the_lock_and_then_loads(fresh_state):
    """A real second process holds the lock (as one compiling would): this one says "wait", blocks until the
    other lets go, and then loads the kernel."""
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
    try:
        assert holder.stdout.readline().strip() == "held"
        said: list[str] = []
        done = threading.Event()
        worker = threading.Thread(target=lambda: (kernel_cache.ensure_compiled(notify=said.append), done.set()))
        worker.start()
        deadline = time.monotonic() + 30.0
        while "wait" not in said and time.monotonic() < deadline:
            time.sleep(0.01)
        assert said == ["wait"]
        assert not done.wait(0.3)  # still blocked: the other process holds the lock
        holder.stdin.write("\n")
        holder.stdin.flush()
        assert done.wait(120.0)
        worker.join()
        assert kernel_cache._STATE is True
    finally:
        holder.kill()
        holder.wait()
