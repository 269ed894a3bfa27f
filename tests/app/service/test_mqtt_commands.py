"""The stop over MQTT, against a real Mosquitto broker with passwords and an ACL: off by
default (a stop published is not obeyed), refused by the settings without the broker's
credentials, and when on it latches the cell's stop through ``Runtime.trip_stop`` (the path of
``POST /stop``) for a user the ACL lets publish there, not for one it does not, and never for
a retained message. The cell is the real arm and hand drivers on in-memory franky stand-ins."""

from __future__ import annotations

import contextlib
import json
import time

import numpy as np
import pytest

from app.service.runtime import Runtime
from app.service.settings import Settings
from robot.calibration.record import Calibration
from tests.fixtures.fake_franky import fake_cell
from tests.fixtures.mosquitto import Listener, running_broker
from tests.fixtures.service import make_settings

CELL = "cell-c"
PASSWORDS = {CELL: "cell-password-0123", "farm": "farm-password-0123", "guest": "guest-pw-0123"}
ACL = f"""user {CELL}
topic readwrite pickpoint/{CELL}/#
user farm
topic readwrite pickpoint/#
user guest
topic read pickpoint/#
"""
STOP = f"pickpoint/{CELL}/commands/stop"


@pytest.fixture
def mosquitto(tmp_path):
    with running_broker(tmp_path / "mosquitto") as broker:
        broker.stop()
        for user, password in PASSWORDS.items():
            broker.require_password(user, password)
        broker.restrict(ACL)
        broker.start()
        yield broker


@contextlib.contextmanager
def cell_service(tmp_path, broker, **overrides):
    """A runtime on a fake cell (given, so nothing is opened), logged in to the broker."""
    cell = fake_cell()
    cell.calibration = Calibration(np.eye(4), np.eye(4), "test")
    settings = make_settings(
        tmp_path,
        rig="real",  # a cell without a simulator; the cell itself is the one given
        robot_ip="127.0.0.1",
        realsense_fixed_serial="1",
        realsense_eih_serial="2",
        mqtt_url=broker.url,
        cell_id=CELL,
        mqtt_username=CELL,
        mqtt_password=PASSWORDS[CELL],
        mqtt_outbox=tmp_path / "outbox.db",
        **overrides,
    )
    runtime = Runtime(settings, cell=cell)
    runtime.start()
    try:
        yield runtime, cell
    finally:
        runtime.stop()


def login(user):
    return {"user": user, "password": PASSWORDS[user]}


def online(heard):
    return [s for s in heard.on("status") if s["state"] == "online"]


def test_off_by_default_a_published_stop_is_not_obeyed(tmp_path, mosquitto):
    farm = Listener(mosquitto, f"pickpoint/{CELL}/#", **login("farm"))
    try:
        with cell_service(tmp_path, mosquitto) as (runtime, cell):
            farm.wait("online", lambda: online(farm))
            farm.client.publish(STOP, json.dumps({"reason": "test"}), qos=1).wait_for_publish(5)
            time.sleep(1.0)
            assert not cell.latch.tripped
            assert runtime.mqtt.health()["commands"] is None
    finally:
        farm.close()


def test_a_stop_from_an_allowed_user_latches_the_cell_as_post_stop_does(tmp_path, mosquitto):
    farm = Listener(mosquitto, f"pickpoint/{CELL}/#", **login("farm"))
    guest = Listener(mosquitto, f"pickpoint/{CELL}/#", **login("guest"))
    try:
        # a retained stop waits on the broker: delivered at the cell's (re)connection, refused
        farm.client.publish(STOP, b"{}", qos=1, retain=True).wait_for_publish(5)
        with cell_service(tmp_path, mosquitto, mqtt_commands=True) as (runtime, cell):
            refused = farm.wait("the retained stop refused", lambda: farm.on("events"))
            assert refused[0]["data"] == {"ok": False, "error": "a retained stop is refused"}
            assert not cell.latch.tripped
            farm.client.publish(STOP, b"", qos=1, retain=True).wait_for_publish(5)  # cleared
            guest.client.publish(STOP, b"{}", qos=1).wait_for_publish(5)  # the ACL drops it
            time.sleep(1.0)
            assert not cell.latch.tripped

            body = json.dumps({"reason": "person in the row", "by": "farm console"})
            farm.client.publish(STOP, body, qos=1).wait_for_publish(5)
            done = farm.wait(
                "command.stop ok", lambda: [e for e in farm.on("events") if e["data"].get("ok")]
            )
            assert cell.latch.tripped
            assert cell.latch.reason == "MQTT stop: person in the row (by farm console)"
            assert done[0]["type"] == "command.stop" and done[0]["data"]["error"] is None
            # the halt of POST /stop ran: its hold ends after the preemption answered
            farm.wait(
                "arm.stopped",
                lambda: [e for e in farm.on("events") if e["type"] == "arm.stopped"],
            )
            assert runtime.harvest_state() == "stopped"
    finally:
        farm.close()
        guest.close()


def test_commands_need_the_broker_credentials():
    with pytest.raises(ValueError, match="mqtt_commands needs PICKPOINT_MQTT_URL"):
        Settings(_env_file=None, mqtt_url="mqtt://broker", mqtt_commands=True)
    with pytest.raises(ValueError, match="PICKPOINT_MQTT_PASSWORD"):
        Settings(_env_file=None, mqtt_url="mqtt://broker", mqtt_username="cell", mqtt_commands=True)
