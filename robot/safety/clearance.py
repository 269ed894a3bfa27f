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

import coal
import numpy as np
import pinocchio as pin

from robot.safety.collision import MAX_CONTACTS, STEP, CollisionChecker, RobotCollision
from robot.safety.motion_checks import LINEAR_PATH_SAMPLES, interpolated
from robot.safety.world_model import KINDS, RESOLUTION, WorldModel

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


def hand_hits(checker: CollisionChecker, poses: Sequence[np.ndarray]) -> dict[str, int]:
    """The hand alone (and the held fruit) of ``checker``, placed by TCP ``poses`` (4×4, base
    frame) with no IK: by kind, the most contacts at any pose. The planner's first, cheap look
    at a straight way in or out (the hand touches no more than the whole robot there); only
    octree cells within the hand's reach of a pose's TCP are given to coal."""
    local = checker.hand_placements()
    parts = [(i, M, _extent(checker.geometry.geometryObjects[i])) for i, M in local.items()]
    request = coal.CollisionRequest()
    request.security_margin, request.num_max_contacts = checker.margin, MAX_CONTACTS
    T = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    hits = {kind: np.zeros(len(T), dtype=int) for kind in (*KINDS, "zone")}
    slack = checker.margin + 0.87 * RESOLUTION  # (a cell's centre: within half its diagonal)
    reach = max((float(np.linalg.norm(M.translation)) + e for _, M, e in parts), default=0) + slack
    lo, hi = T[:, :3, 3].min(axis=0) - reach, T[:, :3, 3].max(axis=0) + reach
    for k, o in enumerate(checker.objects):
        tf_o = coal.Transform3s(o.placement.rotation, o.placement.translation)
        centres = None
        if o.centres is not None:  # the cells the hand can reach anywhere on the path
            centres = o.centres[np.all((o.centres >= lo) & (o.centres <= hi), axis=1)]
            if len(centres) == 0:
                continue
        for i, M, extent in parts:
            if (i, k) not in checker.pairs:
                continue
            # where the part's origin is at each pose: only the poses with a cell in the
            # part's reach go to coal
            at = T[:, :3, :3] @ M.translation + T[:, :3, 3]  # (P, 3)
            near = np.ones(len(T), dtype=bool)
            if centres is not None:
                gap = extent + slack
                near = (((at[:, None] - centres[None]) ** 2).sum(axis=2) < gap**2).any(axis=1)
            for p in np.flatnonzero(near):
                placed = pin.SE3(T[p]) * M
                hits[o.kind][p] += coal.collide(
                    checker.geometry.geometryObjects[i].geometry,
                    coal.Transform3s(placed.rotation, placed.translation),
                    o.geometry,
                    tf_o,
                    request,
                    coal.CollisionResult(),
                )
    checker.checks += len(T)
    return {kind: int(h.max(initial=0)) for kind, h in hits.items()}


def _extent(go: pin.GeometryObject) -> float:
    """How far the geometry reaches from its own origin (its bounding box's farthest corner)."""
    go.geometry.computeLocalAABB()
    box = go.geometry.aabb_local
    return float(np.linalg.norm(np.maximum(np.abs(box.min_), np.abs(box.max_))))


@dataclass(frozen=True)
class Clearance:
    """The attempt's world as an empty hand meets it, and as one holding the fruit."""

    empty: CollisionChecker
    holding: CollisionChecker

    @classmethod
    def of(cls, world: WorldModel, radius: float, robot: RobotCollision | None = None) -> Clearance:
        robot = robot or shared_robot()
        return cls(CollisionChecker(world, robot), CollisionChecker(world, robot, carrying=radius))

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
