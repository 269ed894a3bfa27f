"""Where the hand lets the fruit go: over the bin, level, turned about the vertical whichever
way the carry there is quickest (the fruit drops out of a level hand however it is turned)."""

from __future__ import annotations

import numpy as np

from app.harvest.config import HarvestConfig
from app.harvest.layout import CellLayout
from localisation import geometry as g
from robot.arm.dynamics import joint_motion_time
from robot.kinematics import FR3Kinematics
from robot.planning.grasp import approach_rotation


def bin_pose(layout: CellLayout, clearance: float, yaw_deg: float = 0.0) -> np.ndarray:
    """The release pose (4×4, base frame), ``clearance`` m over the bin's rim: the hand level,
    turned ``yaw_deg`` about the vertical from pointing away from the base."""
    b = layout.bin_centre
    T = np.eye(4)
    turn = g.rot_z(np.radians(yaw_deg))[:3, :3]
    T[:3, :3] = turn @ approach_rotation(np.array([b[0], b[1], 0.0]) / np.hypot(*b))
    T[:3, 3] = [b[0], b[1], layout.bin_top + clearance]
    return T


def quickest_bin_pose(
    kin: FR3Kinematics, layout: CellLayout, config: HarvestConfig, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    """Of the release poses at ``config.bin_yaws_deg``, the one franky's joint motion from
    ``q`` reaches soonest (:func:`joint_motion_time`), with its IK seeded at ``q`` (None when
    none solved: the guard's own IK tries the unturned pose). Only a choice: the guard checks
    the carry to it as every motion (workspace, limits, the whole robot on the way)."""
    best: tuple[float, np.ndarray, np.ndarray | None] = (
        np.inf,
        bin_pose(layout, config.bin_clearance),
        None,
    )
    for yaw in config.bin_yaws_deg:
        T = bin_pose(layout, config.bin_clearance, yaw)
        ik = kin.ik(T, q, max_restarts=3)
        if ik.success and (t := joint_motion_time(q, ik.q)) < best[0]:
            best = (t, T, ik.q)
    return best[1], best[2]
