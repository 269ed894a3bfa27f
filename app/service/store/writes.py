"""Writes that must not be lost: a job's end, an attempt's outcome.

:class:`WriteQueue` tries each write at once. One that fails on the database (locked, disk
full, server gone) waits, in order, with every later write behind it, and a thread of its own
retries the head until the database takes it; so the history ends up complete and in order
once the database is back. :attr:`WriteQueue.problem` says what waits (``/health`` shows it).
A write that fails for any other reason (a bug: it can never succeed) is logged and dropped,
so that it cannot hold the others back for ever.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable

from sqlalchemy.exc import DBAPIError, OperationalError

log = logging.getLogger(__name__)

RETRY_EVERY_S = 0.5
RETRYABLE = (OperationalError, DBAPIError, OSError)  # the database, not the write, failed


def first_line(e: BaseException) -> str:
    """An exception's message, its first line only (SQLAlchemy appends the SQL and its
    parameters), or its type's name when it has none."""
    return str(e).splitlines()[0] if str(e) else type(e).__name__


class WriteQueue:
    """Ordered writes with retry (see the module docstring). ``close()`` stops the retries."""

    def __init__(self, retry_every: float = RETRY_EVERY_S):
        self.retry_every = retry_every
        self._pending: deque[tuple[str, Callable[[], object]]] = deque()
        self._lock = threading.Lock()  # held while a write runs: one at a time, in order
        self._closed = threading.Event()
        self._wake = threading.Event()
        self.last_error: str | None = None
        self.retried = 0  # writes that went through on a retry
        self._thread = threading.Thread(target=self._retry, name="store-writes", daemon=True)
        self._thread.start()

    @property
    def waiting(self) -> int:
        return len(self._pending)

    @property
    def problem(self) -> str | None:
        """What waits and why, or None when every write went through."""
        if not self._pending:
            return None
        what = self._pending[0][0]
        return (
            f"the store refuses writes: {len(self._pending)} waiting to be retried (first: "
            f"{what}; last error: {self.last_error})"
        )

    def submit(self, what: str, write: Callable[[], object]) -> bool:
        """Write now if nothing waits and the database takes it (True); else keep it, in
        order, for the retries (False). ``what`` names it in logs and ``problem``."""
        with self._lock:
            if not self._pending and self._try(what, write):
                return True
            self._pending.append((what, write))
        self._wake.set()
        return False

    def flush(self) -> bool:
        """Retry what waits, in order; True once nothing waits."""
        with self._lock:
            while self._pending:
                what, write = self._pending[0]
                if not self._try(what, write):
                    return False
                self._pending.popleft()
                self.retried += 1
                log.info("store: %s written on a retry", what)
            self.last_error = None
            return True

    def _try(self, what: str, write: Callable[[], object]) -> bool:
        try:
            write()
        except RETRYABLE as e:
            message = f"{type(e).__name__}: {first_line(e)}"
            if message != self.last_error:
                log.error("store: %s failed, kept to retry: %s", what, message)
            self.last_error = message
            return False
        except Exception:
            log.exception("store: %s cannot be written (dropped)", what)
        return True

    def _retry(self) -> None:
        while not self._closed.is_set():
            self._wake.wait(self.retry_every)
            self._wake.clear()
            if self._pending:
                self.flush()
                if self._pending:
                    self._closed.wait(self.retry_every)

    def close(self, timeout: float = 5.0) -> None:
        """Stop the retries (waiting up to ``timeout`` s for one under way), flush once more;
        what still waits is logged, write by write."""
        self._closed.set()
        self._wake.set()
        self._thread.join(timeout)
        if not self.flush():
            for what, _ in self._pending:
                log.error("store: %s was never written (the database refused it)", what)
