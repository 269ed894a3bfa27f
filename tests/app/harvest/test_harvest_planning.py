"""Grasp planning for the harvest loop (pure: kinematics only)."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from app.harvest.planning import PULLS_UP, PlanError, _clearest, plan_pick, straight_in
from localisation.obstacles import Obstacles
from robot.kinematics import Q_PARK, FR3Kinematics
from robot.planning.grasp import plan_grasp
from robot.safety.clearance import hand_hits, shared_robot, sweep
from robot.safety.collision import CollisionChecker
from robot.safety.keepout import Cylinder, KeepOut
from robot.safety.limits import Workspace
from robot.safety.motion_checks import check_linear_path
from robot.safety.world_model import WorldModel


@pytest.fixture(scope="module")
def kin():
    return FR3Kinematics()


def test_plan_has_continuous_straight_paths(kin):
    ko, ws = KeepOut([], kin), Workspace()
    for G in ([0.55, -0.18, 0.60], [0.50, 0.23, 0.42], [0.52, 0.05, 0.37]):
        plan = plan_pick(kin, ko, ws, np.array(G), Q_PARK)
        check_linear_path(kin, ws, plan.q_pregrasp, plan.T_grasp)  # raises if not
        assert np.linalg.norm(kin.fk(plan.q_pregrasp)[:3, 3] - plan.T_pregrasp[:3, 3]) < 1e-3
        assert plan.axis[2] <= 0  # horizontal, or tilted down for a low fruit


def test_plan_refused_next_to_the_trunk(kin):
    ko = KeepOut([Cylinder("tree trunk", 0.62, 0.0, 0.06, 0.0, 1.1)], kin)
    with pytest.raises(PlanError, match="tree trunk") as e:
        plan_pick(kin, ko, Workspace(), np.array([0.55, 0.0, 0.55]), Q_PARK)
    assert not e.value.unreachable  # a refusal, not out of reach


def test_straight_in_only_from_the_approach_line(kin):
    plan = plan_pick(kin, KeepOut([], kin), Workspace(), np.array([0.55, 0.0, 0.55]), Q_PARK)
    T = kin.fk(plan.q_pregrasp)
    assert straight_in(kin, Workspace(), plan, plan.q_pregrasp, T)
    T_off = T.copy()
    T_off[:3, 3] += [0.0, 0.05, 0.0]
    assert not straight_in(kin, Workspace(), plan, plan.q_pregrasp, T_off)
    turned = dataclasses.replace(plan, T_grasp=plan_grasp(plan.G, roll_deg=45.0).T_grasp)
    assert not straight_in(kin, Workspace(), turned, plan.q_pregrasp, T)  # fingers the other way


def test_a_blocked_approach_is_not_tried_again(kin):
    G = np.array([0.55, -0.1, 0.5])
    first = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK)
    second = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK, avoid=[first.axis])
    assert np.degrees(np.arccos(np.clip(first.axis @ second.axis, -1, 1))) > 12.0
    assert np.allclose(second.T_grasp[:3, 3], G)  # still a grasp at G
    with pytest.raises(PlanError, match="blocked"):
        every = [
            plan_grasp(G, pitch_deg=p, yaw_deg=y).axis for p in (0, 20, 35) for y in (0, 25, -25)
        ]
        plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK, avoid=every)


def test_a_turned_approach_turns_about_the_vertical():
    G = np.array([0.5, 0.0, 0.5])
    plan = plan_grasp(G, yaw_deg=25.0)
    assert np.allclose(plan.axis, [np.cos(np.radians(25)), np.sin(np.radians(25)), 0.0])
    assert np.allclose(plan.T_pregrasp[:3, 3], G - 0.15 * plan.axis)


def test_the_line_of_sight_view_looks_along_the_fixed_cameras_ray(kin):
    from localisation import geometry as g
    from localisation.types import Intrinsics
    from robot.cameras.noise import D415Noise
    from robot.planning.viewpoints import VIEW_DISTANCE, line_of_sight_viewpoint
    from robot.sim.scenario import load_scenario
    from robot.sim.world import nominal_extrinsics

    K615 = Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)  # the D415's colour (and depth)

    T_base_fix, T_flange_eih = nominal_extrinsics(load_scenario("default"))
    eye, target = T_base_fix[:3, 3], np.array([0.55, 0.10, 0.70])
    vp = line_of_sight_viewpoint(kin, target, T_flange_eih, eye, Q_PARK)
    ray = (target - eye) / np.linalg.norm(target - eye)
    cam = vp.T_base_cam[:3, 3]
    assert np.linalg.norm(cam - (target - VIEW_DISTANCE * ray)) < 1e-6  # on the ray, short of it
    # and far enough for depth: the fruit's front beyond the camera's minimum range
    assert D415Noise().min_z_for(K615) + 0.05 < VIEW_DISTANCE - 0.035
    assert vp.T_base_cam[:3, 2] @ ray > np.cos(np.radians(0.1))  # looking along it
    # what the arm reaches is that camera pose, through the hand-eye transform
    T_cam = kin.fk(vp.q) @ g.invert(kin.T_flange_tcp) @ T_flange_eih
    assert np.linalg.norm(T_cam[:3, 3] - cam) < 1e-3


def test_views_are_tried_on_axis_then_along_the_fixed_cameras_ray_then_from_the_side(kin):
    from app.harvest.planning import observation_views
    from robot.planning.viewpoints import approach_viewpoint
    from robot.sim.scenario import load_scenario
    from robot.sim.world import nominal_extrinsics

    T_base_fix, T_flange_eih = nominal_extrinsics(load_scenario("default"))
    target = np.array([0.55, 0.10, 0.70])
    views = observation_views(kin, target, T_flange_eih, T_base_fix[:3, 3])
    first = views[0](Q_PARK)
    assert first.approach is not None  # on one of the grasp's ways in
    on_axis = approach_viewpoint(kin, target, T_flange_eih, Q_PARK, approaches=[first.approach])
    assert np.allclose(first.q, on_axis.q)
    poses = [v(Q_PARK).T_base_cam for v in views]
    assert len(poses) == 3 and all(
        np.linalg.norm(poses[i][:3, 3] - poses[i + 1][:3, 3]) > 0.05 for i in range(2)
    )
    side = observation_views(kin, target, T_flange_eih, T_base_fix[:3, 3], side_view=True)
    assert len(side) == 2 and np.allclose(side[0](Q_PARK).T_base_cam, poses[1])


def rigid(points) -> Obstacles:
    return Obstacles(points, np.empty((0, 3)))


def hand_only(points, T0, T1) -> int:
    """What the hand alone touches of ``points`` (rigid) on the straight path ``T0`` → ``T1``."""
    checker = CollisionChecker(WorldModel(rigid=points), shared_robot())
    return hand_hits(checker, sweep(T0, T1))["rigid"]


def joint_move_free(points, q0, q1) -> bool:
    """The whole robot keeps clear of ``points`` on the joint motion ``q0`` → ``q1``."""
    return CollisionChecker(WorldModel(rigid=points), shared_robot()).segment_free(q0, q1)


def _rod(a, b, n=80) -> np.ndarray:
    return np.asarray(a, float) + np.linspace(0, 1, n)[:, None] * np.subtract(b, a)


def _across_the_way_in(plan) -> np.ndarray:
    """A branch 6 cm long across ``plan``'s way in, 8 cm before the fruit (a longer one, the
    whole arm finds no way past: link 6 and 7 reach past the hand's own width)."""
    before = plan.G - 0.08 * plan.axis
    side = np.cross([0.0, 0.0, 1.0], plan.axis)
    return _rod(before - 0.03 * side, before + 0.03 * side)


def test_a_branch_across_the_way_in_turns_the_approach(kin):
    G = np.array([0.55, 0.0, 0.5])
    free = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK)
    branch = _across_the_way_in(free)
    plan = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK, obstacles=rigid(branch))
    assert plan.clearance_hits == 0
    assert free.axis @ plan.axis < np.cos(np.radians(10))  # another way in
    assert hand_only(branch, free.T_pregrasp, free.T_grasp) > 0
    assert hand_only(branch, plan.T_pregrasp, plan.T_grasp) == 0


def test_a_branch_over_the_front_of_the_fruit_keeps_the_pull_from_rising_into_it(kin):
    G = np.array([0.55, 0.0, 0.5])
    free = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK)
    assert free.T_detach[2, 3] > G[2] + 0.05  # rising, by preference
    above = G - 0.15 * free.axis + [0.0, 0.0, 0.075]
    side = np.cross([0.0, 0.0, 1.0], free.axis)
    branch = _rod(above - 0.1 * side, above + 0.1 * side)
    at_view = free.q_pregrasp  # (from the park, the arm's joint motion would sweep the branch)
    plan = plan_pick(kin, KeepOut([], kin), Workspace(), G, at_view, obstacles=rigid(branch))
    assert plan.clearance_hits == 0
    assert plan.T_detach[2, 3] <= G[2] + 1e-9  # level or falling (on whichever axis is feasible)


def test_where_the_way_in_touches_the_pull_touching_least_is_still_chosen():
    # the way in brushes something whatever the pull; the rising pull drags the held fruit
    # along its own branch, the level one is clear (seen in the trial: the guard refused the
    # rising one, which the planner had taken without looking at the others)
    G = np.array([0.55, 0.0, 0.5])
    plans = [plan_grasp(G, pull_up=u) for u in PULLS_UP]

    class Hand:
        def __init__(self, hits):
            self.hits = hits

    def pulled(poses):
        rigid = 5 if poses[-1][2, 3] > G[2] + 0.05 else 0  # rising: along the branch
        return {"rigid": rigid, "zone": 0, "fruit": 0}

    checks = SimpleNamespace(
        empty_hand=Hand(lambda poses: {"rigid": 2, "zone": 0, "fruit": 0}),
        holding_hand=Hand(pulled),
    )
    chosen = _clearest(plans, checks)
    assert chosen.T_detach[2, 3] == pytest.approx(G[2])  # the level pull
    assert chosen.clearance_hits == 2  # the way in's, and nothing of the pull's


def test_a_branch_beside_the_fruit_at_the_fingers_height_is_passed_with_the_hand_turned(
    kin, monkeypatch
):
    # one way in only (and its turned hands): branches along both sides of the fruit at its
    # height, where fingers closing horizontally go, are clear of fingers closing on a slant
    import app.harvest.planning as planning

    monkeypatch.setattr(planning, "_approaches", lambda more=False, first=None: [(0.0, 0.0)])
    G = np.array([0.55, 0.0, 0.5])
    free = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK)
    side = np.cross([0.0, 0.0, 1.0], free.axis)
    rods = np.vstack(
        [
            _rod(G + s * side - 0.03 * free.axis, G + s * side + 0.02 * free.axis)
            for s in (-0.055, 0.055)
        ]
    )
    assert hand_only(rods, free.T_pregrasp, free.T_grasp) > 0
    plan = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK, obstacles=rigid(rods))
    assert plan.clearance_hits == 0
    fingers = plan.T_grasp[:3, 1]  # the direction they close along
    assert abs(fingers[2]) == pytest.approx(np.sin(np.radians(45.0)), abs=1e-6)
    assert plan.axis @ free.axis == pytest.approx(1.0)  # the same way in, turned


def test_when_no_way_is_clear_the_least_touching_is_taken_and_said(kin, caplog):
    G = np.array([0.55, 0.0, 0.5])
    rng = np.random.default_rng(3)
    shell = rng.normal(size=(6000, 3))
    shell = G + 0.09 * shell / np.linalg.norm(shell, axis=1, keepdims=True)  # all round
    plan = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK, obstacles=rigid(shell))
    assert plan.clearance_hits > 0
    assert "touches the fewest points" in caplog.text


def test_another_fruit_in_the_way_is_gone_round_when_a_way_is_clear(kin):
    G = np.array([0.55, 0.0, 0.5])
    free = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK)
    seen = Obstacles(np.empty((0, 3)), _across_the_way_in(free))
    plan = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK, obstacles=seen)
    assert plan.clearance_hits == 0 and plan.fruit_hits == 0
    assert free.axis @ plan.axis < np.cos(np.radians(10))


def test_under_a_branch_over_the_fruit_the_hand_comes_from_below(kin):
    G = np.array([0.55, 0.0, 0.5])
    # a thick bough 4 cm over the fruit, spread out towards the robot: every level or
    # downward way in brings the palm into it (farther back than 15 cm, the arm's links too)
    xs, ys = np.meshgrid(np.linspace(-0.15, -0.04, 27), np.linspace(-0.15, 0.15, 31))
    bough = G + np.column_stack([xs.ravel(), ys.ravel(), np.full(xs.size, 0.04)])
    plan = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK, obstacles=rigid(bough))
    assert plan.clearance_hits == 0
    assert plan.axis[2] > 0  # tilted up: from below
    assert plan.T_detach[2, 3] <= G[2] + 1e-9  # and out without rising into it


def test_a_joint_motion_through_a_branch_counts_against_its_way_in(kin):
    G = np.array([0.55, 0.0, 0.5])
    free = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK)
    # a branch on the hand's way from the park to that pre-grasp, clear of the straight paths
    q_mid = Q_PARK + 0.5 * (free.q_pregrasp - Q_PARK)
    branch = kin.fk(q_mid)[:3, 3] + _rod([0, -0.03, 0], [0, 0.03, 0], 40)
    assert not joint_move_free(branch, Q_PARK, free.q_pregrasp)
    plan = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK, obstacles=rigid(branch))
    assert plan.clearance_hits == 0
    assert joint_move_free(branch, Q_PARK, plan.q_pregrasp)


def test_a_branch_across_the_forearms_way_to_the_pregrasp_is_ranked_against_it(kin):
    """The hand's sweep never comes near this branch; the forearm's does, and the plan that
    is chosen keeps the whole arm clear of it."""
    G = np.array([0.55, 0.0, 0.5])
    free = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK)
    elbow = kin.link_poses(Q_PARK + 0.5 * (free.q_pregrasp - Q_PARK))["link4"][:3, 3]
    branch = _rod(elbow - [0.0, 0.0, 0.08], elbow + [0.0, 0.0, 0.08], 17)
    assert not joint_move_free(branch, Q_PARK, free.q_pregrasp)
    hand = [kin.fk(Q_PARK + s * (free.q_pregrasp - Q_PARK)) for s in np.linspace(0, 1, 100)]
    assert hand_hits(CollisionChecker(WorldModel(rigid=branch), shared_robot()), hand)["rigid"] == 0
    plan = plan_pick(kin, KeepOut([], kin), Workspace(), G, Q_PARK, obstacles=rigid(branch))
    assert plan.clearance_hits == 0
    assert joint_move_free(branch, Q_PARK, plan.q_pregrasp)


def test_a_near_fruit_is_viewed_from_a_turned_axis_and_that_axis_is_planned_first(kin):
    from app.harvest.planning import observation_viewpoint
    from robot.planning.viewpoints import NoViewpoint, approach_viewpoint
    from robot.sim.scenario import load_scenario
    from robot.sim.world import nominal_extrinsics

    _, T_flange_eih = nominal_extrinsics(load_scenario("default"))
    G = np.array([0.5, 0.0, 0.5])  # a near fruit: its straight view is too close to the base
    with pytest.raises(NoViewpoint, match="too close to the base"):
        approach_viewpoint(kin, G, T_flange_eih, Q_PARK)
    vp = observation_viewpoint(kin, G, T_flange_eih, Q_PARK)
    assert vp.approach is not None and vp.approach != (0.0, 0.0)
    yaw, pitch = vp.approach
    on_axis = plan_grasp(G, yaw_deg=yaw, pitch_deg=pitch)
    # the view is on that approach line, the hand along it
    d = G - vp.T_base_tcp[:3, 3]
    assert np.linalg.norm(d - (d @ on_axis.axis) * on_axis.axis) < 1e-3
    ko, ws = KeepOut([], kin), Workspace()
    plain = plan_pick(kin, ko, ws, G, vp.q)
    preferred = plan_pick(kin, ko, ws, G, vp.q, prefer=vp.approach)
    assert np.allclose(preferred.axis, on_axis.axis) and not np.allclose(plain.axis, on_axis.axis)
    assert straight_in(kin, ws, preferred, vp.q, vp.T_base_tcp)  # no joint motion first


def test_a_view_on_a_far_ik_branch_is_not_taken(kin):
    from robot.planning.viewpoints import MAX_VIEW_JOINT_MOVE, NoViewpoint, approach_viewpoint
    from robot.sim.scenario import load_scenario
    from robot.sim.world import nominal_extrinsics

    _, T_flange_eih = nominal_extrinsics(load_scenario("default"))
    q_bin = np.array([0.8089, -1.6607, -1.5803, -2.5766, -0.0404, 4.4917, 2.2836])  # over the bin
    G = np.array([0.589, 0.237, 0.363])  # a trial's fruit: turned 25°, IK found joint 1 at -2.3
    with pytest.raises(NoViewpoint):
        approach_viewpoint(kin, G, T_flange_eih, q_bin, approaches=[(25.0, 0.0)])
    vp = approach_viewpoint(
        kin, G, T_flange_eih, q_bin, approaches=[(25.0, 0.0), (-25.0, 0.0), (0.0, 20.0)]
    )
    assert np.abs(vp.q - q_bin).max() <= MAX_VIEW_JOINT_MOVE and vp.approach == (0.0, 20.0)
