"""A fresh frame from the real rig was rendered from the physics after the call: the cameras
render behind the physics (85–400 ms on a loaded machine), so the frame after the one in hand
can still show an arm that was settling, while the pose read with it is the one at rest."""

import time

import numpy as np

from robot.cell import Cell
from robot.kinematics import Q_PARK


def test_fresh_frames_after_a_motion_were_exposed_after_the_call(rig):
    with Cell.simulated(rig) as cell:
        q_view = np.array(Q_PARK) + [0.3, -0.2, 0.0, 0.2, 0.0, 0.2, 0.0]
        for q in (Q_PARK, q_view):
            cell.arm.move_joints(q)
            assert cell.arm.wait_settled(timeout=8.0)
            before = rig.channel.joints()["sim_time"]
            frames = cell.capture()
            for key, frame in frames.items():
                assert frame.stamp >= before, f"{key}: exposed {before - frame.stamp:.3f} s early"
            moved = frames["eih"].T_base_cam[:3, 3] - cell.cameras["eih"].mount.pose()[:3, 3]
            assert np.linalg.norm(moved) < 5e-4  # at rest: the pose read with it still holds
        cell.arm.move_joints(Q_PARK)


def test_a_moving_arms_frame_carries_the_pose_it_was_exposed_at(rig):
    """While the arm moves, an eye-in-hand frame's pose is the calibration at the arm's joints
    when it was exposed (the rig sends them with the frame), not when it arrived: checked
    against the joints sampled from the rig's physics and interpolated at the frame's stamp."""
    import threading

    with Cell.simulated(rig) as cell:
        cam = cell.cameras["eih"]
        cell.arm.move_joints(Q_PARK)
        assert cell.arm.wait_settled(timeout=8.0)
        samples: list[tuple[float, np.ndarray]] = []
        done = threading.Event()

        def sample() -> None:  # the arm's joint trajectory, from the physics
            while not done.is_set():
                j = rig.channel.joints()
                samples.append((j["sim_time"], np.asarray(j["q"])))

        sampler = threading.Thread(target=sample)
        sampler.start()
        frames = []
        try:
            target = np.array(Q_PARK) + [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
            cell.arm.move_joints(target, dynamics_factor=0.2, asynchronous=True)
            end = time.monotonic() + 30.0
            while time.monotonic() < end and len(frames) < 60:
                frame = cam.read(timeout=5.0)
                frames.append((frame, cam.mount.pose()))  # and the pose as it arrived
                if np.abs(cell.arm.state().q - target).max() < 1e-3:
                    break  # arrived
            cell.arm.finish()
        finally:
            done.set()
            sampler.join(10)
        t = np.array([s[0] for s in samples])
        q = np.stack([s[1] for s in samples])
        off_exposed, off_arrived = [], []
        for frame, at_arrival in frames:
            k = int(np.searchsorted(t, frame.stamp))
            if not 0 < k < len(t) or t[k] - t[k - 1] > 0.02:
                continue  # only where the joints were sampled within 20 ms of the exposure
            q_then = np.array([np.interp(frame.stamp, t, q[:, i]) for i in range(7)])
            truth = cam.mount.pose_at(q_then)[:3, 3]
            off_exposed.append(np.linalg.norm(frame.T_base_cam[:3, 3] - truth))
            off_arrived.append(np.linalg.norm(at_arrival[:3, 3] - truth))
        moving = np.array(off_arrived) > 1e-2  # frames that arrived with the arm 10 mm on
        assert moving.sum() >= 3, (len(frames), off_arrived)
        # (the pose on arrival was 99-156 mm off in such frames before the fix)
        assert max(off_exposed) < 5e-4, off_exposed
        cell.arm.move_joints(Q_PARK)
