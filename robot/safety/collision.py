"""The whole robot against the world: every FR3 link, the Franka Hand at its finger width and
the held fruit, checked with coal against a :class:`robot.safety.world_model.WorldModel`.

:class:`RobotCollision` is the robot's collision model: pinocchio's ``GeometryModel`` of the
collision elements of the shipped ``robot/description/fr3.urdf`` (franky-sim's ``*_coll.stl``
for link0–link7 and the hand, Franka's boxes for the fingers), each mesh replaced by its
convex hull (a superset of the mesh, and coal's GJK on a convex is faster than on triangles),
the fingers at ``opening / 2`` each, and, while carrying, a sphere of the fruit's radius at the
TCP. Its kinematics are the 7-joint model's (the same joint placements; a test holds them equal).

:class:`CollisionChecker` answers for one world:

- ``config_free(q)``: no part of the robot within :data:`MARGIN` (10 mm) of a blocking object.
  10 mm: the D415's depth noise near half a metre is about 5 mm, the arm tracks a motion to a
  few millimetres, and a 1 cm octree cell already covers the point that filled it.
- ``segment_free(q0, q1)``: the straight joint motion (as the FR3's joint motions are, in q)
  sampled so that no point of the robot moves more than :data:`STEP` between two samples. The
  bound: a point of the robot at distance d from joint i's origin moves at most d·|Δq_i| when
  that joint turns by Δq_i, so |Δp| ≤ Σ_i r_i |Δq_i|, with r_i (:attr:`RobotCollision.lever`)
  the farthest any collision geometry (fingers fully open, the largest held fruit) can be from
  joint i's origin — by the triangle inequality, the lengths of the links between plus the
  geometry's own extent. Each sample is clear by MARGIN, every configuration between two
  samples lies within STEP / 2 of one of them, so with STEP = MARGIN every point of the
  motion keeps MARGIN / 2 (5 mm) from every obstacle; a thin obstacle between samples is
  within MARGIN of the nearer one and is caught.
- ``tcp_path_free(poses, q_start)``: a Cartesian path along its IK (from ``q_start``, each
  pose's solution seeding the next), each step between solutions checked as a joint segment.
- ``config_hits``, ``segment_hits``, ``path_hits``: how much of each kind a
  motion touches, for the planner's ranking. ``checks`` counts what was checked (the bench).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from robot.kinematics import FR3Kinematics
from robot.safety.world_model import KINDS, WorldModel

MARGIN = 0.01  # m between the robot (its samples) and anything it must not touch
STEP = MARGIN  # m any point of the robot may move between two checked samples
FINGER_OPENING = 0.08  # m between the open hand's fingertips
MAX_FRUIT_RADIUS = 0.06  # m: the largest held fruit the lever arms allow for
HAND_LINKS = ("fr3_hand", "fr3_leftfinger", "fr3_rightfinger", "held fruit")
IK_TOLERANCE = {"position_tolerance": 1e-4, "rotation_tolerance": 1e-3}  # 0.1 mm, 0.06°
MAX_CONTACTS, COUNTED, N_ARM = 20, 16, 7  # counting: contacts a pair, samples; arm joints


def collision_urdf_path() -> Path:
    """The FR3 description with its collision elements (``robot/description/fr3.urdf``)."""
    if not (path := Path(__file__).parents[1] / "description/fr3.urdf").is_file():
        raise FileNotFoundError(f"the FR3 collision description is missing at {path}")
    return path


@dataclass(frozen=True)
class Collision:
    """What touched what: the robot ``part`` (a link, the held fruit), the object's ``name``."""

    part: str
    name: str
    kind: str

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
        self.lever = self._lever_arms()
        self.kin = FR3Kinematics()  # (the same joints: the IK of the Cartesian paths)

    def _lever_arms(self) -> np.ndarray:
        """r_i (7,), metres: no collision geometry is farther than r_i from joint i's origin."""
        m, lever = self.model, np.zeros(N_ARM)
        for go in self.geom.geometryObjects:
            go.geometry.computeLocalAABB()
            box = go.geometry.aabb_local
            corners = np.array(np.meshgrid(*zip(box.min_, box.max_, strict=True))).reshape(3, -1)
            extent = np.linalg.norm(corners, axis=0).max()
            reach = float(np.linalg.norm(go.placement.translation) + extent)
            j = go.parentJoint
            while j > 0:  # up the chain: each joint's offset (and a finger's travel) adds
                if j <= N_ARM:
                    lever[j - 1] = max(lever[j - 1], reach)
                travel = FINGER_OPENING / 2 if j > N_ARM else 0.0
                reach += float(np.linalg.norm(m.jointPlacements[j].translation)) + travel
                j = m.parents[j]
        return lever

    def full_q(self, q: np.ndarray, opening: float) -> np.ndarray:
        """The 9-joint configuration: the arm's ``q`` (7,), each finger at ``opening / 2``."""
        return np.concatenate([np.asarray(q, dtype=np.float64), [opening / 2] * 2])


class CollisionChecker:
    """The robot against one ``world`` (see the module docstring).

    Args:
        world: what is there this attempt.
        robot: the shared collision model (loaded when None).
        blocking: the kinds that make a configuration not free (``"rigid"``, ``"fruit"``,
            ``"zone"``); the ``*_hits`` methods count every kind.
        margin: metres; ``carrying``: the held fruit's radius, or None; ``opening``: metres
            between the fingers.
    """

    def __init__(
        self,
        world: WorldModel,
        robot: RobotCollision | None = None,
        *,
        blocking: Sequence[str] = ("rigid", "fruit", "zone"),
        margin: float = MARGIN,
        carrying: float | None = None,
        opening: float = FINGER_OPENING,
    ):
        self.world, self.robot = world, robot or RobotCollision()
        self.blocking, self.margin = tuple(blocking), margin
        self.opening = opening
        self.checks = 0
        self.kin = self.robot.kin
        self._build(carrying)

    # ------------------------------------------------------------------ set-up

    def _build(self, carrying: float | None) -> None:
        geom = self.robot.geom.copy()
        if carrying is not None:
            if not 0.0 < carrying <= MAX_FRUIT_RADIUS:
                raise ValueError(f"a held fruit's radius must be in (0, {MAX_FRUIT_RADIUS}] m")
            geom.geometryObjects[self.robot.fruit_id].geometry = coal.Sphere(carrying)
        n_robot = geom.ngeoms
        self.objects = []
        for o in self.world.objects:
            self.objects.append(o)
            geom.addGeometryObject(pin.GeometryObject(o.name, 0, o.placement, o.geometry))
        self.pairs: list[tuple[int, int]] = []
        for i in range(n_robot):
            if i == self.robot.fruit_id and carrying is None:
                continue
            for k in range(len(self.objects)):
                geom.addCollisionPair(pin.CollisionPair(i, n_robot + k))
                self.pairs.append((i, k))
        self.geometry, self.carrying = geom, carrying
        self._data = self.robot.model.createData()
        self._free, self._count = pin.GeometryData(geom), pin.GeometryData(geom)
        for r in self._free.collisionRequests:
            r.security_margin = self.margin
        for r in self._count.collisionRequests:
            r.security_margin, r.num_max_contacts = self.margin, MAX_CONTACTS
        self._free_all = pin.GeometryData(geom)  # (every kind active: is there anything?)
        for r in self._free_all.collisionRequests:
            r.security_margin = self.margin
        for p, (_, k) in enumerate(self.pairs):
            if self.objects[k].kind not in self.blocking:
                self._free.deactivateCollisionPair(p)

    def set_world(self, world: WorldModel) -> None:
        """Check against ``world`` from now on (the hand's state is kept)."""
        self.world = world
        self._build(self.carrying)

    def hold(self, radius: float | None, opening: float = FINGER_OPENING) -> None:
        """From now on the hand holds a fruit of ``radius`` (m; None: none), ``opening`` wide."""
        self.opening = opening
        if radius != self.carrying:
            self._build(radius)

    # ------------------------------------------------------------------ configurations

    def _collide(self, q: np.ndarray, data: pin.GeometryData, *, first: bool) -> bool:
        self.checks += 1
        if not self.pairs:
            return False
        full = self.robot.full_q(q, self.opening)
        return pin.computeCollisions(self.robot.model, self._data, self.geometry, data, full, first)

    def config_free(self, q: np.ndarray) -> bool:
        """No part of the robot at ``q`` (7,) within the margin of a blocking object."""
        return not self._collide(q, self._free, first=True)

    def collision(self, q: np.ndarray) -> Collision | None:
        """The first blocking contact at ``q``, or None."""
        if self._collide(q, self._free, first=False):  # (every pair: the first to name)
            for p, (i, k) in enumerate(self.pairs):
                res = self._free.collisionResults[p]
                if self._free.activeCollisionPairs[p] and res.isCollision():
                    o = self.objects[k]
                    return Collision(self.robot.parts[i], o.name, o.kind)
        return None

    def config_hits(self, q: np.ndarray) -> dict[str, int]:
        """Octree cells (per robot part) and zones within the margin at ``q``, by kind."""
        out = dict.fromkeys((*KINDS, "zone"), 0)
        if self._collide(q, self._count, first=False):
            for p, (_, k) in enumerate(self.pairs):
                res = self._count.collisionResults[p]
                if res.isCollision():
                    out[self.objects[k].kind] += res.numContacts()
        return out

    def hand_placements(self) -> dict[int, pin.SE3]:
        """The hand's parts (and the held fruit) that are checked, by geometry index, each
        placed in the TCP frame (the fingers at ``opening``): for the planner's look at a
        straight path with the hand alone (:func:`robot.safety.clearance.hand_hits`)."""
        model, data = self.robot.model, self._data
        full = self.robot.full_q(np.zeros(N_ARM), self.opening)
        pin.updateGeometryPlacements(model, data, self.geometry, self._count, full)
        tcp = model.getFrameId("fr3_hand_tcp")
        T_tcp_base = pin.updateFramePlacement(model, data, tcp).inverse()
        parts = {i for i, _ in self.pairs if self.robot.parts[i] in HAND_LINKS}
        return {i: T_tcp_base * self._count.oMg[i] for i in parts}

    # ------------------------------------------------------------------ motions

    def samples(self, q0: np.ndarray, q1: np.ndarray) -> int:
        """How many steps the joint motion from ``q0`` to ``q1`` is checked in: no point of the
        robot moves more than :data:`STEP` in one (the bound of the module docstring)."""
        dq = np.abs(np.asarray(q1, dtype=np.float64) - np.asarray(q0, dtype=np.float64))
        return max(1, int(np.ceil(float(dq @ self.robot.lever) / STEP)))

    def segment_collision(self, q0: np.ndarray, q1: np.ndarray) -> tuple[float, Collision] | None:
        """Where (the fraction of the motion) and what the joint motion ``q0`` → ``q1`` first
        touches, or None. The samples are checked coarse to fine (the end first, then halves),
        so a blocked motion is found after few checks."""
        q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
        n = self.samples(q0, q1)
        for k in _coarse_to_fine(n):
            q = q0 + (k / n) * (q1 - q0)
            if not self.config_free(q):
                c = self.collision(q)
                if c is not None:
                    return k / n, c
        return None

    def segment_free(self, q0: np.ndarray, q1: np.ndarray) -> bool:
        """The joint motion ``q0`` → ``q1`` keeps clear (the bound of the module docstring)."""
        return self.segment_collision(q0, q1) is None

    def segment_hits(
        self, q0: np.ndarray, q1: np.ndarray, *, coarse: bool = False
    ) -> dict[str, int]:
        """By kind, the most contacts at any sample of the joint motion (all 0: every sample
        is clear). Counts rank; :meth:`segment_free` decides. ``coarse``: :data:`COUNTED`
        steps at most, whatever the bound asks (the planner's ranking; the guarded arm checks
        the motion it commands at the bound's resolution)."""
        q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
        n = min(self.samples(q0, q1), COUNTED) if coarse else self.samples(q0, q1)
        return self._most([q0 + (k / n) * (q1 - q0) for k in range(n + 1)])

    def _most(self, configurations: Sequence[np.ndarray]) -> dict[str, int]:
        """By kind, the most contacts at any of ``configurations`` (counted only where a quick
        check finds anything at all)."""
        out = dict.fromkeys((*KINDS, "zone"), 0)
        for q in configurations:
            if self._collide(q, self._free_all, first=True):
                hits = self.config_hits(q)
                out = {kind: max(v, hits[kind]) for kind, v in out.items()}
        return out

    def tcp_path(self, poses: Sequence[np.ndarray], q_start: np.ndarray) -> list[np.ndarray]:
        """The joint configurations that follow the TCP ``poses`` from ``q_start`` (IK seeded
        by the previous one; ``q_start`` first). Raises ValueError where IK fails."""
        path = [np.asarray(q_start, dtype=np.float64)]
        for i, T in enumerate(poses):
            ik = self.kin.ik(T, path[-1], max_restarts=0, **IK_TOLERANCE)
            if not ik.success:
                raise ValueError(f"the path's pose {i + 1} has no IK solution: {ik.message}")
            path.append(ik.q)
        return path

    def tcp_path_collision(
        self, poses: Sequence[np.ndarray], q_start: np.ndarray
    ) -> tuple[int, Collision] | None:
        """The first step (0-based) of a Cartesian path, and what it touches, or None."""
        path = self.tcp_path(poses, q_start)
        steps = (self.segment_collision(a, b) for a, b in itertools.pairwise(path))
        return next(((i, f[1]) for i, f in enumerate(steps) if f is not None), None)

    def tcp_path_free(self, poses: Sequence[np.ndarray], q_start: np.ndarray) -> bool:
        try:
            return self.tcp_path_collision(poses, q_start) is None
        except ValueError:
            return False

    def path_hits(self, path: Sequence[np.ndarray], *, coarse: bool = False) -> dict[str, int]:
        """:meth:`segment_hits` over a path of configurations, the most of each kind;
        ``coarse``: at the path's own configurations (a Cartesian path's IK samples), or
        COUNTED steps of a single joint motion."""
        if coarse and len(path) > 2:
            return self._most(path)
        out = dict.fromkeys((*KINDS, "zone"), 0)
        for a, b in itertools.pairwise(path):
            hits = self.segment_hits(a, b, coarse=coarse)
            out = {kind: max(v, hits[kind]) for kind, v in out.items()}
        return out


def _coarse_to_fine(n: int) -> list[int]:
    """0 … n, the end first, then the middle, the quarters, …: each once."""
    order, seen, stride = [n, 0], {0, n}, 1 << max(0, (n - 1).bit_length())
    while stride >= 1:
        for k in range(stride, n, stride):
            if k not in seen:
                seen.add(k)
                order.append(k)
        stride //= 2
    return order
