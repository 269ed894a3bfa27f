"""The latched stop and a killed rig, on the real rig process and a live service (its own rig
on 127.0.0.96:1396): a stop right after the job's 202, a stop between the keep-out check and
the motion, and the rig killed while the arm approaches a fruit."""

from __future__ import annotations

import time

import httpx2 as httpx
import numpy as np
import pytest

from app.service.main import create_app
from robot.arm.base import MotionStopped
from robot.sim.process import sim_rig
from tests.fixtures.service import live_server, make_settings

HOST, PORT = "127.0.0.96", 1396
API = "/api/v1"


def _until(fn, timeout, what, every=0.2):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if fn():
                return
        except httpx.TransportError:
            pass
        time.sleep(every)
    pytest.fail(f"{what} within {timeout} s")


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    """``(url, runtime, rig, restart)``: a live service on its own rig; ``restart()`` starts
    the rig again after a test killed it."""
    tmp = tmp_path_factory.mktemp("estop")
    rigs = [sim_rig("default", host=HOST, port=PORT, log_file=tmp / "rig0.log")]
    rig = rigs[0].__enter__()
    app = create_app(make_settings(tmp, rig="sim", rig_host=HOST, rig_port=PORT))

    def restart():
        rigs.append(sim_rig("default", host=HOST, port=PORT, log_file=tmp / f"rig{len(rigs)}.log"))
        return rigs[-1].__enter__()

    try:
        with live_server(app, log_level="warning", start_timeout=120) as url:
            _until(lambda: httpx.get(url + API + "/fruits").status_code == 200, 90, "no perception")
            yield url, app.state.runtime, rig, restart
    finally:
        for cm in reversed(rigs):
            cm.__exit__(None, None, None)


def _post(url, path, **kw):
    return httpx.post(url + API + path, timeout=60, **kw)


def _job(url, job_id):
    return httpx.get(f"{url}{API}/harvest/jobs/{job_id}", timeout=30).json()


@pytest.mark.parametrize("delay_s", [0.0, 0.01, 0.05, 0.2])
def test_a_stop_right_after_the_202_holds_the_arm(live, delay_s):
    url, runtime, _, _ = live
    arm = runtime.cell.arm
    r = _post(url, "/harvest/jobs", json={"method": "sphere_fit"})
    assert r.status_code == 202, r.text
    time.sleep(delay_s)
    assert _post(url, "/stop").status_code == 200
    time.sleep(0.3)  # a motion begun before the stop has come to rest by now
    q_stopped = arm.state().q
    time.sleep(1.5)
    assert np.max(np.abs(arm.state().q - q_stopped)) < 1e-3, "the arm moved after the stop"
    job = _job(url, r.json()["id"])
    assert job["status"] == "running" and job["harvest_state"] == "stopped"  # waits
    refused = _post(url, "/harvest/jobs", json={"method": "sphere_fit"})
    assert refused.status_code == 409
    assert _post(url, f"/harvest/jobs/{job['id']}/cancel").status_code == 202
    _until(lambda: _job(url, job["id"])["status"] == "cancelled", 30, "no cancel")
    assert not runtime.cell.latch.tripped and not runtime.motion_lock.locked()


def test_a_stop_during_the_keepout_check_of_a_real_motion_refuses_it(live, monkeypatch):
    url, runtime, _, _ = live
    guarded = runtime.guarded
    q0 = runtime.cell.arm.state().q
    check = guarded.keepout.check_joint_path

    def check_then_stop(*a, **kw):
        check(*a, **kw)
        assert _post(url, "/stop").status_code == 200  # the operator, while it checks

    monkeypatch.setattr(guarded.keepout, "check_joint_path", check_then_stop)
    with pytest.raises(MotionStopped, match="refused: the cell is stopped"):
        guarded.move_joints(q0 + np.array([0.3, 0.0, 0.0, 0.2, 0.0, 0.0, 0.0]))
    monkeypatch.undo()
    time.sleep(0.5)
    assert np.max(np.abs(runtime.cell.arm.state().q - q0)) < 1e-3
    assert _post(url, "/home").status_code == 200  # the operator's reset
    assert not runtime.cell.latch.tripped


@pytest.mark.slow  # a minute: CI runs it in `make test-slow`
def test_the_rig_killed_mid_approach_loses_nothing_and_recovers(live):
    url, runtime, rig, restart = live
    rig.channel.reset_fruit()
    published = []
    runtime.events.listen(lambda k, d: published.append(d) if k == "harvest.attempt" else None)
    r = _post(url, "/harvest/jobs", json={"method": "sphere_fit"})
    assert r.status_code == 202, r.text
    job_id = r.json()["id"]
    _until(lambda: str(runtime.harvest.state) == "approaching", 120, "no approach", every=0.005)
    rig.process.kill()  # the rig dies under the moving arm
    _until(lambda: _job(url, job_id)["status"] != "running", 60, "the job did not end")
    job = _job(url, job_id)
    assert job["status"] == "failed" and job["error"], job
    outcomes = [a["outcome"] for a in job["attempts"]]
    why = [(a["outcome"], a["detail"].get("why")) for a in job["attempts"]]
    assert outcomes and outcomes[-1] == "arm_lost", why
    assert "started" not in outcomes  # every attempt begun was completed in the store
    assert len(job["attempts"]) == len(published)  # nothing lost, nothing doubled
    assert not runtime.motion_lock.locked()
    health = httpx.get(url + API + "/health", timeout=10).json()
    assert health["status"] == "degraded" and health["problems"], health
    restart()
    _until(lambda: httpx.get(url + API + "/health").json()["status"] == "ok", 120, "no recovery")
    assert _post(url, "/home").status_code == 200  # the service drives the new rig
