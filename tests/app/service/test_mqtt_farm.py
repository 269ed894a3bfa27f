"""The farm page's live status from the broker: a cell's link reads every cell's retained
``pickpoint/<cell>/status`` (tests/fixtures/mosquitto.py runs a real Mosquitto) and
``GET /farm/cells`` shows it beside the store's heartbeats: its own ``online``, another cell
gone by its last will ``offline (lost)``, a cell's status cleared forgotten, and a malformed one
ignored."""

from __future__ import annotations

import datetime as dt
import json
import time

import paho.mqtt.client as paho

from app.service.store.farm import beat
from app.service.store.repository import Store
from tests.fixtures.service import offline_client

OTHER = "cell-north"


def publish(broker, topic: str, payload: bytes) -> None:
    client = paho.Client(paho.CallbackAPIVersion.VERSION2, client_id="test-farm-status")
    client.connect("127.0.0.1", broker.port)
    client.loop_start()
    client.publish(topic, payload, qos=1, retain=True).wait_for_publish(5)
    client.loop_stop()
    client.disconnect()


def cells(client) -> dict[str, dict]:
    r = client.get("/api/v1/farm/cells")
    assert r.status_code == 200, r.text
    return {c["cell"]: c for c in r.json()["cells"]}


def wait_for(predicate, timeout: float = 10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if out := predicate():
            return out
        time.sleep(0.05)
    raise AssertionError("not within the timeout")


def test_the_farm_page_shows_every_cells_status_on_the_broker(tmp_path, mosquitto):
    lost = {"schema": 1, "cell": OTHER, "time": 1.0, "state": "offline", "reason": "lost"}
    publish(mosquitto, f"pickpoint/{OTHER}/status", json.dumps(lost).encode())
    publish(mosquitto, "pickpoint/cell-bad/status", b"not json")
    settings = {"mqtt_url": mosquitto.url, "cell_id": "cell-here"}
    with offline_client(tmp_path, mqtt_outbox=tmp_path / "outbox.db", **settings) as client:
        runtime = client.app.state.runtime
        other = Store(runtime.store.engine, cell=OTHER)  # the farm's other cell, alive in the store
        now = dt.datetime.now(dt.UTC)
        beat(
            other, state="idle", version="x", rig="none", url=None, session_id=None, started_at=now
        )
        here = runtime.settings.cell_id
        seen = wait_for(lambda: (c := cells(client)) and all(x["mqtt"] for x in c.values()) and c)
        assert seen[here]["mqtt"]["state"] == "online" and seen[here]["mqtt"]["harvest"] == "idle"
        assert seen[OTHER]["mqtt"] == {
            "state": "offline",
            "reason": "lost",
            "time": 1.0,
            "harvest": None,
        }
        assert seen[OTHER]["online"]  # the store's heartbeat is fresh: only the broker knows
        assert runtime.mqtt.farm.malformed == 1 and "cell-bad" not in seen
        publish(mosquitto, f"pickpoint/{OTHER}/status", b"")  # its retained status cleared
        wait_for(lambda: cells(client)[OTHER]["mqtt"] is None)
