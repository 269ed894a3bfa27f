"""The whole robot against the world: every FR3 link, the Franka Hand at its finger width and
the held fruit, checked with coal against a :class:`robot.safety.world_model.WorldModel`.

:class:`RobotCollision` (:mod:`robot.safety.robot_geometry`) is the robot's collision model.

:class:`CollisionChecker` answers for one world:

- ``config_free(q)``: no part of the robot within :data:`MARGIN` (10 mm) of a blocking object.
  10 mm: the D415's depth noise near half a metre is about 5 mm, the arm tracks a motion to a
  few millimetres, and a 1 cm octree cell already covers the point that filled it. The one
  exception: the hand and the held fruit against the target's own branch keep
  :data:`GRASP_MARGIN` (4 mm; :mod:`robot.safety.world_model` says which cells and why).
- ``segment_free(q0, q1)``: the straight joint motion keeps MARGIN / 2 (5 mm) from every
  blocking object all along (franky's joint motions are not straight in q: the guard hands
  ``path_collision`` the path franky will command, :func:`robot.arm.dynamics.commanded_path`)
  (GRASP_MARGIN / 2 for the exception, and then the hand's other pairs 8 mm). The bound it rests
  on: a point of the robot at distance d from joint i's origin moves at most d·|Δq_i| when that
  joint turns by Δq_i, so |Δp| ≤ Σ_i r_i |Δq_i|, with r_i (:attr:`RobotCollision.lever`) the
  farthest any collision geometry (fingers fully open, the largest held fruit) can be from joint
  i's origin — by the triangle inequality, the lengths of the links between plus the geometry's
  own extent. With ``continuous`` (the default) the motion is certified from graded samples
  (:mod:`robot.safety.continuous`: each sample's clearance, bracketed by coal queries at a few
  margins, lets the samples be as far apart as that clearance allows, and the proof is there);
  without it, sampled at a fixed resolution: no point of the robot moving more than :data:`STEP`
  between two samples, each sample clear by MARGIN, every configuration between two samples lies
  within STEP / 2 of one of them, so with STEP = MARGIN every point keeps MARGIN / 2. Both keep
  the same 5 mm; the fixed resolution is the certificate's worst case (no interval is split
  finer than STEP).
- ``tcp_path_free(poses, q_start)``: a Cartesian path along its IK (from ``q_start``, each
  pose's solution seeding the next), each step between solutions checked as a joint segment.
- The robot against itself (:mod:`robot.safety.self_collision`): ``config_free``,
  ``collision`` and the segment checks also ask that no two of the robot's parts that are
  not neighbours come within :data:`~robot.safety.self_collision.SELF_MARGIN` (5 mm), a
  joint motion certified by conservative advancement pair by pair (its proof is there).
- ``config_hits``, ``segment_hits``, ``path_hits``: how much of each kind a
  motion touches, for the planner's ranking. ``checks`` counts what was checked (the bench).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence

import coal
import numpy as np
import pinocchio as pin

from robot.safety.continuous import CACHED, Grader, certify, coarse_to_fine
from robot.safety.robot_geometry import (
    FINGER_OPENING,
    MAX_FRUIT_RADIUS,
    N_ARM,
    Collision,
    RobotCollision,
)
from robot.safety.self_collision import SELF_MARGIN, SelfCollision
from robot.safety.world_model import KINDS, WorldModel

_Found = tuple[float, Collision] | None  # where along a segment, and what it touches

# the last joint of each group of parts certified on its own (short lever arms near the base)
GROUPS = (4,)
MARGIN = 0.01  # m between the robot (its samples) and anything it must not touch
GRASP_MARGIN = 0.004  # m between the hand (or the held fruit) and the target's own branch
STEP = MARGIN  # m any point of the robot may move between two checked samples
HAND_LINKS = ("fr3_hand", "fr3_leftfinger", "fr3_rightfinger", "held fruit")
IK_TOLERANCE = {"position_tolerance": 1e-4, "rotation_tolerance": 1e-3}  # 0.1 mm, 0.06°
MAX_CONTACTS, COUNTED = 20, 16  # counting: contacts a pair, samples


class CollisionChecker:
    """The robot against one ``world`` (see the module docstring).

    Args:
        world: what is there this attempt.
        robot: the shared collision model (loaded when None).
        blocking: the kinds that make a configuration not free (``"rigid"``, ``"fruit"``,
            ``"zone"``); the ``*_hits`` methods count every kind.
        margin: metres; ``carrying``: the held fruit's radius, or None; ``opening``: metres
            between the fingers.
        continuous: certify joint motions from graded samples (else the fixed resolution;
            both proofs in the module docstring).
        self_margin: metres between two of the robot's own parts.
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
        continuous: bool = True,
        self_margin: float = SELF_MARGIN,
    ):
        self.world, self.robot = world, robot or RobotCollision()
        self.blocking, self.margin = tuple(blocking), margin
        self.opening, self.continuous = opening, continuous
        self.checks = 0
        self.kin = self.robot.kin
        self.own = SelfCollision(self.robot, self_margin)  # the robot against itself
        self._build(carrying)

    # ------------------------------------------------------------------ set-up

    def _build(self, carrying: float | None) -> None:
        geom = self.robot.geom.copy()
        if carrying is not None:
            if not 0.0 < carrying <= MAX_FRUIT_RADIUS:
                raise ValueError(f"a held fruit's radius must be in (0, {MAX_FRUIT_RADIUS}] m")
            geom.geometryObjects[self.robot.fruit_id].geometry = coal.Sphere(carrying)
        robot_geom, n_robot = geom.copy(), geom.ngeoms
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
        allow = [self.margin - self.margin_of(self.robot.parts[i], k) for i, k in self.pairs]
        self._free, self._count = pin.GeometryData(geom), pin.GeometryData(geom)
        self._free_all = pin.GeometryData(geom)  # (every kind active: is there anything?)
        for data in (self._free, self._count, self._free_all):
            for r, a in zip(data.collisionRequests, allow, strict=True):
                r.security_margin = self.margin - a
        for r in self._count.collisionRequests:
            r.num_max_contacts = MAX_CONTACTS
        for p, (_, k) in enumerate(self.pairs):
            if self.objects[k].kind not in self.blocking:
                self._free.deactivateCollisionPair(p)
        self._segments: dict[bytes, _Found] = {}
        blocks = [self.objects[k].kind in self.blocking for _, k in self.pairs]
        joints = [robot_geom.geometryObjects[i].parentJoint for i in range(n_robot)]
        group = [sum(j > end for end in GROUPS) for j in joints]
        self._graders, levers, self.keeps = [], [], []
        for g in range(len(GROUPS) + 1):  # (each graded and certified on its own)
            mine = [b and group[i] == g for b, (i, _) in zip(blocks, self.pairs, strict=True)]
            self._graders.append(
                Grader(
                    self.robot.model,
                    robot_geom,
                    self.objects,
                    self.pairs,
                    mine,
                    self.margin,
                    self.robot.reach,
                    allow,
                )
            )
            levers.append(self.robot.levers[[i for i in range(n_robot) if group[i] == g]].max(0))
            # each pair keeps half its own margin between samples (robot.safety.continuous)
            allowed = max((a for a, m in zip(allow, mine, strict=True) if m), default=0.0)
            self.keeps.append(0.5 * (self.margin + allowed))
        self._levers = np.stack(levers)  # (2, 7): r_i of each group

    def margin_of(self, part: str, k: int) -> float:
        """The margin between the robot ``part`` and object ``k``: GRASP_MARGIN for the hand
        (and the held fruit) against the target's own branch (:mod:`robot.safety.world_model`),
        else the checker's."""
        if self.objects[k].own and part in HAND_LINKS:
            return min(self.margin, GRASP_MARGIN)
        return self.margin

    def forget(self) -> None:
        """Drop the cached grades and segments (a benchmark's cold start)."""
        for grader in self._graders:
            grader.clear()
        self._segments.clear()

    def set_world(self, world: WorldModel) -> None:
        """Check against ``world`` from now on (the hand's state is kept)."""
        self.world = world
        self._build(self.carrying)

    def hold(self, radius: float | None, opening: float = FINGER_OPENING) -> None:
        """From now on the hand holds a fruit of ``radius`` (m; None: none), ``opening`` wide."""
        self.opening = opening
        self.forget()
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
        if not self.continuous:
            return not self._collide(q, self._free, first=True) and self._self_clear(q)
        self.checks += 1
        full = self.robot.full_q(q, self.opening)
        return all(grader.grade(full) > 0.0 for grader in self._graders) and self._self_clear(q)

    def _self_clear(self, q: np.ndarray) -> bool:
        return self.own.collision(q, carrying=self.carrying) is None

    def grade(self, q: np.ndarray, want: float = 0.0, group: int | None = None) -> float:
        """How clear ``q`` (7,) is of every blocking object, m: a level of
        :class:`robot.safety.continuous.Grader` (0: within the margin), at least ``want``
        where one is clear; of one ``group`` of parts (:data:`GROUPS`)."""
        self.checks += 1
        full = self.robot.full_q(q, self.opening)
        graders = self._graders if group is None else [self._graders[group]]
        return min(grader.grade(full, want) for grader in graders)

    @property
    def configs_checked(self) -> int:
        """Configurations checked so far (the benchmark's name for :attr:`checks`)."""
        return self.checks

    def collision(self, q: np.ndarray) -> Collision | None:
        """The first blocking contact at ``q`` (the world's, then the robot's own parts'),
        or None."""
        return self._world_collision(q) or self.own.collision(q, carrying=self.carrying)

    def _world_collision(self, q: np.ndarray) -> Collision | None:
        if self._collide(q, self._free, first=False):  # (every pair: the first to name)
            for p, (i, k) in enumerate(self.pairs):
                res = self._free.collisionResults[p]
                if self._free.activeCollisionPairs[p] and res.isCollision():
                    o = self.objects[k]
                    part = self.robot.parts[i]
                    return Collision(part, o.name, o.kind, self.margin_of(part, k))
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
        touches (the world, then the robot itself), or None."""
        q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
        found = self._world_segment(q0, q1)
        if found is None:
            found = self._cached(
                b"self" + q0.tobytes() + q1.tobytes(),
                lambda: self.own.segment_collision(q0, q1, carrying=self.carrying),
            )
        return found

    def path_collision(self, path: np.ndarray) -> tuple[int, float, Collision] | None:
        """Where (the piece, the fraction of it) and what the joint path through ``path``
        (K, 7), straight in q between its points, first touches: the world along each piece
        (:meth:`_world_segment`), then the robot itself along the whole path; or None."""
        path = np.asarray(path, dtype=np.float64)
        for k in range(len(path) - 1):
            found = self._world_segment(path[k], path[k + 1])
            if found is not None:
                return k, found[0], found[1]
        return self.own.path_collision(path, carrying=self.carrying)

    def _world_segment(self, q0: np.ndarray, q1: np.ndarray) -> tuple[float, Collision] | None:
        """Where and what of the world the joint motion ``q0`` → ``q1`` first touches, or
        None. Coarse to fine (the end first, then halves), so a blocked motion is found after
        few checks; certified from graded samples or at the fixed resolution (``continuous``,
        module docstring)."""
        if not self.continuous:
            return self._sampled(q0, q1)

        def certified() -> tuple[float, Collision] | None:
            lengths = self._levers @ np.abs(q1 - q0)
            at = certify(
                lambda s, want, g: self.grade(q0 + s * (q1 - q0), want, g), lengths, self.keeps
            )
            if at is None:
                return None
            named = self._world_collision(q0 + at * (q1 - q0))
            # (None cannot be: the same pairs and margin)
            return at, named or Collision("robot", "an obstacle", "rigid")

        return self._cached(q0.tobytes() + q1.tobytes(), certified)

    def _cached(self, key: bytes, compute: Callable[[], _Found]) -> _Found:
        """A segment's result, computed once (the planner checks its path's segments again;
        the world's and the robot's own under keys of their own)."""
        if key not in self._segments:
            if len(self._segments) >= CACHED:
                self._segments.clear()
            self._segments[key] = compute()
        return self._segments[key]

    def _sampled(self, q0: np.ndarray, q1: np.ndarray) -> tuple[float, Collision] | None:
        """:meth:`_world_segment` at the fixed resolution (the check before issue 19's
        speed-up, kept for the benchmark's comparison)."""
        n = self.samples(q0, q1)
        for k in coarse_to_fine(n):
            q = q0 + (k / n) * (q1 - q0)
            if self._collide(q, self._free, first=True):
                c = self._world_collision(q)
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
        found = self.path_collision(np.stack(self.tcp_path(poses, q_start)))
        return None if found is None else (found[0], found[2])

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
