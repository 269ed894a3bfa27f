"""The stop path's raised CPU priority (``app/service/priority.py``): only the raised thread,
never what it starts afterwards, and a system that refuses leaves everything as it was."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import threading

import pytest

from app.service import priority

pytestmark = pytest.mark.skipif(
    not hasattr(os, "SCHED_RESET_ON_FORK"), reason="per-thread priorities are Linux's"
)


def _nice() -> int:
    return os.getpriority(os.PRIO_PROCESS, 0)  # 0: the calling thread, on Linux


def _in_thread(fn):
    """``fn()``'s result, run on a thread of its own (the test's thread keeps its priority)."""
    out: list = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join(10)
    return out[0]


def _may_raise() -> bool:
    """Whether this process may lower a niceness (root or CAP_SYS_NICE), asked of a child."""
    probe = "import os; os.setpriority(os.PRIO_PROCESS, 0, -1)"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


@pytest.fixture(autouse=True)
def _fresh_refusal(monkeypatch):
    monkeypatch.setattr(priority, "_refused", threading.Event())


def test_only_the_raised_thread_runs_raised_not_what_it_starts():
    def raise_then_start() -> tuple[bool, int, int, int]:
        before = _nice()
        raised = priority.raise_this_thread(what="a test thread")
        child = _in_thread(_nice)  # a thread started after: the ordinary priority
        proc = subprocess.run(
            [sys.executable, "-c", "import os; print(os.getpriority(os.PRIO_PROCESS, 0))"],
            capture_output=True,
            text=True,
            check=True,
        )
        return raised, before, _nice(), child, int(proc.stdout)

    raised, before, after, child, proc = _in_thread(raise_then_start)
    assert raised == _may_raise()
    assert after == (priority.STOP_NICE if raised else before)
    # neither a thread nor a process started after inherits it (a raised niceness is reset to
    # the ordinary 0 in them; without the raise they keep this thread's, whatever it was)
    ordinary = 0 if raised else before
    assert child == ordinary and proc == ordinary
    assert _nice() == before  # the test's own thread untouched


def test_a_refusal_leaves_the_priority_says_so_once_and_stops_asking(monkeypatch, caplog):
    calls = []

    def refuse(*args):
        calls.append(args)
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "setpriority", refuse)
    with caplog.at_level(logging.INFO, logger="app.service.priority"):
        first = _in_thread(lambda: (priority.raise_this_thread(what="the event loop"), _nice()))
        second = _in_thread(lambda: priority.raise_this_thread(what="the halt threads"))
    assert first == (False, _in_thread(_nice)) and second is False  # (left as it was)
    assert len(calls) == 1  # asked once
    said = [r.getMessage() for r in caplog.records]
    assert len(said) == 1 and "CAP_SYS_NICE" in said[0] and "the event loop" in said[0]


@pytest.mark.parametrize("on", [True, False])
def test_the_halt_threads_run_raised_when_the_setting_asks(tmp_path, on):
    from app.service.runtime import Runtime
    from tests.fixtures.service import make_settings

    runtime = Runtime(make_settings(tmp_path, stop_priority=on))
    try:
        nice = runtime._halts.submit(_nice).result(10)
    finally:
        runtime._halts.shutdown()
    ordinary = _in_thread(_nice)  # what a thread started here gets
    assert nice == (priority.STOP_NICE if on and _may_raise() else ordinary)


@pytest.mark.parametrize("on", [True, False])
def test_the_service_raises_its_event_loop_when_the_setting_asks(tmp_path, monkeypatch, on):
    import asyncio

    import app.service.main as main
    from tests.fixtures.service import offline_client

    raised = []

    def record(*args, what: str) -> bool:
        loop = asyncio.get_running_loop()  # raises off the event loop
        raised.append((what, loop is not None))
        return True

    monkeypatch.setattr(main, "raise_this_thread", record)
    with offline_client(tmp_path, stop_priority=on) as client:
        assert client.get("/api/v1/health").status_code == 200
    assert raised == ([("the event loop", True)] if on else [])
