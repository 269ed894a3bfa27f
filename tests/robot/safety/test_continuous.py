"""The continuous check of a joint motion: graded configurations agree with the exact check at
the margin, a certified motion keeps half the margin everywhere, the coarse cells are a
superset of the fine ones, and far from everything a motion is certified in a few samples."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin

from robot.kinematics import Q_HOME, Q_PARK
from robot.safety import limits
from robot.safety.collision import MARGIN, CollisionChecker
from robot.safety.continuous import LEVELS, certify, coarse
from robot.safety.keepout import Cylinder
from robot.safety.self_collision import SELF_MARGIN
from robot.safety.world_model import WorldModel

TRUNK = Cylinder("tree trunk", 0.55, 0.0, 0.05, 0.0, 0.5)


def ball(centre, radius: float) -> np.ndarray:
    d = np.arange(-radius, radius + 1e-9, 0.01)
    grid = np.stack(np.meshgrid(d, d, d), axis=-1).reshape(-1, 3)
    return np.asarray(centre) + grid[np.linalg.norm(grid, axis=1) <= radius]


def branch_world(kin) -> WorldModel:
    """A 5 cm ball of bark where the elbow is half-way from home to park, and the trunk."""
    elbow = kin.link_poses(Q_HOME + 0.5 * (Q_PARK - Q_HOME))["link4"][:3, 3]
    return WorldModel(rigid=ball(elbow + [0.0, 0.0, 0.12], 0.05), zones=[TRUNK])


def segments(n: int, seed: int, spread: float = 0.6) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        a = np.clip(Q_HOME + rng.normal(0, spread, 7), limits.Q_MIN, limits.Q_MAX)
        out.append((a, np.clip(a + rng.normal(0, 0.5, 7), limits.Q_MIN, limits.Q_MAX)))
    return out


def test_a_graded_configuration_is_free_exactly_where_the_exact_check_says(robot, kin):
    world = branch_world(kin)
    graded = CollisionChecker(world, robot)
    exact = CollisionChecker(world, robot, continuous=False)
    qs = [a for a, _ in segments(300, 1)]
    got = [graded.config_free(q) for q in qs]
    assert got == [exact.config_free(q) for q in qs]
    assert 0 < sum(got) < len(qs)  # (both kinds were asked)
    for q in qs[:60]:  # a grade above the margin is a clearance the exact check confirms
        d = graded.grade(q, LEVELS[-1])
        assert d == 0.0 or CollisionChecker(world, robot, margin=d).config_free(q)


def test_a_certified_motion_keeps_half_the_margin_all_along(robot, kin):
    world = branch_world(kin)
    checker = CollisionChecker(world, robot)
    dense = CollisionChecker(
        world, robot, margin=MARGIN / 2, self_margin=SELF_MARGIN / 2, continuous=False
    )
    free = blocked = own = 0
    for a, b in segments(120, 2):
        if checker.segment_free(a, b):
            free += 1
            assert all(dense.config_free(a + s * (b - a)) for s in np.linspace(0, 1, 300))
        else:
            blocked += 1
            at, what = checker.segment_collision(a, b)
            assert not checker.config_free(a + at * (b - a))
            assert what.kind in ("rigid", "zone", "self")
            own += what.kind == "self"
    assert free > 10 and blocked > 10 and own >= 1  # (the robot against itself asked too)


def test_a_thin_twig_between_far_apart_samples_is_found(robot, kin):
    q0, q1 = Q_HOME, Q_PARK
    wrist = kin.fk(q0 + 0.37 * (q1 - q0), "flange")[:3, 3]
    twig = CollisionChecker(WorldModel(rigid=np.array([wrist, wrist + [0, 0, 0.01]])), robot)
    assert twig.config_free(q0) and twig.config_free(q1)
    found = twig.segment_collision(q0, q1)
    assert found is not None and found[1].name == "branches"


def test_far_from_everything_a_motion_is_certified_in_a_few_samples(robot):
    post = [Cylinder("post", -0.1, -0.9, 0.05, 0.0, 1.0)]  # behind the base, out of reach
    checker = CollisionChecker(WorldModel(zones=post), robot)
    fixed = CollisionChecker(WorldModel(zones=post), robot, continuous=False)
    q0, q1 = Q_HOME, Q_HOME + [0.8, 0.2, 0.0, -0.3, 0.0, 0.3, 0.5]
    assert checker.segment_free(q0, q1) and fixed.segment_free(q0, q1)
    assert checker.checks <= fixed.samples(q0, q1) / 5  # (the fixed one checks ~140)


def test_the_certificate_splits_no_finer_than_the_fixed_step():
    """Every configuration graded just the margin: intervals stop at L·Δ ≤ margin."""
    asked = []

    def grade(s: float, want: float, group: int) -> float:
        asked.append(s)
        return MARGIN

    assert certify(grade, [1.0], [MARGIN / 2]) is None
    steps = np.diff(sorted(asked))
    assert steps.min() >= MARGIN / 2 - 1e-12 and len(asked) <= 2 / MARGIN + 2


def test_coarse_cells_hold_the_fine_ones(robot):
    rng = np.random.default_rng(5)
    fine = WorldModel(rigid=ball([0.5, 0.1, 0.4], 0.04) + rng.normal(0, 0.002, 3)).objects[0]
    probe = coal.Sphere(0.001)
    for size in (0.02, 0.04, 0.16):
        big = coarse(fine, size)
        for c in fine.centres + rng.uniform(-0.005, 0.005, (len(fine.centres), 3)):
            at = coal.Transform3s(np.eye(3), c)
            req, res = coal.CollisionRequest(), coal.CollisionResult()
            assert coal.collide(big, coal.Transform3s(), probe, at, req, res), (size, c)
    assert coarse(fine, 0.015) is fine.geometry  # (not a whole number of cells: as it is)


def test_a_new_world_or_hand_forgets_what_was_certified(robot, kin):
    checker = CollisionChecker(WorldModel(), robot)
    q0, q1 = Q_PARK, Q_HOME
    assert checker.segment_free(q0, q1)
    elbow = kin.link_poses(q0 + 0.5 * (q1 - q0))["link4"][:3, 3]
    checker.set_world(WorldModel(rigid=ball(elbow, 0.03)))
    assert not checker.segment_free(q0, q1)
    checker.set_world(WorldModel())
    assert checker.segment_free(q0, q1)
    tcp = kin.fk(q1)[:3, 3]
    checker.set_world(WorldModel(rigid=ball(tcp + kin.fk(q1)[:3, 2] * 0.06, 0.01)))
    free_empty = checker.config_free(q1)
    checker.hold(0.04, opening=0.07)  # the held fruit reaches the bark ahead of the TCP
    assert free_empty and not checker.config_free(q1)


def test_each_parts_own_lever_arms_bound_how_far_it_moves(robot):
    """|Δp| ≤ Σ r_{i,g} |Δq_i| for every corner of every geometry g (the groups' proof)."""
    model, data = robot.model, robot.model.createData()
    gdata = [pin.GeometryData(robot.geom) for _ in range(2)]

    def corners(q: np.ndarray, gd: pin.GeometryData) -> list[np.ndarray]:
        pin.updateGeometryPlacements(model, data, robot.geom, gd, robot.full_q(q, 0.08))
        out = []
        for i, go in enumerate(robot.geom.geometryObjects):
            box = go.geometry.aabb_local
            c = np.array(np.meshgrid(*zip(box.min_, box.max_, strict=True))).reshape(3, -1)
            out.append((gd.oMg[i].rotation @ c).T + gd.oMg[i].translation)
        return out

    rng = np.random.default_rng(9)
    worst = np.zeros(robot.geom.ngeoms)
    for _ in range(150):
        q0 = rng.uniform(limits.Q_MIN, limits.Q_MAX)
        q1 = np.clip(q0 + rng.normal(0, 0.3, 7), limits.Q_MIN, limits.Q_MAX)
        bound = robot.levers @ np.abs(q1 - q0)
        for g, (a, b) in enumerate(zip(corners(q0, gdata[0]), corners(q1, gdata[1]), strict=True)):
            moved = np.linalg.norm(b - a, axis=1).max()
            assert moved <= bound[g] + 1e-9
            worst[g] = max(worst[g], moved / max(bound[g], 1e-12))
    assert robot.levers[0].sum() == 0.0  # link0 never moves
    assert worst[1:].min() > 0.2  # (not vacuous for any moving part)
    np.testing.assert_allclose(robot.lever, robot.levers.max(axis=0))
