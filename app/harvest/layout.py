"""The cell's site layout the harvest loop plans with: where the bin is and what to keep out of.

An operator states these for a real cell; on the simulated cell they come from the scenario
(the trunk's foot and radius, the bin's place and size), as a person would measure them.
Nothing here is the perception's business, and nothing reads the simulator's fruit truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from robot.arm.base import Arm
from robot.safety.guarded import GuardedArm
from robot.safety.keepout import Cylinder, KeepOut

if TYPE_CHECKING:  # a real cell's layout needs no simulator
    from robot.sim.scenario import Scenario

TRUNK_MARGIN = 0.03  # m added to the trunk's radius (bark, sway)


@dataclass(frozen=True)
class CellLayout:
    bin_centre: np.ndarray  # (x, y) of the bin, m
    bin_top: float  # height of the bin's rim, m
    keep_out: tuple[Cylinder, ...]

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> CellLayout:
        t = scenario.tree
        trunk = Cylinder(
            "tree trunk",
            t.trunk_position[0],
            t.trunk_position[1],
            t.trunk_radius + TRUNK_MARGIN,
            0.0,
            t.trunk_height,
        )
        return cls(np.array(scenario.bin.position, dtype=float), scenario.bin.size[2], (trunk,))

    def guard(self, arm: Arm) -> GuardedArm:
        """``arm`` behind the guard: every motion checked against the joint limits, the
        workspace, this layout's keep-out zones and, with the whole robot, the world the guard
        is given (its zones alone until a harvest attempt sets what the cameras see)."""
        return GuardedArm(arm, KeepOut(self.keep_out, arm.kinematics))
