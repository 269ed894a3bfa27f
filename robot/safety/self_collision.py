"""The robot against itself: every pair of its parts that are not neighbours on the chain
(link 0 … link 7, and the hand with its fingers and the held fruit as one end), checked
for a configuration and, conservatively, along a straight joint motion.

Pairs: two parts are neighbours when their bodies are next to each other on the chain
(link ``i`` and ``i + 1``, link 7 and the hand); their convex hulls touch at the joint in
every configuration (100 % of 3000 random configurations within the limits, where no
other pair touched in more than 1.4 %), as MoveIt's set-up assistant would find, and a
joint's own limits keep them apart. The hand's body and its fingers' eight boxes are one
convex hull here, of the fingers closed and fully open (it holds the hand at every width).
Every other pair is checked: 28 for the arm and the hand, 7 more for a held fruit.

A configuration is clear when every pair keeps :data:`SELF_MARGIN` (5 mm between hulls that hold
the parts: link 7 comes within 5.6 mm of link 5 at joint 6's upper limit, and 16–23 mm over the
rest of its range, at home otherwise). A joint motion ``q0 → q1``, straight in q (a path is a
polyline of them: the guard gives franky's commanded path so), is certified by conservative
advancement, pair by pair:
the distance between parts ``a`` and ``b`` (``a`` nearer the base) is the same in ``a``'s frame,
where only the joints between them move ``b``; a point of ``b`` at most ``r_i`` from joint
``i``'s origin (:attr:`RobotCollision.levers`) moves at most ``r_i |Δq_i|`` when it turns by
``Δq_i``, so along the motion their distance changes by at most
``B = Σ_{a < i ≤ b} r_i |q1_i - q0_i|`` per unit of the motion. From a sample at distance
``d ≥ SELF_MARGIN``, the pair keeps ``SELF_MARGIN / 2`` for ``(d - SELF_MARGIN / 2) / B`` of
the motion, where it is looked at again; along a polyline each pair carries what is left of
that allowance from piece to piece. Every pair thus keeps ``SELF_MARGIN / 2`` (2.5 mm) all
along, and the hulls are supersets of the parts.
"""

from __future__ import annotations

import itertools

import coal
import numpy as np
import pinocchio as pin

from robot.safety.robot_geometry import FINGER_OPENING, N_ARM, Collision, RobotCollision

SELF_MARGIN = 0.005  # m between two of the robot's parts at a checked configuration
END = N_ARM + 1  # the hand, its fingers and the held fruit: one body past link 7
# A pair whose parts may come less than this much nearer before it must be looked at again is
# looked at with the sample taken now: a check's guarantee runs from where it is made, so an
# early one is as sound, and the pairs then share samples (the placements cost as much as the
# queries: about 3× fewer samples).
AHEAD = 0.1  # m


def body(part: str) -> int:
    """The part's place on the chain: link ``i`` is ``i``; the hand, a finger, the held
    fruit are :data:`END`."""
    if part.startswith("fr3_link") and part[8:].isdigit():
        return int(part[8:])
    return END


class SelfCollision:
    """The robot's own parts against each other (see the module docstring)."""

    def __init__(self, robot: RobotCollision, margin: float = SELF_MARGIN):
        self.robot, self.margin = robot, margin
        # the links as they are, the hand and its fingers as one hull, the held fruit
        self.geometry, self.parts, levers = pin.GeometryModel(), [], []
        bodies = [body(p) for p in robot.parts]
        for g, go in enumerate(robot.geom.geometryObjects):
            if bodies[g] < END or g == robot.fruit_id:
                self.geometry.addGeometryObject(go.copy())
                self.parts.append(robot.parts[g])
                levers.append(robot.levers[g])
        hand = [g for g, b in enumerate(bodies) if b == END and g != robot.fruit_id]
        self.geometry.addGeometryObject(_hand_hull(robot, hand))
        self.parts.append("fr3_hand")
        levers.append(robot.levers[hand].max(axis=0))  # (a hull's points are no farther)
        self.fruit_id = self.parts.index("held fruit")
        bodies = [body(p) for p in self.parts]
        self.pairs: list[tuple[int, int]] = []
        for a, b in itertools.combinations(range(self.geometry.ngeoms), 2):
            if bodies[a] > bodies[b]:
                a, b = b, a
            if bodies[b] - bodies[a] > 1:
                self.geometry.addCollisionPair(pin.CollisionPair(a, b))
                self.pairs.append((a, b))
        self._data = robot.model.createData()
        self._fruit_radius: float | None = None
        self._hold(None)
        # per pair: its moving part's lever arm r_i about each joint between the two (else 0)
        self._levers = np.zeros((len(self.pairs), N_ARM))
        for p, (a, b) in enumerate(self.pairs):
            moving = range(bodies[a] + 1, min(bodies[b], N_ARM) + 1)  # joints a+1 … b
            for i in moving:
                self._levers[p, i - 1] = levers[b][i - 1]
        self._without_fruit = np.array([self.fruit_id not in pair for pair in self.pairs])

    def _hold(self, radius: float | None) -> None:
        """The held fruit, ``radius`` m (None: none held, its pairs left out)."""
        if radius is not None:
            self.geometry.geometryObjects[self.fruit_id].geometry = coal.Sphere(radius)
        self._fruit_radius = radius
        self._geom_data = pin.GeometryData(self.geometry)
        for r in self._geom_data.collisionRequests:
            r.security_margin = self.margin

    def _place(self, q: np.ndarray) -> None:
        full = self.robot.full_q(q, 0.0)  # (the hand's hull holds the fingers at any width)
        pin.updateGeometryPlacements(
            self.robot.model, self._data, self.geometry, self._geom_data, full
        )

    def _active(self, carrying: float | None) -> np.ndarray:
        """Which pairs count (a mask): those of the held fruit only while it is held."""
        if carrying != self._fruit_radius:
            self._hold(carrying)
        return np.ones(len(self.pairs), dtype=bool) if carrying is not None else self._without_fruit

    def collision(self, q: np.ndarray, *, carrying: float | None = None) -> Collision | None:
        """The first pair of parts within the margin at ``q`` (7,), or None (the hand at any
        width); ``carrying``: the held fruit's radius (m), its pairs then count too."""
        active = self._active(carrying)
        self._place(np.asarray(q, dtype=np.float64))
        for p in np.flatnonzero(active):
            if pin.computeCollision(self.geometry, self._geom_data, int(p)):
                return self._named(int(p))
        return None

    def segment_collision(
        self, q0: np.ndarray, q1: np.ndarray, *, carrying: float | None = None
    ) -> tuple[float, Collision] | None:
        """Where (the fraction of the motion) two parts first come within the margin along
        the joint motion ``q0 → q1``, or None: then every pair keeps half the margin all along
        (the bound of the module docstring)."""
        found = self.path_collision(np.stack([q0, q1]), carrying=carrying)
        return None if found is None else (found[1], found[2])

    def path_collision(
        self, path: np.ndarray, *, carrying: float | None = None
    ) -> tuple[int, float, Collision] | None:
        """Where (the piece, the fraction of it) two parts first come within the margin along
        the joint path through ``path`` (K, 7), straight in q between its points, or None: then
        every pair keeps half the margin all along. Each pair carries, from piece to piece, how
        much nearer its parts may still come before it is looked at again (the module's bound,
        its B summed over the pieces it runs through)."""
        path = np.asarray(path, dtype=np.float64)
        speed = np.abs(np.diff(path, axis=0)) @ self._levers.T  # (K - 1, pairs): B per piece
        keep = 0.5 * self.margin
        budget = np.where(self._active(carrying), 0.0, np.inf)  # m each pair may still close
        for k in range(len(path) - 1):
            s = 0.0
            while True:
                with np.errstate(divide="ignore", invalid="ignore"):
                    runs_out = np.where(speed[k] > 0.0, budget / speed[k], np.inf)
                at = s + max(float(runs_out.min()), 0.0)
                if at > 1.0:  # every pair clear through this piece: on into the next
                    budget = budget - (1.0 - s) * speed[k]
                    break
                budget = budget - (at - s) * speed[k]
                s = at
                self._place(path[k] + s * (path[k + 1] - path[k]))
                due = np.flatnonzero(budget <= AHEAD)
                for p in due:
                    d = pin.computeDistance(self.geometry, self._geom_data, int(p)).min_distance
                    if d < self.margin:
                        return k, s, self._named(int(p))
                    budget[p] = d - keep
        return None

    def _named(self, p: int) -> Collision:
        a, b = self.pairs[p]
        own = f"robot's own {self.parts[a].removeprefix('fr3_')}"
        return Collision(self.parts[b], own, "self", self.margin)


def _hand_hull(robot: RobotCollision, parts: list[int]) -> pin.GeometryObject:
    """One convex hull of the hand's ``parts`` (its body and its fingers' boxes) with the
    fingers closed and fully open, in joint 7's frame: it holds the hand at every width (a
    finger between the two is a convex combination of them)."""
    model, geom = robot.model, robot.geom
    data, gdata = model.createData(), pin.GeometryData(geom)
    points = coal.StdVec_Vec3s()
    for opening in (0.0, FINGER_OPENING):
        pin.updateGeometryPlacements(
            model, data, geom, gdata, robot.full_q(np.zeros(N_ARM), opening)
        )
        joint7 = data.oMi[N_ARM].inverse()
        for g in parts:
            shape = geom.geometryObjects[g].geometry
            if isinstance(shape, coal.Box):
                local = np.array(list(itertools.product(*[(-h, h) for h in shape.halfSide])))
            else:
                local = np.asarray(shape.points())
            for x in local:
                points.append((joint7 * gdata.oMg[g]).act(x))
    hull = coal.Convex.convexHull(points, False, "Qt")
    return pin.GeometryObject("fr3_hand_hull", N_ARM, pin.SE3.Identity(), hull)
