"""The service on the real simulated rig, served by uvicorn: state, fruits, images, telemetry,
motions, and a schemathesis run over the whole OpenAPI spec.

The rig runs on its own loopback address (127.0.0.88:1388) so that it never meets the suite's
shared rig or a developer's.
"""

from __future__ import annotations

import json
import shutil
import threading
import time
from pathlib import Path

import cv2
import httpx2 as httpx
import numpy as np
import pytest
import schemathesis
import uvicorn
from hypothesis import HealthCheck, given, settings
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.core.failures import FailureGroup
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)
from websockets.sync.client import connect

from app.service.main import create_app
from tests.fixtures.service import free_port, make_settings

RIG_HOST, RIG_PORT = "127.0.0.88", 1388
CALIBRATION = Path(__file__).parents[3] / "calibration"  # the default cell's, as committed


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    from robot.sim.process import sim_rig

    log_file = tmp_path_factory.mktemp("rig") / "rig.log"
    with sim_rig("default", host=RIG_HOST, port=RIG_PORT, log_file=log_file) as r:
        yield r


@pytest.fixture(scope="module")
def service(rig, tmp_path_factory):
    """``(url, app)`` of a live service on the rig, once perception has finished a cycle: a
    calibrated cell, as a user's is after ``pickpoint calibrate`` (the repo's calibration/)."""
    port = free_port()
    tmp = tmp_path_factory.mktemp("live")
    shutil.copytree(CALIBRATION, tmp / "calibration")
    s = make_settings(tmp, rig="sim", rig_host=RIG_HOST, rig_port=RIG_PORT, port=port)
    app = create_app(s)
    server = uvicorn.Server(uvicorn.Config(app, port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"{url}/api/v1/fruits").status_code == 200:
                break
        except httpx.TransportError:
            pass
        time.sleep(0.2)
    else:
        pytest.fail("the service did not produce a perception result within 60 s")
    yield url, app
    server.should_exit = True
    thread.join(30)


@pytest.fixture(scope="module")
def base(service):
    return service[0]


def get(base, path, **kw):
    r = httpx.get(base + "/api/v1" + path, timeout=30, **kw)
    assert r.status_code == 200, (path, r.status_code, r.text)
    return r


def test_health_and_state_show_the_robot_and_both_cameras(base):
    health = get(base, "/health").json()
    assert health["status"] == "ok", health["problems"]
    assert health["rig"] == "sim"
    time.sleep(1.0)  # let the rate meters fill
    state = get(base, "/state").json()
    assert len(state["robot"]["q"]) == 7
    assert 0.0 <= state["robot"]["gripper_width"] <= 0.081
    assert state["harvest"] == {"state": "idle"}
    assert {c["name"]: c["connected"] for c in state["cameras"]} == {"fixed": True, "eih": True}
    assert all(c["fps"] > 0 and c["width"] == 640 for c in state["cameras"])
    perception = state["perception"]
    assert perception["cycle_hz"] > 0 and perception["errors"] == 0
    assert {"detect_fix", "surface_eih", "associate", "localise"} <= perception["timings_ms"].keys()
    assert state["telemetry_hz"] > 15
    calibration = get(base, "/calibration").json()
    assert "eih.json" in calibration["source"] and "fixed.json" in calibration["source"]
    assert np.asarray(calibration["T_base_fix"]).shape == (4, 4)


def test_fruits_seen_now_carry_surface_points_scores_and_an_estimate_per_method(base):
    body = get(base, "/fruits").json()
    assert body["age_s"] < 5
    assert body["fruits"], "the fixed camera sees the tree's fruit"
    for fruit in body["fruits"]:
        assert set(fruit["estimates"]) == set(body["methods"])
        if fruit["c_fix"] is not None:
            assert 0.3 < fruit["c_fix"][0] < 0.8 and 0 < fruit["score_fix"] <= 1
        for estimate in fruit["estimates"].values():
            assert ("g" in estimate) != ("error" in estimate)


def test_frames_are_jpeg_and_annotated_ones_show_the_boxes(base):
    plain = get(base, "/cameras/fixed/frame.jpg").content
    boxed = get(base, "/cameras/fixed/frame.jpg", params={"annotated": "true"}).content
    a = cv2.imdecode(np.frombuffer(plain, np.uint8), cv2.IMREAD_COLOR)
    b = cv2.imdecode(np.frombuffer(boxed, np.uint8), cv2.IMREAD_COLOR)
    assert a.shape == b.shape == (480, 640, 3)
    assert get(base, "/cameras/eih/frame.jpg").headers["content-type"] == "image/jpeg"
    assert httpx.get(base + "/api/v1/cameras/side/frame.jpg").status_code == 422


def test_mjpeg_stream_sends_new_frames(base):
    with httpx.stream("GET", base + "/api/v1/cameras/eih/stream.mjpg?frames=3", timeout=30) as r:
        assert r.headers["content-type"].startswith("multipart/x-mixed-replace")
        data = b"".join(r.iter_bytes())
    parts = [p for p in data.split(b"--frame\r\n") if p]
    assert len(parts) == 3
    for part in parts:
        head, jpeg = part.split(b"\r\n\r\n", 1)
        assert b"Content-Type: image/jpeg" in head
        image = cv2.imdecode(np.frombuffer(jpeg.rstrip(b"\r\n"), np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == (480, 640, 3)


def test_five_websocket_clients_each_get_telemetry_at_20_hz_or_more(base):
    url = base.replace("http", "ws") + "/api/v1/ws"
    seconds, counts, latest = 2.0, [0] * 5, [None] * 5

    def client(k):
        with connect(url) as ws:
            assert json.loads(ws.recv())["type"] == "hello"
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                m = json.loads(ws.recv(timeout=2))
                if m["type"] == "telemetry":
                    counts[k] += 1
                    latest[k] = m["data"]

    threads = [threading.Thread(target=client, args=(k,)) for k in range(5)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert min(counts) >= 20 * seconds * 0.9, counts
    assert len(latest[0]["robot"]["q"]) == 7
    assert latest[0]["harvest"]["state"] == "idle" and isinstance(latest[0]["fruits"], list)


def test_home_then_stop_with_events(service, rig):
    base, app = service
    home = np.array(rig.scenario.robot.initial_q)  # clear of the tree; Q_HOME is in it
    arm = app.state.runtime.cell.arm
    arm.move_joints(home + [0.25, 0.1, 0.0, 0.15, 0.0, -0.1, 0.2])  # away from home first
    url = base.replace("http", "ws") + "/api/v1/ws"
    with connect(url) as ws:
        r = httpx.post(base + "/api/v1/home", timeout=90)
        assert r.status_code == 200, r.text
        assert np.allclose(r.json()["q_target"], home)
        assert r.json()["settled"] and np.max(np.abs(np.subtract(r.json()["q"], home))) < 0.005
        assert httpx.post(base + "/api/v1/stop", timeout=30).status_code == 200
        seen = set()
        end = time.monotonic() + 5
        while "arm.stopped" not in seen and time.monotonic() < end:
            seen.add(json.loads(ws.recv(timeout=5))["type"])
    assert {"arm.homing", "arm.homed", "arm.stopped"} <= seen
    time.sleep(0.5)
    q = np.array(get(base, "/state").json()["robot"]["q"])
    assert np.max(np.abs(q - home)) < 0.005
    # the stop is latched: no job starts until the operator resets it by sending it home
    refused = httpx.post(base + "/api/v1/harvest/jobs", json={"method": "sphere_fit"})
    assert refused.status_code == 409 and "stopped" in refused.text, refused.text
    assert httpx.post(base + "/api/v1/home", timeout=90).status_code == 200
    contacts = rig.channel.request("contacts")[0]["contacts"]
    assert not [c for c in contacts if any(b.startswith("robot") for b in c["bodies"])]


def _wait_job(base, job_id, timeout=240):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        job = get(base, f"/harvest/jobs/{job_id}").json()
        if job["status"] in ("done", "failed", "cancelled"):
            return job
        time.sleep(0.5)
    pytest.fail(f"job {job_id} did not finish in {timeout} s")


def test_a_harvest_job_picks_a_fruit_and_its_attempt_is_recorded(service, rig):
    from robot.sim.client import Mocap

    base, _ = service
    rig.channel.reset_fruit()
    time.sleep(1.0)
    truth = np.array(next(f["centre"] for f in Mocap(rig.channel).fruits() if f["id"] == 5))
    fruits = get(base, "/fruits").json()["fruits"]
    seen = [f for f in fruits if f["c_fix"] is not None]
    fid = min(seen, key=lambda f: np.linalg.norm(np.subtract(f["c_fix"], truth)))["id"]
    # sphere_fit: the trial's most reliable method. (Uncalibrated, analytical's G was about 11 mm
    # off, more than the open hand's 5 mm to spare either side, and sphere_fit's knocked this
    # fruit off in a CI run: the test now runs the calibrated cell a user runs.)
    r = httpx.post(base + "/api/v1/harvest/jobs", json={"method": "sphere_fit", "fruits": [fid]})
    assert r.status_code == 202, r.text
    job = _wait_job(base, r.json()["id"])
    assert job["status"] == "done", job
    assert job["attempts"][-1]["outcome"] == "picked", [
        (a["outcome"], a["detail"].get("why")) for a in job["attempts"]
    ]
    assert job["attempts"][-1]["error_mm"] < 5  # vs the mocap centre
    busy = httpx.post(base + "/api/v1/harvest/jobs", json={"method": "magic"})
    assert busy.status_code == 422 and "unknown method" in busy.text
    csv_text = get(base, "/harvests", params={"format": "csv"}).text
    assert "picked" in csv_text and "sphere_fit" in csv_text


def test_stop_during_a_job_then_home_ends_it(service, rig):
    base, app = service
    rig.channel.reset_fruit()
    r = httpx.post(base + "/api/v1/harvest/jobs", json={"method": "sphere_fit"})
    assert r.status_code == 202, r.text
    arm = app.state.runtime.cell.arm
    end = time.monotonic() + 60
    while np.abs(arm.state().dq).max() < 0.3:
        assert time.monotonic() < end, "the job never moved the arm"
        time.sleep(0.005)
    assert httpx.post(base + "/api/v1/stop", timeout=30).status_code == 200
    time.sleep(0.5)
    assert get(base, "/state").json()["harvest"]["state"] == "stopped"
    assert np.abs(arm.state().dq).max() < 0.01
    assert httpx.post(base + "/api/v1/home", timeout=30).status_code == 200
    job = _wait_job(base, r.json()["id"], timeout=90)
    assert job["status"] == "done" and get(base, "/state").json()["harvest"]["state"] == "idle"


CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]


def conformance(op, mode: GenerationMode, checks):
    """A hypothesis test of one operation: a few generated requests, each response checked."""

    @given(case=op.as_strategy(generation_mode=mode))
    @settings(
        max_examples=4,
        deadline=None,
        database=None,
        derandomize=True,
        suppress_health_check=list(HealthCheck),
    )
    def run(case):
        case.call_and_validate(timeout=60, checks=checks)

    return run


def test_every_operation_conforms_to_the_spec_and_never_fails_with_5xx(base):
    """Schemathesis over every operation (but the endless stream), valid and invalid inputs."""
    schema = schemathesis.openapi.from_url(base + "/api/v1/openapi.json")
    operations = [r.ok() for r in schema.exclude(path_regex="stream").get_all_operations()]
    assert len(operations) >= 13
    failures = []
    for op in operations:
        for mode, checks in (
            (GenerationMode.POSITIVE, CHECKS),
            (GenerationMode.NEGATIVE, [not_a_server_error]),
        ):
            try:
                conformance(op, mode, checks)()
            except (Exception, FailureGroup) as e:  # collected: one run reports every operation
                failures.append(f"{op.label} ({mode.value}): {e}")
    assert not failures, "\n\n".join(failures)
