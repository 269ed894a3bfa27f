"""The robot against itself (``robot/safety/self_collision.py``): the pairs it checks, a
folded arm found and named, a certified motion that keeps half the margin all along, and the
guard and the whole-robot checker refusing a motion into the robot's own links."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robot.kinematics import Q_HOME
from robot.safety.collision import CollisionChecker
from robot.safety.guarded import path_collision
from robot.safety.robot_geometry import FINGER_OPENING
from robot.safety.self_collision import END, SELF_MARGIN, SelfCollision, body
from robot.safety.world_model import WorldModel

FRUIT = 0.035  # m, a held orange's radius


@pytest.fixture(scope="module")
def own(robot) -> SelfCollision:
    return SelfCollision(robot)


def folded(j4: float) -> np.ndarray:
    """Home with the elbow (joint 4) folded to ``j4``: from about -2.9 rad the hand comes back
    onto link 1 and a held fruit onto link 0."""
    q = Q_HOME.copy()
    q[3] = j4
    return q


def limits(robot) -> tuple[np.ndarray, np.ndarray]:
    m = robot.model
    return m.lowerPositionLimit[:7].copy(), m.upperPositionLimit[:7].copy()


def test_every_pair_but_neighbours_on_the_chain_is_checked(own):
    bodies = [body(p) for p in own.parts]
    assert bodies == [0, 1, 2, 3, 4, 5, 6, 7, END, END]  # links, held fruit, the hand's hull
    assert own.parts[own.fruit_id] == "held fruit"
    checked = {frozenset(p) for p in own.pairs}
    n = len(bodies)
    for a in range(n):
        for b in range(a + 1, n):
            assert (frozenset((a, b)) in checked) == (abs(bodies[a] - bodies[b]) > 1)
    assert len(own.pairs) == 35 and int((~own._without_fruit).sum()) == 7


def test_the_hands_hull_holds_the_hand_at_every_width(robot, own):
    """Every corner of each finger box and every point of the hand's body, at five widths,
    lies inside the one hull the check uses for them."""
    import coal

    hull = own.geometry.geometryObjects[own.parts.index("fr3_hand")].geometry
    data, gdata = robot.model.createData(), pin.GeometryData(robot.geom)
    probe = coal.Sphere(1e-4)
    for opening in np.linspace(0.0, FINGER_OPENING, 5):
        full = robot.full_q(np.zeros(7), opening)
        pin.updateGeometryPlacements(robot.model, data, robot.geom, gdata, full)
        joint7 = data.oMi[7].inverse()
        for g, part in enumerate(robot.parts):
            if body(part) != END or g == robot.fruit_id:
                continue
            shape = robot.geom.geometryObjects[g].geometry
            if isinstance(shape, coal.Box):
                h = shape.halfSide
                local = [
                    np.array([x, y, z])
                    for x in (-h[0], h[0])
                    for y in (-h[1], h[1])
                    for z in (-h[2], h[2])
                ]
            else:
                local = list(np.asarray(shape.points()))
            for x in local:
                p = (joint7 * gdata.oMg[g]).act(x)
                req, res = coal.DistanceRequest(), coal.DistanceResult()
                d = coal.distance(
                    hull, coal.Transform3s(), probe, coal.Transform3s(np.eye(3), p), req, res
                )
                assert d < 1e-4 + 1e-9, (part, opening, d)  # (inside or on the hull: touching)


def test_home_is_clear_and_a_folded_arm_is_found_and_named(own):
    assert own.collision(Q_HOME) is None
    assert own.collision(Q_HOME, carrying=FRUIT) is None
    assert own.collision(folded(-2.75), carrying=FRUIT) is None
    hit = own.collision(folded(-3.05))
    assert hit is not None and hit.kind == "self" and "link1" in hit.name
    assert str(hit).endswith("would touch the robot's own link1")
    # the held fruit counts once held, at its own radius
    assert own.collision(folded(-2.89)) is None
    held = own.collision(folded(-2.89), carrying=FRUIT)
    assert held is not None and held.part == "held fruit" and "link" in held.name


def test_a_motion_into_a_folded_arm_is_found_before_the_end(own):
    found = own.segment_collision(Q_HOME, folded(-3.05))
    assert found is not None
    at, what = found
    assert 0.0 < at < 1.0 and what.kind == "self"
    assert own.collision(Q_HOME + at * (folded(-3.05) - Q_HOME))
    assert own.segment_collision(Q_HOME, folded(-2.7)) is None


def test_a_certified_motion_keeps_half_the_margin_all_along(robot, own):
    lo, hi = limits(robot)
    rng = np.random.default_rng(7)
    dense = SelfCollision(robot, margin=SELF_MARGIN / 2)
    clear = refused = 0
    for _ in range(60):
        a = rng.uniform(lo, hi)
        b = np.clip(a + rng.normal(0.0, 0.8, 7), lo, hi)
        found = own.segment_collision(a, b, carrying=FRUIT)
        if found is None:
            clear += 1
            for s in np.linspace(0.0, 1.0, 200):
                q = a + s * (b - a)
                assert dense.collision(q, carrying=FRUIT) is None
        else:
            refused += 1
            q = a + found[0] * (b - a)
            assert own.collision(q, carrying=FRUIT) is not None
    assert clear > 10 and refused > 3  # (both kinds of motion were asked)


def test_the_distance_it_advances_by_is_a_true_bound(robot, own):
    """Between two parts, the distance changes no faster than the bound the advancement
    uses: measured at 100 points of random motions."""
    lo, hi = limits(robot)
    rng = np.random.default_rng(3)
    full = lambda q: robot.full_q(q, FINGER_OPENING)  # noqa: E731
    data, gdata = robot.model.createData(), pin.GeometryData(own.geometry)
    for _ in range(10):
        a, b = rng.uniform(lo, hi), rng.uniform(lo, hi)
        speed = own._levers @ np.abs(b - a)
        s = np.linspace(0.0, 1.0, 101)
        d = np.empty((len(s), len(own.pairs)))
        for k, t in enumerate(s):
            pin.updateGeometryPlacements(
                robot.model, data, own.geometry, gdata, full(a + t * (b - a))
            )
            d[k] = [
                pin.computeDistance(own.geometry, gdata, p).min_distance
                for p in range(len(own.pairs))
            ]
        rate = np.abs(np.diff(d, axis=0)) / np.diff(s)[:, None]
        both = (d[1:] > 0.0) & (d[:-1] > 0.0)  # (coal's distance in a contact is no distance)
        assert np.all((rate <= speed + 1e-6) | ~both)


def test_the_whole_robot_check_and_the_guard_refuse_a_motion_into_itself(robot):
    checker = CollisionChecker(WorldModel(), robot)  # nothing around: only itself
    assert checker.config_free(Q_HOME) and not checker.config_free(folded(-3.05))
    assert checker.collision(folded(-3.05)).kind == "self"
    assert checker.segment_free(Q_HOME, folded(-2.7))
    why = path_collision(checker, [Q_HOME, folded(-3.05)])
    assert why is not None and "robot's own link1" in why
    checker.hold(FRUIT, opening=0.07)  # carrying: the fruit counts, at its radius
    assert not checker.segment_free(Q_HOME, folded(-2.89))
    sampled = CollisionChecker(WorldModel(), robot, continuous=False)
    assert sampled.segment_collision(Q_HOME, folded(-3.05))[1].kind == "self"
