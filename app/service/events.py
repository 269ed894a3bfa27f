"""The event bus: any thread publishes ``(type, data)``; every WebSocket client gets it as JSON.

``publish`` never blocks and never waits for a client: the message is serialised once, then
offered to each subscriber's bounded queue on that subscriber's event loop. A full queue drops
the message for that subscriber only (counted in ``dropped``); a subscriber whose queue stays
full for ``slow_after_s`` is flagged ``overflowed`` so its connection can be closed.

Message format: ``{"type": str, "time": unix seconds, "cell": the cell's id, "data": {...}}``
(``cell`` is in the envelope, so every event carries it; a bus made without one leaves it
out). Types in use:
``telemetry`` (robot, harvest state, fruits, at the telemetry rate), ``arm.stopped``,
``arm.homing``, ``arm.homed``, ``arm.error``, ``model.training``, ``model.trained``,
``model.training_failed``; the harvest controller adds ``harvest.*``.

In-process consumers (the 3D scene, the recorder) :meth:`EventBus.listen` instead: their
callback gets ``(type, data)`` in the publisher's thread, so it must only take note and return
(an exception in it is logged and never reaches the publisher).
"""

from __future__ import annotations

import asyncio
import datetime as dt
import json
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)


def to_json(obj: Any) -> str:
    """JSON with numpy arrays and scalars, datetimes and paths as plain values."""
    return json.dumps(obj, default=_plain, allow_nan=False, separators=(",", ":"))


def event_json(type: str, data: Any = None, *, cell: str | None = None) -> str:
    """One message: ``{"type", "time" (unix s), "cell", "data"}`` as JSON text."""
    if cell is None:
        return to_json({"type": type, "time": time.time(), "data": data})
    return to_json({"type": type, "time": time.time(), "cell": cell, "data": data})


def _plain(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, dt.datetime):
        return o.isoformat()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


class Subscription:
    """One subscriber's bounded queue, living on its event loop."""

    def __init__(self, loop: asyncio.AbstractEventLoop, maxsize: int, slow_after_s: float):
        self.loop = loop
        self.queue: asyncio.Queue[str] = asyncio.Queue(maxsize)
        self.overflowed = asyncio.Event()
        self.dropped = 0
        self.delivered = 0
        self._slow_after_s = slow_after_s
        self._full_since: float | None = None

    async def get(self) -> str:
        text = await self.queue.get()
        self.delivered += 1
        return text

    def offer(self, text: str) -> None:
        """Queue ``text``, or drop it when the queue is full (call on :attr:`loop`)."""
        try:
            self.queue.put_nowait(text)
            self._full_since = None
        except asyncio.QueueFull:
            self.dropped += 1
            now = time.monotonic()
            if self._full_since is None:
                self._full_since = now
            elif now - self._full_since > self._slow_after_s:
                self.overflowed.set()


class EventBus:
    """Publish from any thread; subscribe from an event loop (see the module docstring)."""

    def __init__(self, *, slow_after_s: float = 5.0, cell: str | None = None):
        self.slow_after_s, self.cell = slow_after_s, cell
        self._subs: set[Subscription] = set()
        self._listeners: list[Callable[[str, Any], None]] = []
        self._lock = threading.Lock()
        self.published = 0

    @property
    def subscribers(self) -> int:
        return len(self._subs)

    def subscribe(self, maxsize: int = 64) -> Subscription:
        """A new subscription on the running event loop."""
        sub = Subscription(asyncio.get_running_loop(), maxsize, self.slow_after_s)
        with self._lock:
            self._subs.add(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        with self._lock:
            self._subs.discard(sub)

    def listen(self, callback: Callable[[str, Any], None]) -> None:
        """Call ``callback(type, data)`` for every event but telemetry, in the publishing
        thread (see the module docstring)."""
        with self._lock:
            self._listeners.append(callback)

    def unlisten(self, callback: Callable[[str, Any], None]) -> None:
        with self._lock:
            if callback in self._listeners:
                self._listeners.remove(callback)

    def publish(self, type: str, data: Any = None) -> None:
        """Send ``{"type", "time", "data"}`` to every subscriber; never blocks."""
        with self._lock:
            subs = list(self._subs)
            listeners = list(self._listeners) if type != "telemetry" else []
        self.published += 1
        for callback in listeners:
            try:
                callback(type, data)
            except Exception:
                log.exception("an event listener failed on %s", type)
        if not subs:
            return
        text = event_json(type, data, cell=self.cell)
        for sub in subs:
            try:
                sub.loop.call_soon_threadsafe(sub.offer, text)
            except RuntimeError:  # its loop has closed: the client is gone
                log.info("dropping a subscriber whose event loop has closed")
                self.unsubscribe(sub)
