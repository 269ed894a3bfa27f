"""The MQTT vocabulary: one module owns the topics and the messages' JSON (docs/mqtt.md).

Every message is a UTF-8 JSON object with ``cell`` and ``time`` (unix seconds, when it was
built). The topics of a cell ``<cell>`` (``settings.cell_id``):

- ``pickpoint/<cell>/attempts``: QoS 1, not retained, one message per attempt whose final
  outcome is stored (:func:`attempt_message`), through the on-disk outbox;
- ``pickpoint/<cell>/status``: QoS 1, retained: ``online`` on connecting, ``offline`` on a clean
  shutdown, and ``offline`` as the broker's last will when the cell vanishes
  (:func:`status_message`);
- ``pickpoint/<cell>/telemetry``: QoS 0, at most ``mqtt_telemetry_hz`` (:func:`telemetry_message`);
- ``pickpoint/<cell>/events``: QoS 0, the service's events but telemetry, best effort;
- ``pickpoint/<cell>/commands/stop``: subscribed only with ``mqtt_commands`` (:mod:`.commands`).
"""

from __future__ import annotations

import datetime as dt
import json
import time
from dataclasses import dataclass
from typing import Any, Protocol

from app import __version__
from app.service.events import to_json

PREFIX = "pickpoint"
SCHEMA = 1  # every message's "schema": a consumer refuses a larger one it does not know


@dataclass(frozen=True)
class Topics:
    """The topics of one cell."""

    cell: str

    @property
    def attempts(self) -> str:
        return f"{PREFIX}/{self.cell}/attempts"

    @property
    def status(self) -> str:
        return f"{PREFIX}/{self.cell}/status"

    @property
    def telemetry(self) -> str:
        return f"{PREFIX}/{self.cell}/telemetry"

    @property
    def events(self) -> str:
        return f"{PREFIX}/{self.cell}/events"

    @property
    def stop(self) -> str:
        return f"{PREFIX}/{self.cell}/commands/stop"


class Telemetry(Protocol):
    """What the telemetry message reads of the service (the runtime has these)."""

    telemetry: Any  # app.service.telemetry.TelemetryLoop | None
    perception: Any  # app.service.perception.PerceptionLoop | None

    def harvest_state(self) -> str: ...

    def problems(self) -> list[str]: ...


def message_id(cell: str, attempt_id: int) -> str:
    """An attempt's idempotent id: the same attempt always has the same one, on every cell."""
    return f"{cell}:{attempt_id}"


def plain_attempt(row: dict[str, Any]) -> dict[str, Any]:
    """An attempt's columns as JSON values: times as ISO 8601 in UTC (a naive one, as SQLite
    hands back, is UTC), everything else as stored."""
    out = {}
    for key, value in row.items():
        if isinstance(value, dt.datetime):
            value = (value if value.tzinfo else value.replace(tzinfo=dt.UTC)).isoformat()
        out[key] = value
    return out


def attempt_body(cell: str, row: dict[str, Any]) -> bytes:
    """What the outbox keeps of an attempt: the message but its ``seq`` (given when queued)."""
    body = {"schema": SCHEMA, "id": message_id(cell, row["id"]), "cell": cell}
    body.update(time=time.time(), attempt=plain_attempt(row))
    return to_json(body).encode()


def attempt_message(seq: int, body: bytes) -> bytes:
    """The published attempt: the outbox's body with its sequence number, ``seq``, which grows
    by one with each attempt this cell queues (it survives restarts with the outbox)."""
    return to_json({"seq": seq, **json.loads(body)}).encode()


def status_message(cell: str, state: str, **extra: Any) -> bytes:
    """``{"state": "online" | "offline", ...}`` with the version; ``extra`` adds to it."""
    return to_json(
        {"schema": SCHEMA, "cell": cell, "time": time.time(), "state": state}
        | {"version": __version__, **extra}
    ).encode()


def event_message(cell: str, kind: str, data: Any) -> bytes:
    """One of the service's events (``harvest.*``, ``arm.*``, ``model.*``), as on the bus."""
    return to_json(
        {"schema": SCHEMA, "cell": cell, "time": time.time(), "type": kind, "data": data}
    ).encode()


def telemetry_message(cell: str, service: Telemetry, queued: int) -> bytes:
    """The harvest state, the robot's TCP (m, base frame), joints (rad) and hand (m), the
    perception rate (Hz), the fruits seen, the health and the attempts waiting to be sent."""
    tel = service.telemetry
    robot = tel.robot if tel is not None else None
    snap = service.perception.latest if service.perception is not None else None
    problems = service.problems()
    body = {
        "schema": SCHEMA,
        "cell": cell,
        "time": time.time(),
        "harvest": service.harvest_state(),
        "robot": None
        if robot is None
        else {k: robot[k] for k in ("tcp_position", "q", "gripper_width")},
        "perception_hz": round(service.perception.cycle_rate.hz, 2) if snap else 0.0,
        "fruits": len(snap.fruits) if snap else 0,
        "health": "degraded" if problems else "ok",
        "problems": problems,
        "outbox": queued,
    }
    return to_json(body).encode()
