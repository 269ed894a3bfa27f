"""A harvest job on the real simulated rig with the farm's broker stopped for 30 s in the middle
of it: every attempt the job stores reaches the farm's subscriber, once, in the order stored.

The rig runs on its own loopback address (127.0.0.97:1397); the broker is a real Mosquitto
(tests/fixtures/mosquitto.py) stopped gracefully and started again, with persistence, and the
subscriber keeps a persistent session, as a farm's would (see test_mqtt.py's 30 s test)."""

from __future__ import annotations

import time

import pytest
from fastapi.testclient import TestClient

from app.service.main import create_app
from tests.fixtures.mosquitto import Listener, running_broker
from tests.fixtures.service import make_settings

RIG_HOST, RIG_PORT = "127.0.0.97", 1397

pytestmark = pytest.mark.slow  # CI runs it in `make test-slow`

CELL = "cell-rig"
OUTAGE_S = 30.0


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    from robot.sim.process import sim_rig

    log_file = tmp_path_factory.mktemp("rig") / "rig.log"
    with sim_rig("default", host=RIG_HOST, port=RIG_PORT, log_file=log_file) as r:
        yield r


def until(what, ready, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = ready()
        if got:
            return got
        time.sleep(0.25)
    pytest.fail(f"{what} within {timeout} s")


def test_a_job_with_the_broker_down_for_30_s_loses_no_attempt(rig, tmp_path):
    with running_broker(tmp_path / "mosquitto", persistence=True) as broker:
        heard = Listener(broker, f"pickpoint/{CELL}/attempts", persistent=True)
        s = make_settings(
            tmp_path,
            rig="sim",
            rig_host=RIG_HOST,
            rig_port=RIG_PORT,
            mqtt_url=broker.url,
            cell_id=CELL,
            mqtt_outbox=tmp_path / "outbox.db",
        )
        try:
            with TestClient(create_app(s)) as client:
                api = "/api/v1"
                until(
                    "fruit seen",
                    lambda: (
                        (r := client.get(f"{api}/fruits")).status_code == 200 and r.json()["fruits"]
                    ),
                    120,
                )
                r = client.post(f"{api}/harvest/jobs", json={"method": "sphere_fit"})
                assert r.status_code == 202, r.text
                job_id = r.json()["id"]
                heard.wait("the job's first attempt", lambda: heard.on("attempts"), 240)
                broker.stop(graceful=True)
                down_at = time.monotonic()
                mqtt = lambda: client.get(f"{api}/health").json()["mqtt"]  # noqa: E731
                time.sleep(OUTAGE_S)
                until("an attempt stored while the broker is down", lambda: mqtt()["queued"], 240)
                down_s = time.monotonic() - down_at
                broker.start()
                job = until(
                    "the job's end",
                    lambda: (
                        (j := client.get(f"{api}/harvest/jobs/{job_id}").json())["status"]
                        in ("done", "failed", "cancelled")
                        and j
                    ),
                    600,
                )
                stored = [f"{CELL}:{a['id']}" for a in job["attempts"]]
                assert stored and all(a["outcome"] != "started" for a in job["attempts"])
                heard.wait(
                    "every stored attempt",
                    lambda: set(stored) <= {m["id"] for m in heard.on("attempts")},
                    60,
                )
                seen, order = set(), []
                for m in heard.on("attempts"):
                    if m["id"] not in seen:
                        seen.add(m["id"])
                        order.append(m["id"])
                assert order == stored, (order, stored)  # none lost, none extra, in order
                assert down_s >= OUTAGE_S
        finally:
            heard.close()
