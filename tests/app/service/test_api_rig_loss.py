"""Killing the rig while the service runs: a clear degraded state, no crash, nothing recorded
is lost, and the service recovers when the rig is back (its own rig on 127.0.0.90:1390)."""

from __future__ import annotations

import time

import httpx2 as httpx
import pytest

from app.service.main import create_app
from robot.sim.process import sim_rig
from tests.fixtures.service import live_server, make_settings

HOST, PORT = "127.0.0.90", 1390


pytestmark = pytest.mark.slow  # CI runs it in `make test-slow`


def _health(url):
    return httpx.get(url + "/api/v1/health", timeout=10).json()


def _until(fn, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if fn():
                return
        except httpx.TransportError:  # the server is not up yet
            pass
        time.sleep(0.5)
    pytest.fail(f"{what} within {timeout} s")


def test_rig_loss_degrades_and_recovers(tmp_path):
    rig_cm = sim_rig("default", host=HOST, port=PORT, log_file=tmp_path / "rig1.log")
    rig = rig_cm.__enter__()
    app = create_app(make_settings(tmp_path, rig="sim", rig_host=HOST, rig_port=PORT))
    try:
        with live_server(app, log_level="warning", start_timeout=120) as url:
            _until(
                lambda: httpx.get(url + "/api/v1/fruits").status_code == 200, 90, "no perception"
            )
            assert _health(url)["status"] == "ok"
            store = app.state.runtime.store
            store.record_attempt(method="sphere_fit", outcome="picked", g=[0.5, 0.0, 0.5])

            rig.process.kill()  # the rig dies under the service
            _until(lambda: _health(url)["status"] == "degraded", 30, "no degraded state")
            problems = " ".join(_health(url)["problems"])
            assert "robot" in problems or "perception" in problems, problems
            assert httpx.get(url + "/api/v1/state", timeout=10).status_code in (200, 503)
            assert "picked" in httpx.get(url + "/api/v1/harvests?format=csv", timeout=10).text

            with sim_rig("default", host=HOST, port=PORT, log_file=tmp_path / "rig2.log"):
                _until(lambda: _health(url)["status"] == "ok", 90, "no recovery")
                assert "picked" in httpx.get(url + "/api/v1/harvests?format=csv").text
    finally:
        rig_cm.__exit__(None, None, None)
