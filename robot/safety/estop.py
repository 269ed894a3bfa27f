"""The cell's emergency stop, latched as Franka's own is: once tripped, it holds until it is
explicitly released, and every arm and gripper command is refused meanwhile.

One :class:`StopLatch` is shared by the arm and the hand of a cell. A motion is checked against
it and commanded inside :meth:`StopLatch.clear_to_move`, under the latch's lock, and
:meth:`StopLatch.trip` takes the same lock, so a stop and a motion start are ordered: either
the stop comes first and the motion is refused, or the motion was commanded first and the stop
that follows halts it. The lock is held only while a command is handed to the robot (franky's
asynchronous ``move``: well under a millisecond), never while a path is checked or planned,
so a stop never waits behind a check.

The latch is a state of the cell, not of a job: the service trips it from ``POST /stop``
whatever runs, and the operator releases it (resume, home or cancel).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from contextlib import contextmanager

log = logging.getLogger(__name__)


class StopLatch:
    """A latched stop (see the module docstring). Safe from any thread."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._tripped = False
        self._reason = ""
        self.trips = 0  # how often it went from released to tripped
        self.stamp = 0  # how often trip() was called: a release issued before a stop is void
        self.releases = 0  # how often it was released: no motion started while this holds
        self.refused = 0  # commands refused while it was tripped

    @property
    def tripped(self) -> bool:
        return self._tripped

    @property
    def reason(self) -> str:
        """Why it was last tripped ("" while it is released)."""
        return self._reason if self._tripped else ""

    def trip(self, reason: str = "emergency stop") -> bool:
        """Latch the stop; returns True if it was released before (False: already tripped).
        The caller then halts the hardware (the latch only refuses what comes next)."""
        with self._lock:
            first = not self._tripped
            self._tripped, self.stamp = True, self.stamp + 1
            if first:
                self._reason, self.trips = reason, self.trips + 1
        if first:
            log.warning("stop latched: %s", reason)
        return first

    def release(self, by: str, *, stamp: int | None = None) -> bool:
        """Release the stop (``by`` says who: "resume", "home", "cancel"); True if it was
        tripped. With ``stamp`` (:attr:`stamp` when the operator gave the command), a stop
        that came after the command keeps the latch tripped: the stop wins."""
        with self._lock:
            if stamp is not None and stamp != self.stamp:
                log.warning("%s came before the latest stop: the stop holds", by)
                return False
            was, self._tripped = self._tripped, False
            self.releases += was
        if was:
            log.warning("stop released by %s", by)
        return was

    @contextmanager
    def clear_to_move(self, action: str, refused: type[Exception]) -> Iterator[None]:
        """Hold the latch while ``action`` is commanded; raise ``refused`` (nothing commanded)
        if the stop is latched. Keep the body to handing the command over."""
        with self._lock:
            if self._tripped:
                self.refused += 1
                raise refused(
                    f"{action} refused: the cell is stopped ({self._reason}) until the operator "
                    "resets it (resume, home or cancel)"
                )
            yield
