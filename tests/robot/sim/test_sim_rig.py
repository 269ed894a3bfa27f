"""The simulated rig, tested through its real process (``pickpoint sim``)."""

import contextlib
import time

import numpy as np
import pytest

from localisation import geometry as g
from robot.arm.base import ArmError
from robot.arm.franky import FrankyArm
from robot.cameras import FixedMount
from robot.cameras.noise import depth_rms
from robot.cameras.sim import SimCamera
from robot.sim.client import Mocap


@pytest.fixture(scope="module", autouse=True)
def _scene_as_the_scenario_has_it(rig):
    """These tests look at the scene through both cameras: every fruit back on its stem and
    the arm where the rig starts it, whatever the session's earlier tests left; then a frame
    rendered from after that (the cameras render behind the physics: the frame after the one in
    hand may still be from before)."""
    rig.channel.reset_fruit()
    with FrankyArm(rig.robot_host) as arm:
        with contextlib.suppress(ArmError):
            arm.recover()
        arm.move_joints(np.array(rig.scenario.robot.initial_q))  # where the rig starts it
        assert arm.wait_settled(timeout=8.0)
    now, seq = rig.channel.joints()["sim_time"], 0
    while (header := rig.channel.frame("fixed", after=seq, timeout=5)[0])["stamp"] < now:
        seq = int(header["seq"])


def _true_pose(rig, camera: str, mocap: Mocap) -> np.ndarray:
    T_fix, _ = mocap.true_extrinsics()
    if camera == "fixed":
        return T_fix
    raise AssertionError("eye-in-hand truth needs the arm; see test_arm_rig")


def test_rig_serves_both_cameras_with_the_scenario_intrinsics(rig):
    for name in ("fixed", "eih"):
        cam = SimCamera(name, mount=FixedMount(np.eye(4)), channel=rig.channel)
        with cam:
            f1 = cam.read(timeout=5)
            f2 = cam.read(timeout=5)
        assert f2.meta["seq"] > f1.meta["seq"] and f2.stamp > f1.stamp
        k = f1.intrinsics
        assert (k.width, k.height) == (640, 480) and k.fx == 615.0
        assert f1.color.dtype == np.uint8 and f1.depth.dtype == np.float32
        assert np.isfinite(f1.depth).all() and (f1.depth >= 0).all()
        assert (f1.depth > 0).mean() > 0.3, "most of the view should have depth"


def test_mocap_truth_projects_into_each_fruits_mask(rig):
    mocap = Mocap(rig.channel)
    truth = {f["id"]: f for f in mocap.fruits()}
    T_base_cam = _true_pose(rig, "fixed", mocap)
    header, _, _, instances = rig.channel.frame("fixed", labels=True, timeout=5)
    k = rig.intrinsics["fixed"]
    checked = 0
    for label in header["labels"]:
        if label["visible_fraction"] < 0.6:
            continue  # the centre of a mostly hidden fruit may lie behind a leaf
        c = np.array(truth[label["id"]]["centre"])
        u, v = g.project(k, g.transform_points(g.invert(T_base_cam), c))
        x0, y0, x1, y1 = label["bbox_xyxy"]
        assert x0 <= u < x1 and y0 <= v < y1
        assert instances[round(v), round(u)] == label["id"], label
        checked += 1
    assert checked >= 3, f"only {checked} well-visible fruit in the fixed camera"


def test_depth_at_a_fruit_surface_is_within_3_rms(rig):
    mocap = Mocap(rig.channel)
    truth = {f["id"]: f for f in mocap.fruits()}
    T_base_cam = _true_pose(rig, "fixed", mocap)
    T_cam_base = g.invert(T_base_cam)
    k = rig.intrinsics["fixed"]
    residuals = []
    seq = 0
    for _ in range(6):
        header, _, depth, instances = rig.channel.frame("fixed", after=seq, labels=True, timeout=5)
        seq = header["seq"]
        for label in header["labels"]:
            c_cam = g.transform_points(T_cam_base, np.array(truth[label["id"]]["centre"]))
            r = truth[label["id"]]["radius"]
            u, v = np.round(g.project(k, c_cam)).astype(int)
            if instances[v, u] != label["id"] or depth[v, u] == 0:
                continue
            # true depth: where the ray through (u, v) meets the sphere's near side
            ray = g.pixel_ray(k, np.array([u, v], float))
            b = ray @ c_cam
            t = b - np.sqrt(b * b - (c_cam @ c_cam - r * r))
            z_true = t * ray[2]
            sigma = float(depth_rms(z_true, k))
            rms = np.hypot(sigma, 0.001 / np.sqrt(12))  # noise and 1 mm quantisation
            residuals.append((depth[v, u] - z_true) / (rms + 0.0002))  # + mocap noise
    residuals = np.abs(residuals)
    assert len(residuals) >= 12
    # Gaussian noise exceeds 3 RMS 0.3 % of the time: all but a few readings within 3 RMS,
    # none beyond 4.5 RMS (which a bias or a wrong noise scale would break).
    assert np.mean(residuals <= 3.0) >= 0.95, np.sort(residuals)
    assert residuals.max() <= 4.5, np.sort(residuals)


def test_stems_hold_the_fruits_weight_at_rest(rig):
    mocap = Mocap(rig.channel)
    # (the session's rig is shared: another test may already have picked a fruit)
    before = {f["id"]: np.array(f["centre"]) for f in mocap.fruits() if f["attached"]}
    assert len(before) >= 3
    time.sleep(1.5)
    after = [f for f in mocap.fruits() if f["id"] in before]
    assert all(f["attached"] for f in after)
    for f in after:
        drop = before[f["id"]][2] - f["centre"][2]
        assert abs(drop) < 0.002, f"fruit {f['id']} moved {drop * 1e3:.2f} mm"
    assert rig.channel.status()["stems_attached"] >= len(after)


@pytest.mark.parametrize("camera", ["fixed", "nonexistent"])
def test_bad_channel_requests_get_clear_errors(rig, camera):
    from robot.sim.client import RigError

    if camera == "fixed":
        with pytest.raises(RigError, match="unknown command"):
            rig.channel.request("teleport")
    else:
        with pytest.raises(RigError, match="unknown camera 'nonexistent'"):
            rig.channel.frame(camera)


def test_surface_points_from_rig_frames_lie_on_the_fruit(rig):
    """Issue 4: within 3 mm + 3 depth-RMS of the true nearest surface point (unoccluded fruit),
    with ground-truth boxes standing in for the detector and the true camera pose."""
    from localisation.surface.points import SurfacePoint, surface_point
    from localisation.types import Detection

    mocap = Mocap(rig.channel)
    truth = {f["id"]: f for f in mocap.fruits()}
    T_base_cam = _true_pose(rig, "fixed", mocap)
    eye = T_base_cam[:3, 3]
    k = rig.intrinsics["fixed"]
    header, _, depth, _ = rig.channel.frame("fixed", labels=True, timeout=5)
    checked = 0
    for label in header["labels"]:
        if label["visible_fraction"] < 0.9:
            continue
        sp = surface_point(
            Detection(tuple(label["bbox_xyxy"]), 1.0, 0, "orange"), depth, k, T_base_cam
        )
        assert isinstance(sp, SurfacePoint), sp
        c, r = np.array(truth[label["id"]]["centre"]), truth[label["id"]]["radius"]
        nearest = c - r * (c - eye) / np.linalg.norm(c - eye)
        tol = 0.003 + 3 * float(depth_rms(sp.depth, k))
        err = np.linalg.norm(sp.p_base - nearest)
        assert err <= tol, f"fruit {label['id']}: {err * 1e3:.2f} mm > {tol * 1e3:.2f} mm"
        checked += 1
    assert checked >= 2


@pytest.mark.slow  # CI runs it in `make test-slow`: the default suite must stay well under 15 min
def test_a_rig_ends_with_the_command_that_started_it():
    """A command killed outright (no clean-up runs) must not leave its rig holding the address."""
    import os
    import signal
    import subprocess
    import sys

    from robot.sim.process import rig_answers

    host, port = "127.0.0.66", 1366
    code = (
        "import time; from robot.sim.process import sim_rig; "
        f"ctx = sim_rig('default', host={host!r}, port={port}); ctx.__enter__(); "
        "print('ready', flush=True); time.sleep(300)"
    )
    env = {**os.environ, "MUJOCO_GL": "egl"}
    cmd = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert cmd.stdout.readline().strip() == "ready"
        assert rig_answers(host, port)
    finally:
        cmd.send_signal(signal.SIGKILL)
        cmd.wait()
    end = time.monotonic() + 20
    while rig_answers(host, port):
        assert time.monotonic() < end, "the rig outlived the command that started it by 20 s"
        time.sleep(0.5)
