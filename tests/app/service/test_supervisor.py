"""The supervisor of the service's threads (app.service.supervisor): a body that raises is logged
with its traceback and restarted after a backoff that doubles up to its bound, its problem names
the cause while it restarts and clears once it has run well, it gives up after a bounded run
of failures, and a stop ends it at once, even in a backoff."""

from __future__ import annotations

import logging
import threading
import time

import pytest

from app.service.supervisor import ErrorLog, Supervised


def wait_for(fn, timeout=10.0, what="the condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if fn():
            return
        time.sleep(0.01)
    pytest.fail(f"{what} within {timeout} s")


class Flaky:
    """A loop body that fails its first ``fails`` runs, then runs until told to stop."""

    def __init__(self, fails: int):
        self.fails, self.runs, self.healthy = fails, 0, threading.Event()

    def __call__(self, stop: threading.Event) -> None:
        self.runs += 1
        if self.runs <= self.fails:
            raise RuntimeError(f"Flush timed out (run {self.runs})")
        self.healthy.set()
        stop.wait()


def test_a_failing_body_is_logged_restarted_and_its_problem_clears(caplog):
    body = Flaky(2)
    s = Supervised("recorder", body, backoff_s=0.2, healthy_after_s=2.0)
    with caplog.at_level(logging.ERROR, logger="app.service.supervisor"):
        s.start()
        wait_for(lambda: s.state == "restarting", what="a restart")
        problem = s.problem()
        assert "recorder thread failed" in problem and "Flush timed out (run 1)" in problem
        wait_for(body.healthy.is_set, what="the third run")
    assert s.restarts == 2 and s.alive
    assert "restarted after a failure" in s.problem() and "run 2" in s.problem()
    wait_for(lambda: s.problem() is None, 5, "the problem to clear")
    failures = [r for r in caplog.records if "recorder thread failed" in r.getMessage()]
    assert len(failures) == 2 and all(r.exc_info for r in failures)  # with the traceback
    assert s.stop(2) and s.state == "stopped" and not s.alive


def test_backoff_doubles_to_its_bound_and_the_thread_gives_up():
    retries = []
    s = Supervised("telemetry", Flaky(99), backoff_s=0.1, max_backoff_s=0.4, max_failures=5)
    s.start()
    while s.state != "dead":
        if s.state == "restarting" and (not retries or retries[-1][0] != s.failures):
            retries.append((s.failures, s.retry_at - s.failed_at))
        time.sleep(0.001)
    assert [n for n, _ in retries] == [1, 2, 3, 4]
    assert [round(w, 3) for _, w in retries] == [0.1, 0.2, 0.4, 0.4]
    wait_for(lambda: not s.alive, what="the dead thread to end")  # it logs, then returns
    assert s.body.runs == 5
    assert s.problem() == (
        "the telemetry thread is dead (5 failures): RuntimeError: Flush timed out (run 5)"
    )


def test_a_run_that_went_well_starts_the_count_again():
    runs = []

    def body(stop):
        runs.append(time.monotonic())
        if len(runs) < 4:
            time.sleep(0.15)  # longer than healthy_after_s: each failure is the first
            raise OSError("again")
        stop.wait()

    s = Supervised("scene", body, backoff_s=0.01, max_failures=2, healthy_after_s=0.1)
    s.start()
    wait_for(lambda: len(runs) == 4, what="four runs")
    assert s.state == "running" and s.failures == 1 and s.restarts == 3
    s.stop(2)


def test_a_stop_in_the_backoff_ends_the_thread_at_once():
    s = Supervised("perception", Flaky(1), backoff_s=30.0)
    s.start()
    wait_for(lambda: s.state == "restarting", what="a restart")
    t0 = time.monotonic()
    assert s.stop(5)
    assert time.monotonic() - t0 < 1.0 and s.state == "stopped" and s.problem() is None


def test_a_body_that_returns_has_finished_and_is_not_restarted():
    calls = []
    s = Supervised("recorder", lambda stop: calls.append(1))
    s.start()
    wait_for(lambda: not s.alive, what="the end")
    time.sleep(0.1)
    assert calls == [1] and s.state == "finished" and s.problem() is None


def test_the_error_log_logs_a_new_message_at_once_and_a_repeated_one_seldom(caplog):
    errors = ErrorLog(logging.getLogger("test.loop"), "a step failed", interval_s=60)
    with caplog.at_level(logging.ERROR, logger="test.loop"):
        for e in (ValueError("a"), ValueError("a"), ValueError("a"), KeyError("b")):
            errors.report(e)
    assert [r.getMessage() for r in caplog.records] == [
        "a step failed (1 so far): ValueError: a",
        "a step failed (4 so far): KeyError: 'b'",
    ]
    assert errors.errors == 4 and errors.last_error == "KeyError: 'b'"
