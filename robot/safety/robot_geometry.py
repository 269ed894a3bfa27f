"""The robot's collision model, loaded once: see :mod:`robot.safety.collision`, which checks
it against the world.

:class:`RobotCollision` is the robot's collision model: pinocchio's ``GeometryModel`` of the
collision elements of the shipped ``robot/description/fr3.urdf`` (franky-sim's ``*_coll.stl``
for link0–link7 and the hand, Franka's boxes for the fingers), each mesh replaced by its
convex hull (a superset of the mesh, and coal's GJK on a convex is faster than on triangles),
the fingers at ``opening / 2`` each, and, while carrying, a sphere of the fruit's radius at the
TCP. Its kinematics are the 7-joint model's (the same joint placements; a test holds them equal).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from robot.kinematics import FR3Kinematics
from robot.safety.limits import HAND_MAX_WIDTH

FINGER_OPENING = HAND_MAX_WIDTH  # m between the open hand's fingertips
MAX_FRUIT_RADIUS = 0.06  # m: the largest held fruit the lever arms allow for
N_ARM = 7  # arm joints


def collision_urdf_path() -> Path:
    """The FR3 description with its collision elements (``robot/description/fr3.urdf``)."""
    if not (path := Path(__file__).parents[1] / "description/fr3.urdf").is_file():
        raise FileNotFoundError(f"the FR3 collision description is missing at {path}")
    return path


@dataclass(frozen=True)
class Collision:
    """What touched what: the robot ``part`` (a link, the held fruit), the object's ``name``,
    and the ``margin`` (m) that pair keeps, where known."""

    part: str
    name: str
    kind: str
    margin: float | None = None

    def __str__(self) -> str:
        return f"the {self.part.removeprefix('fr3_')} would touch the {self.name}"


class RobotCollision:
    """The robot's collision model (see the module docstring); load it once and share it."""

    def __init__(self, urdf: Path | None = None):
        urdf = urdf or collision_urdf_path()
        self.model = pin.buildModelFromUrdf(str(urdf))
        self.geom = pin.buildGeomFromUrdf(
            self.model, str(urdf), pin.GeometryType.COLLISION, package_dirs=[str(urdf.parent)]
        )
        for go in self.geom.geometryObjects:
            if isinstance(go.geometry, coal.BVHModelBase):
                go.geometry.buildConvexHull(True, "Qt")
                go.geometry = go.geometry.convex
        tcp_id = self.model.getFrameId("fr3_hand_tcp")
        tcp = self.model.frames[tcp_id]
        fruit = pin.GeometryObject(
            "held fruit", tcp.parentJoint, tcp.placement, coal.Sphere(MAX_FRUIT_RADIUS)
        )
        fruit.parentFrame = tcp_id
        self.fruit_id = self.geom.addGeometryObject(fruit)
        self.parts = [self.model.frames[go.parentFrame].name for go in self.geom.geometryObjects]
        self.parts[self.fruit_id] = "held fruit"
        self.levers, self.reach = self._lever_arms()
        self.lever = self.levers.max(axis=0)
        self.kin = FR3Kinematics()  # (the same joints: the IK of the Cartesian paths)

    def _lever_arms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per geometry (ngeoms, 7), metres: it is never farther than r_i from joint i's
        origin (0 where joint i does not move it); and per geometry, the farthest it can be
        from joint 1's origin (0: it never moves)."""
        m = self.model
        levers = np.zeros((self.geom.ngeoms, N_ARM))
        reach_base = np.zeros(self.geom.ngeoms)
        for g, go in enumerate(self.geom.geometryObjects):
            go.geometry.computeLocalAABB()
            box = go.geometry.aabb_local
            corners = np.array(np.meshgrid(*zip(box.min_, box.max_, strict=True))).reshape(3, -1)
            extent = np.linalg.norm(corners, axis=0).max()
            reach = float(np.linalg.norm(go.placement.translation) + extent)
            j = go.parentJoint
            while j > 0:  # up the chain: each joint's offset (and a finger's travel) adds
                if j <= N_ARM:
                    levers[g, j - 1] = reach
                if j == 1:
                    reach_base[g] = reach
                travel = FINGER_OPENING / 2 if j > N_ARM else 0.0
                reach += float(np.linalg.norm(m.jointPlacements[j].translation)) + travel
                j = m.parents[j]
        return levers, reach_base

    def full_q(self, q: np.ndarray, opening: float) -> np.ndarray:
        """The 9-joint configuration: the arm's ``q`` (7,), each finger at ``opening / 2``."""
        return np.concatenate([np.asarray(q, dtype=np.float64), [opening / 2] * 2])
