"""A joint motion checked continuously: each configuration graded by how clear it is, and a
segment certified where those grades prove that every configuration between keeps clear.

:class:`Grader` grades a configuration ``q``: the largest of :data:`LEVELS` (and the margin)
within which no blocking object comes of any part of the robot, or 0 when one is within the
margin (``q`` is not free). A level is one coal collision query per pair with that security
margin (``distance < level``, exact to coal's GJK tolerance, ~1e-6 m, for the convex hulls and
the octree's cell boxes); above the margin the octree is asked as cubes of half the level, each
holding the 1 cm cells it merges (:func:`coarse`: a superset, so clear of it is clear of them,
and far fewer cells to traverse). coal's own distance on an octree costs ~100 times a collision
query, so distances are bracketed by levels instead. The grader also leaves out what cannot
matter: the base's link0 never moves, so its grade is computed once per world; a pair whose
object lies farther from joint 1's origin than the robot part can ever reach (its
:attr:`RobotCollision.reach`) plus the top level can never be within a level, and is not asked.
Grades are cached per configuration (the planner asks a state's validity, then a segment from
it).

:func:`certify` proves a segment ``q0 → q1`` clear or finds where it is not. Let D(s) be the
distance from the robot at ``q0 + s (q1 − q0)`` to the nearest blocking object, and
L = Σ_i r_i |q1_i − q0_i| (:attr:`RobotCollision.lever`): no point of the robot moves more
than L |s − s'| between s and s' (module docstring of :mod:`robot.safety.collision`), so D is
L-Lipschitz (and the distance of a group of the robot's parts, with the group's own lever
arms, is L_g-Lipschitz: each group is certified on its own, the proof is the same). Two
samples a < b graded d_a ≤ D(a), d_b ≤ D(b) give, for every s between,
D(s) ≥ max(d_a − L (s − a), d_b − L (b − s)) ≥ (d_a + d_b − L (b − a)) / 2. So where
L (b − a) ≤ d_a + d_b − 2·keep, every configuration of [a, b] keeps ``keep`` (half the margin,
5 mm, as the fixed resolution kept); else the middle is graded and both halves are taken in
turn, breadth first (coarse to fine: a blocked motion is found after few checks). A sample
graded 0 ends it: the motion is not free there. Every interval with both ends free and
L (b − a) ≤ 2·(margin − keep) is certified at once, so no interval is split finer than that
(the fixed resolution's step, STEP = margin, at keep = margin / 2) and the check ends; far
from the tree (grades of 8–32 cm) a whole segment is certified in a few samples.

A pair allowed nearer than the margin (the hand and the target's own branch, by ``a``) is
graded on its distance + a, which is as Lipschitz as the distance; the certificate then keeps
its distance ≥ keep − a, so the checker certifies the group holding it (the hand's) with
keep = (margin + a) / 2: that pair keeps half its own margin ((margin − a) / 2: 2 mm of 4 mm)
and the group's other pairs more than half of theirs (8 mm of 10 mm); that group's step floor
is then margin − a (4 mm). A group with no such pair keeps margin / 2.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence

import coal
import numpy as np
import pinocchio as pin

from robot.safety.world_model import Obstacle

LEVELS = (0.02, 0.04, 0.08, 0.16, 0.32)  # m above the margin a configuration is graded at
FIRST = 0.04  # m: the level a configuration is first graded at (2 cm cells: cheap)
CACHED = 4096  # configurations whose grade is kept (the cache is emptied when full)


class Grader:
    """Grades configurations of ``model`` (see the module docstring).

    Args:
        model: the robot's kinematics.
        robot: the robot's collision geometry (its parts only).
        objects: the world's objects, added after the robot's parts.
        pairs: (robot part, object index) per collision pair; ``blocking``: which block.
        margin: the clearance a free configuration keeps, m.
        reach: per robot part, the farthest it can be from joint 1's origin (0: it never
            moves).
        allowance: per collision pair, how much nearer than the margin it may come, m (the
            hand and the target's own branch): at every level m the pair is asked for
            m − allowance, so a grade is the least over the pairs of distance + allowance.
    """

    def __init__(
        self,
        model: pin.Model,
        robot: pin.GeometryModel,
        objects: Sequence[Obstacle],
        pairs: Sequence[tuple[int, int]],
        blocking: Sequence[bool],
        margin: float,
        reach: np.ndarray,
        allowance: Sequence[float],
    ):
        self.model, self.margin = model, margin
        self.levels = (margin, *(m for m in LEVELS if m > margin))
        self._data = model.createData()
        base = model.jointPlacements[1].translation
        static = [reach[i] == 0.0 for i, _ in pairs]
        far = [max(0.0, _distance(base, objects[k]) - reach[i]) for i, k in pairs]
        self._graded: list[tuple[pin.GeometryModel, pin.GeometryData]] = []
        for m in self.levels:
            geometry = robot.copy()
            for o in objects:  # above the margin, against cells of half the level (a superset)
                shape = o.geometry if m == margin else coarse(o, m / 2)
                geometry.addGeometryObject(pin.GeometryObject(o.name, 0, o.placement, shape))
            for i, k in pairs:
                geometry.addCollisionPair(pin.CollisionPair(i, robot.ngeoms + k))
            data = pin.GeometryData(geometry)
            for p, r in enumerate(data.collisionRequests):
                r.security_margin = m - allowance[p]
                r.enable_contact = False  # (no EPA: yes or no is enough)
                if not blocking[p] or static[p] or far[p] >= m:
                    data.deactivateCollisionPair(p)
            self._graded.append((geometry, data))
        self.static_grade = self._static(blocking, static, allowance)
        self._cache: dict[bytes, tuple[float, float]] = {}

    def _static(
        self, blocking: Sequence[bool], static: Sequence[bool], allowance: Sequence[float]
    ) -> float:
        """The grade of the parts that never move (the top level when there are none)."""
        q = pin.neutral(self.model)
        for m, (geometry, _) in zip(reversed(self.levels), reversed(self._graded), strict=True):
            data = pin.GeometryData(geometry)
            for p, r in enumerate(data.collisionRequests):
                r.security_margin = m - allowance[p]
                if not (blocking[p] and static[p]):
                    data.deactivateCollisionPair(p)
            if not pin.computeCollisions(self.model, self._data, geometry, data, q, True):
                return m
        return 0.0

    def clear(self) -> None:
        """Forget the cached grades (the hand's opening changed)."""
        self._cache.clear()

    def grade(self, q_full: np.ndarray, want: float = 0.0) -> float:
        """The largest level known clear at ``q_full`` (0: within the margin): the levels
        from the least one ≥ ``want`` (:data:`FIRST` at least) down, each a superset's check
        and cheaper than the one below it, until one is clear; the margin's exact check only
        when none is (a level above the margin clear is clear at the margin too)."""
        key = q_full.tobytes()
        clear, blocked = self._cache.get(key, (-1.0, np.inf))
        if clear == 0.0 or clear >= max(want, self.margin):
            return min(clear, self.static_grade)
        want = max(min(want, self.static_grade), FIRST)
        top = next((i for i, m in enumerate(self.levels) if m >= want), len(self.levels) - 1)
        for i in range(top, 0, -1):
            m = self.levels[i]
            if m <= clear:
                break
            if m < blocked:
                if self._clear_at(q_full, i):
                    clear = m
                    break
                blocked = m
        if clear < self.margin:
            clear = self.margin if self._clear_at(q_full, 0) else 0.0
        if len(self._cache) >= CACHED:
            self._cache.clear()
        self._cache[key] = (clear, blocked)
        return min(clear, self.static_grade)

    def _clear_at(self, q_full: np.ndarray, level: int) -> bool:
        """No active pair within ``self.levels[level]`` at ``q_full``."""
        geometry, data = self._graded[level]
        return not pin.computeCollisions(self.model, self._data, geometry, data, q_full, True)


def certify(
    grade: Callable[[float, float, int], float],
    lengths: Sequence[float],
    keeps: Sequence[float],
) -> float | None:
    """The fraction of the segment where a sample is not free, or None when the segment is
    certified to keep ``keeps[g]`` all along (the module docstring's proof), for each group of the
    robot's parts apart: ``grade(s, want, g)`` grades group g at fraction s (0 … 1) and
    ``lengths[g]`` is its L, metres (a group whose lever arms are short, or that is far from
    everything, is certified in fewer samples, and only the groups not yet certified on an
    interval are graded inside it)."""
    groups = range(len(lengths))
    ends = []
    for s in (1.0, 0.0):
        d = [grade(s, 0.0, g) for g in groups]
        if min(d, default=1.0) <= 0.0:
            return s
        ends.append(d)
    todo = deque([(0.0, 1.0, ends[1], ends[0], tuple(groups))])
    while todo:
        a, b, da, db, left = todo.popleft()
        left = tuple(g for g in left if lengths[g] * (b - a) > da[g] + db[g] - 2.0 * keeps[g])
        if not left:
            continue
        m = 0.5 * (a + b)
        dm = list(da)  # (the groups certified on [a, b] are not graded again)
        for g in left:
            # both halves certified at once when the middle is graded at least this
            want = 0.5 * lengths[g] * (b - a) + 2.0 * keeps[g] - min(da[g], db[g])
            dm[g] = grade(m, want, g)
            if dm[g] <= 0.0:
                return m
        todo.append((a, m, da, dm, left))
        todo.append((m, b, dm, db, left))
    return None


def coarse(o: Obstacle, size: float) -> coal.CollisionGeometry:
    """``o``'s shape, an octree's cells merged into cubes of ``size`` (a multiple of its own
    cells, on the same grid from the origin, so each coarse cube holds the cells it merges:
    a superset); a primitive as it is."""
    if o.centres is None or len(o.centres) == 0:
        return o.geometry
    n = size / o.geometry.getResolution()
    if n < 1.0 or abs(n - round(n)) > 1e-6:  # (not a whole number of its cells: as it is)
        return o.geometry
    cells = np.unique(np.floor(o.centres / size).astype(np.int64), axis=0)
    return coal.makeOctree((cells + 0.5) * size, size)


def _distance(p: np.ndarray, o: Obstacle) -> float:
    """From the point ``p`` to ``o``'s bounding box (base frame), m."""
    o.geometry.computeLocalAABB()
    box = o.geometry.aabb_local
    corners = np.array(np.meshgrid(*zip(box.min_, box.max_, strict=True))).reshape(3, -1)
    world = o.placement.rotation @ corners + o.placement.translation[:, None]
    return float(np.linalg.norm(np.clip(p, world.min(axis=1), world.max(axis=1)) - p))


def coarse_to_fine(n: int) -> list[int]:
    """0 … n, the end first, then the middle, the quarters, …: each once."""
    order, seen, stride = [n, 0], {0, n}, 1 << max(0, (n - 1).bit_length())
    while stride >= 1:
        for k in range(stride, n, stride):
            if k not in seen:
                seen.add(k)
                order.append(k)
        stride //= 2
    return order
