"""Grasp planning for a spherical fruit: the approach axis, pre-grasp, grasp, detach, lift.

The approach is horizontal, along the line from the robot's base axis to G (so the hand comes
from the robot's side, away from the trunk behind the fruit); the TCP's z axis points along
it and the fingers close horizontally, across it, so the stem above the fruit passes between
them. The pre-grasp stands ``standoff`` back on the axis: the straight approach from there
keeps the open fingers (80 mm apart) around a fruit up to 70 mm wide. Detaching is one straight
pull back — rising, level or falling, whichever the planner finds clear of the branches — out
of the canopy (the stem breaks in its first centimetres); pure geometry, no motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from localisation import geometry as g

STANDOFF = 0.15  # m from G to the pre-grasp TCP
PULL_BACK = 0.22  # m back along the approach axis: out of the canopy
PULL_UP = 0.10  # m up while pulling (with the stem above, part of the pull is along it)


@dataclass(frozen=True)
class GraspPlan:
    G: np.ndarray
    axis: np.ndarray  # unit approach direction, base frame
    T_pregrasp: np.ndarray
    T_grasp: np.ndarray
    T_detach: np.ndarray
    q_pregrasp: np.ndarray | None = None  # the configuration chosen for the pre-grasp pose
    clearance_hits: int = 0  # rigid obstacle points the hand's paths touch (0: clear/unknown)
    fruit_hits: int = 0  # and other fruit's points

    def as_json(self) -> dict:
        return {
            "G": self.G.tolist(),
            "axis": self.axis.tolist(),
            "T_pregrasp": self.T_pregrasp.tolist(),
            "T_grasp": self.T_grasp.tolist(),
            "T_detach": self.T_detach.tolist(),
            "clearance_hits": self.clearance_hits,
            "fruit_hits": self.fruit_hits,
        }


def approach_rotation(axis: np.ndarray) -> np.ndarray:
    """TCP orientation with z along ``axis`` (not vertical) and the fingers closing
    horizontally."""
    z = np.asarray(axis, dtype=np.float64)
    y = np.cross([0.0, 0.0, 1.0], z)
    y /= np.linalg.norm(y)
    return np.column_stack([np.cross(y, z), y, z])


def plan_grasp(
    G: np.ndarray,
    *,
    standoff: float = STANDOFF,
    pitch_deg: float = 0.0,
    yaw_deg: float = 0.0,
    pull_up: float = PULL_UP,
    roll_deg: float = 0.0,
) -> GraspPlan:
    """The grasp of a fruit at G; ``pitch_deg`` tilts the approach down from the horizontal
    (for fruit hanging low, where a horizontal hand cannot reach the pre-grasp pose), and
    ``yaw_deg`` turns it about the vertical away from the line from the base (to come past a
    branch that blocked the first way in). The pull rises ``pull_up`` (negative: falls) over
    its ``PULL_BACK``. ``roll_deg`` turns the hand about the approach axis, so that the fingers
    close on a slant past a branch beside the fruit (at 45° the stem above still passes
    between them)."""
    G = np.asarray(G, dtype=np.float64)
    if G.shape != (3,) or not np.all(np.isfinite(G)):
        raise ValueError(f"G must be a finite 3-vector, got {G!r}")
    horizontal = np.array([G[0], G[1], 0.0])
    if np.linalg.norm(horizontal) < 0.2:
        raise ValueError("G is within 0.2 m of the robot's base axis: no horizontal approach")
    p, y = np.radians(pitch_deg), np.radians(yaw_deg)
    horizontal = g.rotvec_to_matrix([0.0, 0.0, y]) @ (horizontal / np.linalg.norm(horizontal))
    axis = np.cos(p) * horizontal + np.array([0.0, 0.0, -np.sin(p)])
    R = approach_rotation(axis) @ g.rotvec_to_matrix([0.0, 0.0, np.radians(roll_deg)])
    up = np.array([0.0, 0.0, 1.0])
    detach = G - PULL_BACK * axis + pull_up * up
    return GraspPlan(
        G=G,
        axis=axis,
        T_pregrasp=g.make_transform(R, G - standoff * axis),
        T_grasp=g.make_transform(R, G),
        T_detach=g.make_transform(R, detach),
    )
