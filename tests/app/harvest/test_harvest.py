"""The harvest controller on the real rig process: a pick into the bin, the emergency stop, a
refused motion, and the trial command end to end."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from app.cli import main
from app.harvest.controller import HarvestController
from app.harvest.layout import CellLayout
from app.harvest.states import Outcome, State
from localisation.detection.onnx import default_detector
from localisation.registry import NotTrained, UnknownMethod, load_localisers
from robot.cell import Cell
from robot.planning.grasp import plan_grasp
from robot.safety.keepout import KeepOutError
from robot.sim.client import Mocap


@pytest.fixture(scope="module")
def controller(rig):
    rig.channel.place_board(None)
    with Cell.simulated(rig) as cell:
        events: list[tuple[str, dict]] = []
        ctl = HarvestController(
            cell,
            default_detector(),
            load_localisers(["sphere_fit", "analytical"]),
            CellLayout.from_scenario(rig.scenario),
            on_event=lambda kind, data: events.append((kind, data)),
        )
        ctl.events = events
        yield ctl


def _target_for(ctl, mocap, fruit_id):
    centre = np.array(next(f["centre"] for f in mocap.fruits() if f["id"] == fruit_id))
    return min(ctl.scan(), key=lambda t: np.linalg.norm(t - centre))


def test_pick_one_fruit_into_the_bin(rig, controller):
    mocap = Mocap(rig.channel)  # the test reads truth to check; the controller does not
    controller.scan()  # parked first: from an earlier test's pose, the way out can sweep fruit
    rig.channel.reset_fruit()
    controller.gripper.open()
    target = _target_for(controller, mocap, 5)  # the free fruit low on the right
    centre = np.array(next(f["centre"] for f in mocap.fruits() if f["id"] == 5))
    # sphere_fit: on this uncalibrated cell analytical's G is 10-11 mm off this fruit, more
    # than the 5 mm the open hand has to spare either side, and it missed half its grasps
    attempts = controller.pick(target, "sphere_fit")
    assert attempts[-1].outcome is Outcome.PICKED, [(a.outcome, a.detail) for a in attempts]
    end = time.monotonic() + 10  # the fruit falls into the bin (the sim may be slow)
    while not (fruit := next(f for f in mocap.fruits() if f["id"] == 5))["in_bin"]:
        if time.monotonic() > end:
            break
        time.sleep(0.2)
    assert not fruit["attached"] and fruit["in_bin"], (fruit, attempts)
    assert np.linalg.norm(np.array(attempts[-1].g) - centre) < 0.01  # G on the fruit
    assert attempts[-1].cycle_time_s is not None and attempts[-1].cycle_time_s < 15
    kinds = [k for k, _ in controller.events]
    assert "attempt" in kinds and "plan" in kinds
    states = [d["state"] for k, d in controller.events if k == "state"]
    for s in ("observing", "perceiving", "localising", "approaching", "grasping", "placing"):
        assert s in states


def test_emergency_stop_halts_within_100_ms(rig, controller):
    rig.channel.reset_fruit()
    arm = controller.cell.arm
    job = threading.Thread(target=controller.harvest, args=("sphere_fit",), daemon=True)
    job.start()
    deadline = time.monotonic() + 60
    while np.abs(arm.state().dq).max() < 0.3:  # wait for a fast motion
        assert time.monotonic() < deadline and job.is_alive(), "no motion started"
        time.sleep(0.002)
    t0, robot_t0 = time.perf_counter(), arm.state().time_s
    controller.stop()
    while (s := arm.state()) and np.abs(s.dq).max() > 0.01:
        time.sleep(0.0005)
    wall_s, robot_s = time.perf_counter() - t0, s.time_s - robot_t0
    print(f"emergency stop: at rest {robot_s * 1e3:.0f} ms robot time, {wall_s * 1e3:.0f} ms wall")
    try:
        # the robot's own clock is the physical measure (the simulator runs slower than real
        # time on a loaded machine: CI saw 78 ms robot time in 337 ms wall), so wall time is
        # bounded loosely
        assert robot_s < 0.1, f"{robot_s * 1e3:.0f} ms (robot time) from the stop call to rest"
        assert wall_s < 1.0, f"{wall_s * 1e3:.0f} ms (wall) from the stop call to rest"
        time.sleep(0.3)
        assert controller.state is State.STOPPED and job.is_alive()  # waiting for the operator
    finally:
        controller.home()  # the next tests move the arm
    job.join(60)
    assert not job.is_alive() and controller.state is State.IDLE
    assert any(k == "stop" for k, _ in controller.events)


def test_planner_refuses_a_motion_into_the_trunk(controller):
    arm = controller.arm
    arm.wait_settled()
    q_before = arm.state().q
    n = len(arm.refusals)
    trunk = controller.layout.keep_out[0]
    with pytest.raises(KeepOutError, match="tree trunk"):
        arm.move_to_pose(plan_grasp(np.array([trunk.x - 0.05, trunk.y, 0.6])).T_grasp)
    assert len(arm.refusals) == n + 1
    assert np.abs(arm.state().q - q_before).max() < 1e-3  # nothing moved


def test_unknown_or_untrained_methods_named(tmp_path):
    with pytest.raises(UnknownMethod, match="unknown method 'magic'"):
        load_localisers(["magic"])
    with pytest.raises(NotTrained, match="no trained model"):
        load_localisers(["adaboost"], tmp_path)


@pytest.mark.slow  # half a minute or more: CI runs it in `make test-slow`
def test_trial_command_end_to_end(tmp_path, capsys):
    out = tmp_path / "trial.json"
    args = ["trial", "--positions", "1", "--attempts", "1", "--methods", "analytical"]
    args += ["--observe", "above"]  # the paper's kind of first view
    rig = ["--host", "127.0.0.78", "--port", "1378"]  # its own rig (one world per seed)
    assert main([*args, "--json", str(out), "--report", str(tmp_path / "t.md"), *rig]) == 0
    result = json.loads(out.read_text())
    m = result["methods"]["analytical"]
    assert m["attempts"] == 1 and set(m) >= {"successes", "success_rate", "cycle_time_s_median"}
    assert sum(m["outcomes"].values()) - m["outcomes"].get("picked_not_in_bin", 0) == 1
    (rec,) = m["records"]
    print(f"\ntrial of one attempt: {rec}")
    # the attempt ran to an outcome; whether it picked is test_pick_one_fruit_into_the_bin's
    # to assert (on a loaded machine one attempt can fail, and the physics says so)
    assert rec["outcome"] in {o.value for o in Outcome}, rec
    assert m["successes"] == int(rec["success"]) and m["success_rate"] == m["successes"]
    assert all(e < 20 for e in rec["localisation_error_mm"]), rec
    assert 0.0 <= rec["detour_planning_ms"] < 2000.0, rec  # the guard's detours: ≤ 1 s each
    assert result["observe"] == "above" and rec["views"] >= 1, rec
    if rec["localisation_error_mm"]:  # the last G's error, by axis and whole
        error = np.linalg.norm(rec["error_xyz_mm"])
        assert abs(error - rec["localisation_error_mm"][-1]) < 0.02, rec
    assert (tmp_path / "trial.png").stat().st_size > 10_000
    assert f"| analytical | {m['successes']}/1" in (tmp_path / "t.md").read_text()
