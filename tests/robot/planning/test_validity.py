"""The sphere checker over the keep-out zones and obstacle spheres, and the planner with it on
the default cell: home → a pre-grasp per fruit with a branch across the straight joint move."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from app.harvest.layout import CellLayout
from app.harvest.planning import plan_pick
from robot.kinematics import Q_HOME, FR3Kinematics
from robot.planning.joint_planner import JointPlanner, StateValidity
from robot.planning.validity import SphereValidity, bisection_order, sample_count
from robot.safety import limits
from robot.safety.keepout import JOINT_PATH_SAMPLES, Cylinder, KeepOut, KeepOutError
from robot.sim.scenario import load_scenario
from robot.sim.world import generate_world


@pytest.fixture(scope="module")
def kin():
    return FR3Kinematics()


def test_batched_fk_is_pinocchio_s(kin):
    v = SphereValidity(kin)
    qs = np.random.default_rng(1).uniform(limits.Q_MIN, limits.Q_MAX, (40, 7))
    T = v._fk(qs)
    for q, T5, Ttcp in zip(qs, T["link5"], T["tcp"], strict=True):
        np.testing.assert_allclose(T5, kin.link_poses(q)["link5"], atol=1e-12)
        np.testing.assert_allclose(Ttcp, kin.fk(q), atol=1e-12)


def test_samples_cover_the_keepout_check_s_and_come_coarse_to_fine():
    for n in (24, 48, 72):
        order = bisection_order(n)
        assert sorted(order) == list(range(1, n + 1)) and order[0] == n and order[1] == n // 2
    q0 = np.zeros(7)
    assert sample_count(q0, q0 + 0.1, 0.04) == JOINT_PATH_SAMPLES
    n = sample_count(q0, np.r_[2.0, np.zeros(6)], 0.04)
    assert n % JOINT_PATH_SAMPLES == 0 and 2.0 / n <= 0.04


def test_a_segment_free_here_passes_the_guarded_arm_s_keepout_check(kin):
    """The spheres include keep-out's and the samples its fractions: whatever this checker
    lets the planner keep, GuardedArm.move_joint_path's check accepts."""
    keepout = KeepOut([Cylinder("trunk", 0.55, 0.0, 0.06, 0.0, 1.1)], kin)
    v = SphereValidity(kin, keepout)
    rng = np.random.default_rng(3)
    free = refused = 0
    for _ in range(150):
        q0 = Q_HOME + rng.uniform(-0.8, 0.8, 7)
        q1 = Q_HOME + rng.uniform(-0.8, 0.8, 7)
        q0, q1 = np.clip(q0, limits.Q_MIN, limits.Q_MAX), np.clip(q1, limits.Q_MIN, limits.Q_MAX)
        if v.segment_free(q0, q1):
            free += 1
            keepout.check_joint_path(q0, q1)  # raises if the two disagree
        else:
            refused += 1
    assert free > 10 and refused > 10  # both kinds were seen


def test_an_obstacle_sphere_is_seen(kin):
    tcp = kin.fk(Q_HOME)[:3, 3]
    assert not SphereValidity(kin, obstacles=tcp[None], obstacle_radius=0.01).config_free(Q_HOME)
    far = tcp + [0.0, 0.0, 0.4]
    assert SphereValidity(kin, obstacles=far[None], obstacle_radius=0.01).config_free(Q_HOME)


def _cell_problems(kin):
    """Per fruit of the default cell: (validity with a branch on the straight move, goal)."""
    scenario = load_scenario("default")
    keepout = KeepOut(CellLayout.from_scenario(scenario).keep_out, kin)
    out = []
    for fruit in generate_world(scenario).fruits:
        goal = plan_pick(kin, keepout, limits.Workspace(), fruit.centre, Q_HOME).q_pregrasp
        clear = SphereValidity(kin, keepout)
        for c in clear.spheres(Q_HOME + 0.5 * (goal - Q_HOME)):
            v = SphereValidity(kin, keepout, c[None], 0.04)
            if v.config_free(Q_HOME) and v.config_free(goal):
                out.append((keepout, v, goal, c))
                break
    return out


def test_every_segment_planned_on_the_cell_is_free_and_within_the_limits(kin):
    problems = _cell_problems(kin)
    assert len(problems) >= 5
    for keepout, v, goal, branch in problems:
        assert isinstance(v, StateValidity)
        assert not v.segment_free(Q_HOME, goal), "the branch must block the straight move"
        path = JointPlanner(v).plan(Q_HOME, goal).waypoints
        np.testing.assert_allclose(path[[0, -1]], [Q_HOME, goal])
        # 10 times finer, and no margin: no sphere of the arm touches anything at all
        touching = KeepOut(keepout.zones, kin, margin=0.0)
        fine = SphereValidity(kin, touching, branch[None], 0.04, margin=0.0, max_step_rad=0.004)
        for a, b in itertools.pairwise(path):
            assert np.all((b >= limits.Q_MIN) & (b <= limits.Q_MAX))
            assert fine.segment_free(a, b), "a segment the planner returned collides"
            try:
                keepout.check_joint_path(a, b)
            except KeepOutError as e:
                pytest.fail(f"the guarded arm would refuse the path: {e}")
