"""The service on the real simulated rig, its threads broken on purpose: rerun's flush made to
raise under the session recording, and the telemetry's conversion of what it read made to
raise, each degrade ``/health`` with the thread and the cause and clear once it works again;
a recordings folder on a small disk stops the recording (the file verifies, ``/health`` says
why) while the service goes on. The rig runs on its own loopback address (127.0.0.93:1393)."""

from __future__ import annotations

import contextlib
import re
import time

import pytest
import rerun
from fastapi.testclient import TestClient

import app.service.telemetry
from app.service.main import create_app
from tests.fixtures.recordings import verify
from tests.fixtures.service import make_settings
from tests.fixtures.small_disk import small_disk

RIG_HOST, RIG_PORT = "127.0.0.93", 1393


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    from robot.sim.process import sim_rig

    log_file = tmp_path_factory.mktemp("rig") / "rig.log"
    with sim_rig("default", host=RIG_HOST, port=RIG_PORT, log_file=log_file) as r:
        yield r


@contextlib.contextmanager
def service(tmp_path, **overrides):
    s = make_settings(
        tmp_path, rig="sim", rig_host=RIG_HOST, rig_port=RIG_PORT, record=True, **overrides
    )
    with TestClient(create_app(s)) as client:
        yield client


def health(client) -> dict:
    r = client.get("/api/v1/health")
    assert r.status_code == 200, r.text
    return r.json()


def until(fn, timeout, what):
    end, last = time.monotonic() + timeout, None
    while time.monotonic() < end:
        last = fn()
        if last:
            return last
        time.sleep(0.25)
    pytest.fail(f"{what} within {timeout} s (last: {last})")


def problems_with(client, text):
    h = health(client)
    return h["status"] == "degraded" and [p for p in h["problems"] if text in p]


@pytest.mark.slow  # half a minute or more: CI runs it in `make test-slow`
def test_a_failing_recorder_or_telemetry_thread_degrades_health_until_it_recovers(
    rig, tmp_path, monkeypatch
):
    with service(tmp_path) as client:
        until(lambda: health(client)["status"] == "ok", 120, "a healthy service")
        runtime = client.app.state.runtime

        def flush_times_out(self, **kw):
            raise RuntimeError("Flush timed out - not all log messages were sent")

        monkeypatch.setattr(rerun.RecordingStream, "flush", flush_times_out)
        found = until(
            lambda: problems_with(client, "recorder thread"), 30, "the recorder's problem"
        )
        assert "failed (RuntimeError: Flush timed out" in found[0], found
        monkeypatch.undo()
        until(lambda: health(client)["status"] == "ok", 60, "the recorder to recover")
        assert runtime.recording.thread.restarts >= 1 and runtime.recording.stopped is None

        def unreadable(arm_state, gripper_width):
            raise ValueError("a joint reading that cannot be shown")

        monkeypatch.setattr(app.service.telemetry, "robot_view", unreadable)
        found = until(
            lambda: problems_with(client, "telemetry thread"), 30, "the telemetry's problem"
        )
        assert "ValueError: a joint reading that cannot be shown" in found[0], found
        monkeypatch.undo()
        until(lambda: health(client)["status"] == "ok", 60, "the telemetry to recover")
        t0 = client.get("/api/v1/state").json()["robot"]["time_s"]
        until(
            lambda: client.get("/api/v1/state").json()["robot"]["time_s"] > t0,
            10,
            "new robot samples",
        )
        assert runtime.telemetry.thread.restarts >= 1
    r = verify(runtime.recording.path)  # the flushes that failed lost nothing of the file
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow  # half a minute or more: CI runs it in `make test-slow`
def test_a_small_disk_stops_the_recording_and_the_service_goes_on(rig, tmp_path, monkeypatch):
    with small_disk(tmp_path / "disk", 16, monkeypatch) as (folder, kind):
        with service(
            tmp_path, recordings_dir=folder, recordings_min_free_bytes=14_000_000
        ) as client:
            found = until(
                lambda: problems_with(client, "recording stopped"), 120, f"a stop ({kind})"
            )
            assert re.fullmatch(
                r"recording stopped: disk has \d+\.\d MB free, below the 14 MB minimum", found[0]
            ), found
            runtime = client.app.state.runtime
            path = runtime.recording.path
            assert client.get("/api/v1/state").status_code == 200
            t0 = client.get("/api/v1/state").json()["robot"]["time_s"]
            until(
                lambda: client.get("/api/v1/state").json()["robot"]["time_s"] > t0,
                10,
                "the service to go on",
            )
            assert problems_with(client, "recording stopped")  # it stays said
            assert runtime.recording.thread.state == "finished"
        r = verify(path)
        assert r.returncode == 0, kind + r.stdout + r.stderr
