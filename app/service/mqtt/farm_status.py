"""The farm's live status as the broker has it: every cell's retained ``pickpoint/<cell>/status``.

Each cell's link publishes its status retained (``online`` on every connection, ``offline``
at a clean shutdown, and ``offline`` with reason ``lost`` as its last will when it dies), so a
subscriber to ``pickpoint/+/status`` hears every cell's latest at once and each change after.
:class:`FarmStatus` keeps them for the farm page (``GET /farm/cells``, field ``mqtt``): the
store's heartbeats say what a cell last wrote, the broker says within its keep-alive that a
cell is gone. Read only: nothing is published and no command is heard here.
"""

from __future__ import annotations

import json
import logging
import threading
from dataclasses import dataclass

import paho.mqtt.client as paho

from app.service.mqtt.topics import PREFIX

log = logging.getLogger(__name__)

STATUS_FILTER = f"{PREFIX}/+/status"


@dataclass(frozen=True)
class CellStatus:
    state: str  # "online" or "offline"
    reason: str | None  # offline: "shutdown" (stopped) or "lost" (the broker's last will)
    time: float | None  # unix s, as the cell wrote it
    harvest: str | None  # the harvest state it announced when it came online


class FarmStatus:
    """See the module docstring; :meth:`subscribe` on each connection."""

    def __init__(self) -> None:
        self._cells: dict[str, CellStatus] = {}
        self._lock = threading.Lock()
        self.malformed = 0  # status messages that were not a status (logged)

    def subscribe(self, client: paho.Client) -> None:
        client.message_callback_add(STATUS_FILTER, self._heard)
        client.subscribe(STATUS_FILTER, qos=1)

    def get(self, cell: str) -> CellStatus | None:
        with self._lock:
            return self._cells.get(cell)

    def _heard(self, _c: paho.Client, _u: object, message: paho.MQTTMessage) -> None:
        cell = message.topic.split("/")[1]
        if not message.payload:  # a retained status cleared: the cell is forgotten
            with self._lock:
                self._cells.pop(cell, None)
            return
        try:
            body = json.loads(message.payload)
            status = CellStatus(
                state=str(body["state"]),
                reason=body.get("reason"),
                time=body.get("time"),
                harvest=body.get("harvest"),
            )
        except (ValueError, KeyError, TypeError) as e:
            self.malformed += 1
            log.warning("mqtt: a status on %s that is not one (%s): ignored", message.topic, e)
            return
        with self._lock:
            self._cells[cell] = status
