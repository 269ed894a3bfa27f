"""The release over the bin: of the level hand's turns, the carry goes to the one the arm
reaches soonest (franky's joint motion time with its limits), above the bin's centre."""

from __future__ import annotations

import numpy as np

from app.harvest.config import HarvestConfig
from app.harvest.layout import CellLayout
from app.harvest.release import bin_pose, quickest_bin_pose
from robot.arm.dynamics import joint_motion_time
from robot.kinematics import Q_PARK, FR3Kinematics
from robot.planning.grasp import plan_grasp
from robot.sim.scenario import load_scenario

LAYOUT = CellLayout.from_scenario(load_scenario("default"))


def test_joint_motion_time_is_the_slowest_joints_at_frankys_limits():
    q0 = Q_PARK
    assert joint_motion_time(q0, q0) == 0.0
    shoulder = q0 + [0, 1.0, 0, 0, 0, 0, 0]  # joint 2: 7.5 rad/s², 2.175 rad/s
    wrist = q0 + [0, 0, 0, 0, 0, 0, 1.0]  # joint 7: 20 rad/s², 2.61 rad/s
    assert np.isclose(joint_motion_time(q0, shoulder), 1.0 / 2.175 + 2.175 / 7.5)
    assert np.isclose(joint_motion_time(q0, wrist), 1.0 / 2.61 + 2.61 / 20)
    assert np.isclose(joint_motion_time(q0, shoulder), joint_motion_time(shoulder, q0))
    both = q0 + [0, 1.0, 0, 0, 0, 0, 1.0]
    assert np.isclose(joint_motion_time(q0, both), joint_motion_time(q0, shoulder))
    assert joint_motion_time(q0, shoulder, 0.5) > 1.4 * joint_motion_time(q0, shoulder)  # √2-2
    assert np.isclose(joint_motion_time(q0, q0 + [0, 0.01, 0, 0, 0, 0, 0]), 2 * np.sqrt(0.01 / 7.5))


def test_the_release_pose_chosen_is_the_quickest_to_reach_and_over_the_bin():
    kin, config = FR3Kinematics(), HarvestConfig(bin_yaws_deg=(0.0, -30.0, 30.0, -60.0, 60.0))
    for G in ([0.55, 0.05, 0.55], [0.5, 0.25, 0.7], [0.6, -0.1, 0.45]):
        q = kin.ik(plan_grasp(np.array(G)).T_detach, Q_PARK).q  # where a pull ends
        T, q_bin = quickest_bin_pose(kin, LAYOUT, config, q)
        assert q_bin is not None and np.allclose(kin.fk(q_bin), T, atol=1e-4)
        np.testing.assert_allclose(T[:2, 3], LAYOUT.bin_centre)
        assert np.isclose(T[2, 3], LAYOUT.bin_top + config.bin_clearance)
        assert abs(T[2, 2]) < 1e-9  # the hand level: its axis horizontal
        times = []
        for yaw in config.bin_yaws_deg:
            ik = kin.ik(bin_pose(LAYOUT, config.bin_clearance, yaw), q, max_restarts=3)
            if ik.success:
                times.append(joint_motion_time(q, ik.q))
        assert np.isclose(joint_motion_time(q, q_bin), min(times))
        unturned = kin.ik(bin_pose(LAYOUT, config.bin_clearance), q, max_restarts=3)
        assert joint_motion_time(q, q_bin) <= joint_motion_time(q, unturned.q)
        assert len(times) > 1


def test_by_default_the_release_pose_is_the_unturned_one():
    kin = FR3Kinematics()
    q = kin.ik(plan_grasp(np.array([0.55, 0.05, 0.55])).T_detach, Q_PARK).q
    config = HarvestConfig()
    T, _ = quickest_bin_pose(kin, LAYOUT, config, q)
    np.testing.assert_allclose(T, bin_pose(LAYOUT, config.bin_clearance))
