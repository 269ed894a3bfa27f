"""The attempt's world: what the cameras saw around a target keeps the target's own branch
apart (the hand may come nearer it); seen around nothing, it does not."""

from __future__ import annotations

import numpy as np

from app.harvest.world import ObstaclesNear, attempt_world
from localisation.obstacles import Obstacles
from robot.kinematics import FR3Kinematics
from robot.safety.keepout import Cylinder, KeepOut
from robot.safety.world_model import OWN_REACH

R = 0.035
G = np.array([0.549, 0.0, 0.5])


def behind() -> np.ndarray:
    """A branch across, its cells' near face 6 mm behind the fruit at G."""
    return np.array([[0.595, y, 0.505] for y in np.arange(-0.1, 0.1, 0.01)])


def test_the_attempts_world_keeps_the_targets_branch_apart_only_around_a_target():
    kin = FR3Kinematics()
    trunk = KeepOut([Cylinder("tree trunk", 0.8, 0.0, 0.05, 0.0, 1.0)], kin)
    near = attempt_world(ObstaclesNear(behind(), np.empty((0, 3)), G, R), trunk)
    assert {o.name: o.own for o in near.objects} == {
        "branches": False,
        "target's branch": True,
        "tree trunk": False,
    }
    own = next(o for o in near.objects if o.own)
    assert np.all(np.linalg.norm(own.centres - G, axis=1) < R + OWN_REACH)
    plain = attempt_world(Obstacles(behind(), np.empty((0, 3))), trunk)
    assert not any(o.own for o in plain.objects) and plain.cells("rigid") == near.cells("rigid")
