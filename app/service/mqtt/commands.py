"""Commands over MQTT: only ``stop``, and only with ``settings.mqtt_commands`` on (the settings
refuse it without the broker's credentials; the broker's ACL decides who may publish there).

Off (the default), the cell subscribes to nothing. On, it subscribes to
``pickpoint/<cell>/commands/stop`` (QoS 1). Any message there stops the cell, whatever its
payload (a JSON object with ``reason`` and ``by``, both optional, named in the stop's reason; a
payload that is not one is the reason), except two: a retained one, which would stop the cell
again at every reconnection (refused and logged), and an empty one, which is how MQTT clears a
retained message (ignored). The stop goes through
:meth:`app.service.runtime.Runtime.trip_stop`, the path of ``POST /stop``: the latch at once,
then the halt on the halt thread; it holds until the operator resets it (``POST /home``, or
resume / cancel of the job). The outcome is an event, ``command.stop`` (``ok``, ``reason``,
``error``), on the bus: the dashboard and the ``events`` topic both get it.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, Protocol

import paho.mqtt.client as paho

from app.service.mqtt.topics import Topics

log = logging.getLogger(__name__)

MAX_TEXT = 200  # characters of reason and by kept


class Stoppable(Protocol):
    def trip_stop(self, reason: str = ...) -> tuple[Future, Future]: ...


class Commands:
    """The stop command of one cell (see the module docstring). ``announce(type, data)``
    publishes an event on the service's bus."""

    def __init__(self, cell: str, service: Stoppable, announce: Callable[[str, Any], None]):
        self.topic, self.service, self.announce = Topics(cell).stop, service, announce
        self.obeyed = 0
        self.refused = 0

    def subscribe(self, client: paho.Client) -> None:
        """On each connection (a clean session subscribes nothing by itself)."""
        client.message_callback_add(self.topic, self._on_stop)
        client.subscribe(self.topic, qos=1)

    def _on_stop(self, _c: paho.Client, _u: object, message: paho.MQTTMessage) -> None:
        if not message.payload:
            log.info("mqtt: an empty message on %s (a retained stop cleared): ignored", self.topic)
            return
        if message.retain:
            self.refused += 1
            log.warning("mqtt: a retained stop on %s is refused (clear it)", self.topic)
            self.announce("command.stop", {"ok": False, "error": "a retained stop is refused"})
            return
        reason = f"MQTT stop: {_text(message.payload)}"
        log.warning("mqtt: %s", reason)
        try:
            preempted, _held = self.service.trip_stop(reason)
        except Exception as e:  # NoCell: nothing to stop
            self.refused += 1
            self.announce("command.stop", {"ok": False, "reason": reason, "error": str(e)})
            return
        self.obeyed += 1
        preempted.add_done_callback(lambda f: self._done(f, reason))

    def _done(self, preempted: Future, reason: str) -> None:
        e = preempted.exception()
        error = None if e is None else f"the stop is latched, but halting failed: {e}"
        self.announce("command.stop", {"ok": e is None, "reason": reason, "error": error})


def _text(payload: bytes) -> str:
    """``<reason> (by <by>)`` from the payload, or what can be read of it."""
    try:
        body = json.loads(payload)
    except ValueError:
        body = {"reason": payload.decode(errors="replace")}
    if not isinstance(body, dict):
        body = {"reason": str(body)}
    reason = str(body.get("reason") or "no reason given")[:MAX_TEXT]
    by = body.get("by")
    return f"{reason} (by {str(by)[:MAX_TEXT]})" if by else reason
