"""``pickpoint serve`` as a process beside a real Mosquitto broker: its retained status goes
``online`` when it connects, ``offline`` (``shutdown``) when it stops cleanly (SIGTERM), and
``offline`` (``lost``, the broker's last will) when it is killed (SIGKILL) and cannot say so."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.fixtures.mosquitto import Listener
from tests.fixtures.service import free_port

pytestmark = pytest.mark.slow  # CI runs it in `make test-slow`

CELL = "cell-k"


def serve(tmp_path: Path, broker_url: str) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PICKPOINT_")}
    env |= {
        "PICKPOINT_MQTT_URL": broker_url,
        "PICKPOINT_CELL_ID": CELL,
        "PICKPOINT_SCENE": "false",
        "PICKPOINT_RECORD": "false",
    }
    pickpoint = Path(sys.executable).with_name("pickpoint")
    log = open(tmp_path / "serve.log", "ab")  # noqa: SIM115 (the process writes it)
    try:
        return subprocess.Popen(
            [str(pickpoint), "serve", "--rig", "none", "--port", str(free_port())],
            env=env,
            cwd=tmp_path,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    finally:
        log.close()


def test_the_status_goes_offline_on_a_clean_stop_and_by_the_last_will_when_killed(
    tmp_path, mosquitto
):
    heard = Listener(mosquitto, f"pickpoint/{CELL}/status")
    procs = []
    try:
        procs.append(proc := serve(tmp_path, mosquitto.url))
        heard.wait("online", lambda: [s for s in heard.on("status") if s["state"] == "online"], 90)
        proc.send_signal(signal.SIGTERM)
        # uvicorn shuts down, then ends by the signal it caught (-15), as it was told
        assert proc.wait(60) in (0, -signal.SIGTERM), (tmp_path / "serve.log").read_text()
        bye = heard.wait("offline", lambda: heard.on("status")[-1]["state"] == "offline")
        assert bye and heard.on("status")[-1]["reason"] == "shutdown"

        procs.append(proc := serve(tmp_path, mosquitto.url))
        heard.wait("online again", lambda: heard.on("status")[-1]["state"] == "online", 90)
        proc.kill()
        proc.wait(10)
        heard.wait("the last will", lambda: heard.on("status")[-1]["state"] == "offline", 30)
        assert heard.on("status")[-1]["reason"] == "lost", heard.on("status")

        later = Listener(mosquitto, f"pickpoint/{CELL}/status")  # a farm page that opens now
        try:
            (status,) = later.wait("the retained status", lambda: later.on("status"))
            assert status["state"] == "offline" and status["cell"] == CELL
            assert later.messages[0][2], "the status is retained"
        finally:
            later.close()
    finally:
        heard.close()
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)
