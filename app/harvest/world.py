"""What one attempt knows of the tree around its target, as the world every motion is checked
against: the obstacle points of both cameras (:mod:`localisation.obstacles`) and the cell's
keep-out zones, as a :class:`robot.safety.world_model.WorldModel`, with the target's own
branch (the bark beside the fruit, where its stem is) kept apart: the hand closing on the
fruit may come nearer it than to anything else (:data:`robot.safety.world_model.OWN_REACH`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from localisation.obstacles import Obstacles, obstacle_points
from localisation.types import RGBDFrame
from robot.kinematics import FR3Kinematics
from robot.safety.clearance import without_arm
from robot.safety.keepout import KeepOut
from robot.safety.world_model import WorldModel


@dataclass(frozen=True)
class ObstaclesNear(Obstacles):
    """:class:`Obstacles` seen around a target: ``G`` (3,) and its fruit's ``radius``, m."""

    G: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    radius: float = 0.0


@dataclass
class Sightings:
    """The frames an attempt saw the tree in: ``tree`` the fixed camera's at the attempt's
    start (for the plan: an earlier pick may have changed the tree since the scan), with
    ``tree_q`` where the arm was then; ``view`` the arm camera's at the view the target was
    last seen from."""

    tree: RGBDFrame | None = None
    tree_q: np.ndarray | None = None
    view: RGBDFrame | None = None

    def obstacles_near(
        self, kin: FR3Kinematics, G: np.ndarray, seen: np.ndarray, radius: float
    ) -> ObstaclesNear | None:
        """What the cameras saw of the tree around G (``seen``: the fruit's rough centre, what
        lies near it is the fruit too): from the arm camera's view (near, but blind nearer
        than the D415's 0.28 m, where a branch between camera and fruit can be) and from the
        fixed camera (less the arm at ``tree_q``, where it was in view)."""
        parts = []
        if self.view is not None:
            parts.append(obstacle_points(self.view, G, radius, also_fruit=[seen]))
        if self.tree is not None and self.tree_q is not None:
            tree = obstacle_points(self.tree, G, radius, also_fruit=[seen])
            rigid, fruit = (without_arm(p, kin, self.tree_q) for p in (tree.rigid, tree.fruit))
            parts.append(Obstacles(rigid, fruit))
        if not parts:
            return None
        merged = Obstacles.merge(parts)
        return ObstaclesNear(merged.rigid, merged.fruit, np.asarray(G, dtype=np.float64), radius)


def attempt_world(obstacles: Obstacles | None, keepout: KeepOut) -> WorldModel:
    """The world of ``obstacles`` and ``keepout``'s zones (grown by its margin); when they
    were seen around a target (:class:`ObstaclesNear`), its own branch kept apart."""
    target = (obstacles.G, obstacles.radius) if isinstance(obstacles, ObstaclesNear) else None
    return WorldModel.from_obstacles(
        obstacles, keepout.zones, target=target, zone_margin=keepout.margin
    )
