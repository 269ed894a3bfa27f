"""A fresh frame from the real rig was rendered from the physics after the call: the cameras
render behind the physics (85–400 ms on a loaded machine), so the frame after the one in hand
can still show an arm that was settling, while the pose read with it is the one at rest."""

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
