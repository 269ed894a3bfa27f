"""Background loops that never die silently: one mechanism for every thread of the service
(telemetry, perception, the 3D scene, the session recording) and of a command's recording.

:class:`Supervised` runs a loop's body in a daemon thread. When the body raises, the
exception is logged with its traceback, the body is started again after a backoff that
doubles from ``backoff_s`` up to ``max_backoff_s``, and after ``max_failures`` failures in a
row (a run of ``healthy_after_s`` without failing starts the count again) it gives up: the
thread is dead. :meth:`Supervised.problem` says what is wrong for ``/health`` (through
``Runtime.problems()``): restarting or recovering (with the cause) or dead; it clears once the
body has run ``healthy_after_s`` since its last failure. A body that returns while not told
to stop has finished on purpose (e.g. a recording stopped for disk space): no restart.

:class:`ErrorLog` is the loops' other shared part: a step that fails without ending the loop
(a camera read, a redraw, a recorded sample) is counted and logged, the same message again at
most every ``interval_s`` seconds.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

log = logging.getLogger(__name__)

BACKOFF_S = 0.5
MAX_BACKOFF_S = 30.0
MAX_FAILURES = 10
HEALTHY_AFTER_S = 5.0


def describe(e: BaseException) -> str:
    """``Type: message``, as problems and logs show an exception."""
    return f"{type(e).__name__}: {e}"


class Supervised:
    """A loop's thread, restarted when its body raises (see the module docstring).

    Args:
        name: the thread's name, and the loop's in logs and problems (e.g. ``telemetry``).
        body: ``body(stop)`` runs the loop until the event ``stop`` is set, then returns.
    """

    def __init__(
        self,
        name: str,
        body: Callable[[threading.Event], None],
        *,
        backoff_s: float = BACKOFF_S,
        max_backoff_s: float = MAX_BACKOFF_S,
        max_failures: int = MAX_FAILURES,
        healthy_after_s: float = HEALTHY_AFTER_S,
    ):
        self.name, self.body = name, body
        self.backoff_s, self.max_backoff_s = backoff_s, max_backoff_s
        self.max_failures, self.healthy_after_s = max_failures, healthy_after_s
        self.stopping = threading.Event()
        self.state = "new"  # running, restarting, finished, dead, stopped
        self.failures = 0  # in a row
        self.restarts = 0  # in all
        self.cause: str | None = None  # the last failure
        self.failed_at: float | None = None  # monotonic
        self.retry_at: float | None = None  # monotonic, while restarting
        self.resumed_at: float | None = None  # monotonic, the last restart
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        self.stopping.clear()
        self._thread = threading.Thread(target=self._main, name=self.name, daemon=True)
        self.state = "running"
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> bool:
        """Tell the body to stop and wait for it; False when it is still running."""
        self.stopping.set()
        if self._thread is None:
            return True
        self._thread.join(timeout)
        if self._thread.is_alive():
            log.warning("the %s thread did not stop within %.0f s", self.name, timeout)
            return False
        return True

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def problem(self) -> str | None:
        """What is wrong with the thread now, or None (see the module docstring)."""
        now = time.monotonic()
        if self.state == "dead":
            return f"the {self.name} thread is dead ({self.failures} failures): {self.cause}"
        if self.state == "restarting":
            left = max(0.0, (self.retry_at or now) - now)
            return (
                f"the {self.name} thread failed ({self.cause}); restarting in {left:.1f} s "
                f"(failure {self.failures} of {self.max_failures})"
            )
        if self.state == "running" and not self.alive and self._thread is not None:
            return f"the {self.name} thread is not running"
        recovering = self.resumed_at is not None and now - self.resumed_at < self.healthy_after_s
        if self.state == "running" and recovering:
            return f"the {self.name} thread restarted after a failure ({self.cause})"
        return None

    def _backoff(self) -> float:
        n = max(self.failures, 1)
        return min(self.max_backoff_s, self.backoff_s * 2 ** (n - 1))

    def _main(self) -> None:
        try:
            while not self.stopping.is_set():
                started = time.monotonic()
                try:
                    self.body(self.stopping)
                except Exception as e:
                    if not self._failed(e, started):
                        return
                    continue
                if not self.stopping.is_set():
                    log.info("the %s thread finished", self.name)
                    self.state = "finished"
                    return
            self.state = "stopped"
        except BaseException as e:  # not an Exception: the thread ends, visibly
            self.state, self.cause = "dead", describe(e)
            log.critical("the %s thread died: %s", self.name, self.cause)
            raise

    def _failed(self, e: Exception, started: float) -> bool:
        """Note and log a failure, wait out the backoff; False when the thread gives up."""
        now = time.monotonic()
        if now - started >= self.healthy_after_s:
            self.failures = 0  # it had run well: a new run of failures
        self.failures += 1
        self.cause, self.failed_at = describe(e), now
        if self.failures >= self.max_failures:
            self.state = "dead"
            log.critical(
                "the %s thread failed %d times in a row and is not restarted again: %s",
                self.name,
                self.failures,
                self.cause,
                exc_info=e,
            )
            return False
        wait = self._backoff()
        self.state, self.retry_at = "restarting", now + wait
        log.error(
            "the %s thread failed (%d in a row); restarting in %.1f s: %s",
            self.name,
            self.failures,
            wait,
            self.cause,
            exc_info=e,
        )
        if self.stopping.wait(wait):
            self.state = "stopped"
            return False
        self.restarts += 1
        self.state, self.retry_at = "running", None
        self.resumed_at = time.monotonic()  # recovering from here
        log.info("the %s thread restarts (restart %d)", self.name, self.restarts)
        return True


class ErrorLog:
    """A loop's failed steps: counted, the last kept, and logged (see the module docstring).

    Args:
        logger: the loop's logger.
        what: what failed, as the log line starts (e.g. ``"perception failed"``).
        interval_s: the same message is logged again at most this often.
    """

    def __init__(self, logger: logging.Logger, what: str, interval_s: float = 10.0):
        self.logger, self.what, self.interval_s = logger, what, interval_s
        self.errors = 0
        self.last_error: str | None = None
        self.last_error_at: float | None = None  # wall clock
        self._logged_at = -float("inf")

    def report(self, e: Exception, *, trace: bool = True) -> None:
        self.errors += 1
        message = describe(e)
        now = time.monotonic()
        if message != self.last_error or now - self._logged_at > self.interval_s:
            self.logger.error(
                "%s (%d so far): %s", self.what, self.errors, message, exc_info=e if trace else None
            )
            self._logged_at = now
        self.last_error, self.last_error_at = message, time.time()
