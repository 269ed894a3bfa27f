"""How clear a motion is, for the planner: what the whole robot touches of the attempt's world
(:mod:`robot.safety.collision`), and the robot's self-filter of what the cameras saw.

:class:`Clearance` holds the world as an empty hand meets it and as one holding the fruit (the
pulls); :func:`hand_hits` places the hand alone along a path, :func:`sweep` samples a straight
TCP path for it (no IK: a cheap first look), :func:`line` the poses a guarded linear motion is
checked at (along their IK).

A camera that sees the arm sees obstacles that are the arm itself: :func:`without_arm` drops the
points within ``ARM_RADIUS`` of its links.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
import pinocchio as pin

from robot.safety.collision import MAX_CONTACTS, STEP, CollisionChecker, RobotCollision
from robot.safety.motion_checks import LINEAR_PATH_SAMPLES, interpolated
from robot.safety.robot_geometry import FINGER_OPENING
from robot.safety.world_model import KINDS, WorldModel

if TYPE_CHECKING:
    from robot.kinematics import FR3Kinematics

ARM_RADIUS = 0.12  # m around the segments between the arm's link origins and to the TCP
Paths = tuple[list[np.ndarray], list[np.ndarray]]  # the way in's configurations, the pull's


class StraightPlan(Protocol):
    """A grasp's straight paths (:class:`robot.planning.grasp.GraspPlan` is one)."""

    T_pregrasp: np.ndarray
    T_grasp: np.ndarray
    T_detach: np.ndarray


@functools.cache
def shared_robot() -> RobotCollision:
    """The FR3's collision model, loaded once for the process."""
    return RobotCollision()


class HandSweep:
    """The hand alone (and the held fruit) of ``checker`` on a free-flying TCP, against the
    checker's world: the planner's first, cheap look at a straight way in or out, with no IK
    (the hand touches no more than the whole robot there); pinocchio checks a pose in one
    call."""

    def __init__(self, checker: CollisionChecker):
        self.checker = checker
        self.model = pin.Model()
        joint = self.model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "tcp")
        self.geom = pin.GeometryModel()
        for i, M in checker.hand_placements().items():
            go = checker.geometry.geometryObjects[i]
            self.geom.addGeometryObject(pin.GeometryObject(go.name, joint, M, go.geometry))
        parts = [checker.robot.parts[i] for i in checker.hand_placements()]
        n, self.kinds, margins = self.geom.ngeoms, [], []
        for o in checker.objects:
            self.geom.addGeometryObject(pin.GeometryObject(o.name, 0, o.placement, o.geometry))
        for i in range(n):
            for k, o in enumerate(checker.objects):
                self.geom.addCollisionPair(pin.CollisionPair(i, n + k))
                self.kinds.append(o.kind)
                margins.append(checker.margin_of(parts[i], k))  # (the target's branch: less)
        self.data, self.gdata = self.model.createData(), pin.GeometryData(self.geom)
        for r, margin in zip(self.gdata.collisionRequests, margins, strict=True):
            r.security_margin, r.num_max_contacts = margin, MAX_CONTACTS

    def hits(self, poses: Sequence[np.ndarray]) -> dict[str, int]:
        """By kind, the most contacts at any of the TCP ``poses`` (4×4, base frame)."""
        out = dict.fromkeys((*KINDS, "zone"), 0)
        for T in poses if self.kinds else ():
            self.checker.checks += 1
            q = pin.SE3ToXYZQUAT(pin.SE3(np.asarray(T, dtype=np.float64)))
            if pin.computeCollisions(self.model, self.data, self.geom, self.gdata, q, False):
                at = dict.fromkeys(out, 0)
                for result, kind in zip(self.gdata.collisionResults, self.kinds, strict=True):
                    at[kind] += result.numContacts()
                out = {kind: max(v, at[kind]) for kind, v in out.items()}
        return out


def hand_hits(checker: CollisionChecker, poses: Sequence[np.ndarray]) -> dict[str, int]:
    """:meth:`HandSweep.hits` of ``checker``'s hand along ``poses``."""
    return HandSweep(checker).hits(poses)


@dataclass(frozen=True)
class Clearance:
    """The attempt's world as an empty hand meets it, and as one holding the fruit."""

    empty: CollisionChecker
    holding: CollisionChecker
    empty_hand: HandSweep
    holding_hand: HandSweep

    @classmethod
    def of(
        cls,
        world: WorldModel,
        radius: float,
        robot: RobotCollision | None = None,
        opening: float = FINGER_OPENING,
    ) -> Clearance:
        """``opening``: how wide (m) the empty hand goes in."""
        robot = robot or shared_robot()
        empty = CollisionChecker(world, robot, opening=opening)
        holding = CollisionChecker(world, robot, carrying=radius)
        return cls(empty, holding, HandSweep(empty), HandSweep(holding))

    def straight_paths(self, plan: StraightPlan, q_pregrasp: np.ndarray) -> Paths | None:
        """The configurations of ``plan``'s straight way in and its pull, from ``q_pregrasp``,
        as the guarded arm checks them (None where their IK fails)."""
        try:
            way_in = self.empty.tcp_path(line(plan.T_pregrasp, plan.T_grasp), q_pregrasp)
            return way_in, self.holding.tcp_path(line(plan.T_grasp, plan.T_detach), way_in[-1])
        except ValueError:
            return None

    def motion_hits(self, q_now: np.ndarray, q: np.ndarray, paths: Paths) -> list[dict[str, int]]:
        """What the whole robot touches on the joint motion from ``q_now`` to ``q``, the way
        in and the pull (``paths``), coarsely (the guarded arm checks each motion it commands
        at the bound's resolution)."""
        return [
            self.empty.path_hits([q_now, q], coarse=True),
            self.empty.path_hits(paths[0], coarse=True),
            self.holding.path_hits(paths[1], coarse=True),
        ]


def line(T0: np.ndarray, T1: np.ndarray) -> list[np.ndarray]:
    """The poses a guarded linear motion from ``T0`` to ``T1`` is checked at (``T0`` left out)."""
    return list(interpolated(T0, T1, LINEAR_PATH_SAMPLES))


def sweep(T0: np.ndarray, T1: np.ndarray) -> np.ndarray:
    """TCP poses every :data:`~robot.safety.collision.STEP` along the line, both ends in."""
    n = max(1, int(np.ceil(np.linalg.norm(T1[:3, 3] - T0[:3, 3]) / STEP)))
    return np.concatenate([T0[None], interpolated(T0, T1, n)])


def without_arm(points: np.ndarray, kin: FR3Kinematics, q: np.ndarray) -> np.ndarray:
    """``points`` less those within ``ARM_RADIUS`` of the arm at ``q`` (``kin``: an
    :class:`~robot.kinematics.FR3Kinematics`)."""
    poses = kin.link_poses(q)
    chain = [poses[k][:3, 3] for k in sorted(poses)] + [kin.fk(q, "tcp")[:3, 3]]
    keep = np.ones(len(points), dtype=bool)
    for a, b in itertools.pairwise(chain):
        ab = b - a
        t = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        keep &= np.linalg.norm(points - (a + t[:, None] * ab), axis=1) > ARM_RADIUS
    return points[keep]
