"""The whole robot against the world: the shipped collision model, the resolution bound of a
joint motion's check, the forearm and the held fruit, and the guarded arm's refusals."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from robot.kinematics import Q_HOME, Q_PARK
from robot.planning.grasp import plan_grasp
from robot.safety import limits
from robot.safety.clearance import hand_hits, sweep
from robot.safety.collision import MARGIN, STEP, CollisionChecker
from robot.safety.guarded import CollisionRefused, GuardedArm
from robot.safety.keepout import Cylinder, KeepOut, KeepOutError
from robot.safety.world_model import WorldModel, denoise
from tests.fixtures.fake_franky import fake_cell

ROOT = Path(__file__).resolve().parents[3]
DESCRIPTION = ROOT / "robot" / "description"
G = np.array([0.55, 0.0, 0.5])
ARM_LINKS = {f"fr3_link{i}" for i in range(8)}


def rod(a, b, n=30) -> np.ndarray:
    return np.asarray(a, float) + np.linspace(0, 1, n)[:, None] * (np.subtract(b, a))


def pregrasp(kin) -> np.ndarray:
    ik = kin.ik(plan_grasp(G).T_pregrasp, Q_PARK)
    assert ik.success
    return ik.q


def test_the_shipped_description_loads_without_franky_sim(tmp_path):
    code = textwrap.dedent(
        """
        import json, sys

        class Refuse:
            def find_spec(self, name, path=None, target=None):
                if name.partition(".")[0] in {"franky_sim", "mujoco"}:
                    raise ModuleNotFoundError(name)

        sys.meta_path.insert(0, Refuse())
        from robot.safety.collision import RobotCollision
        r = RobotCollision()
        print(json.dumps({"parts": sorted(set(r.parts)), "n": r.geom.ngeoms,
                          "loaded": [m for m in ("franky_sim", "mujoco") if m in sys.modules]}))
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(ROOT), "PATH": ""},
    )
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["loaded"] == []
    assert set(got["parts"]) == ARM_LINKS | {
        "fr3_hand",
        "fr3_leftfinger",
        "fr3_rightfinger",
        "held fruit",
    }
    assert got["n"] == 8 + 1 + 4 + 4 + 1  # link0–7 and the hand, 4 boxes a finger, the fruit
    stls = sorted(p.name for p in (DESCRIPTION / "meshes").glob("*_coll.stl"))
    assert stls == sorted([f"link{i}_coll.stl" for i in range(8)] + ["hand_coll.stl"])
    assert all(10e3 < (DESCRIPTION / "meshes" / s).stat().st_size < 20e3 for s in stls)


def test_the_collision_stls_are_franky_sims():
    franky_sim = pytest.importorskip("franky_sim")
    theirs = Path(franky_sim.__file__).parent / "assets" / "meshes"
    for ours in (DESCRIPTION / "meshes").glob("*_coll.stl"):
        assert ours.read_bytes() == (theirs / ours.name).read_bytes(), ours.name


def test_the_collision_model_moves_as_the_kinematics_do(robot, kin):
    data = robot.model.createData()
    rng = np.random.default_rng(3)
    for q in rng.uniform(limits.Q_MIN, limits.Q_MAX, size=(50, 7)):
        pin.framesForwardKinematics(robot.model, data, robot.full_q(q, 0.08))
        for ours, theirs in (("fr3_link8", "flange"), ("fr3_hand_tcp", "tcp")):
            T = data.oMf[robot.model.getFrameId(ours)].homogeneous
            np.testing.assert_allclose(T, kin.fk(q, theirs), atol=1e-12)


def _corners(robot, q: np.ndarray) -> np.ndarray:
    """Every collision geometry's bounding-box corners, base frame (fingers fully open)."""
    data, gdata = robot.model.createData(), pin.GeometryData(robot.geom)
    pin.updateGeometryPlacements(robot.model, data, robot.geom, gdata, robot.full_q(q, 0.08))
    out = []
    for i, go in enumerate(robot.geom.geometryObjects):
        box = go.geometry.aabb_local
        c = np.array(np.meshgrid(*zip(box.min_, box.max_, strict=True))).reshape(3, -1)
        out.append((gdata.oMg[i].rotation @ c).T + gdata.oMg[i].translation)
    return np.vstack(out)


def test_the_resolution_bound_holds_for_every_point_of_the_robot(robot):
    """|Δp| ≤ Σ r_i |Δq_i| for the geometries' corners, over random joint motions."""
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(200):
        q0 = rng.uniform(limits.Q_MIN, limits.Q_MAX)
        q1 = np.clip(q0 + rng.normal(0, 0.3, 7), limits.Q_MIN, limits.Q_MAX)
        moved = np.linalg.norm(_corners(robot, q1) - _corners(robot, q0), axis=1).max()
        bound = float(np.abs(q1 - q0) @ robot.lever)
        assert moved <= bound + 1e-9
        worst = max(worst, moved / bound)
    assert worst > 0.3  # (the bound is not vacuous: some motion comes near it)
    assert STEP <= MARGIN  # each sample clear by MARGIN, the motion by MARGIN − STEP / 2


def test_a_thin_obstacle_between_two_samples_is_still_caught(robot, kin):
    rng = np.random.default_rng(11)
    for _ in range(10):
        q0 = rng.uniform(limits.Q_MIN, limits.Q_MAX)
        q1 = np.clip(q0 + rng.normal(0, 0.4, 7), limits.Q_MIN, limits.Q_MAX)
        n = CollisionChecker(WorldModel(), robot).samples(q0, q1)
        s = (n // 2 + 0.5) / n  # halfway between two samples
        q_mid = q0 + s * (q1 - q0)
        p = kin.fk(q_mid, "flange")[:3, 3]  # a twig through the wrist there: two cells
        checker = CollisionChecker(WorldModel(rigid=np.array([p, p + [0, 0, 0.01]])), robot)
        assert not checker.config_free(q_mid)
        if checker.config_free(q0) and checker.config_free(q1):  # the ends alone miss it
            assert not checker.segment_free(q0, q1)
        found = checker.segment_collision(q0, q1)
        assert found is not None and found[1].kind == "rigid"


def test_a_branch_across_the_forearms_path_is_found_where_the_hand_check_misses_it(robot, kin):
    q0, q1 = Q_PARK, pregrasp(kin)
    elbow = kin.link_poses(q0 + 0.5 * (q1 - q0))["link4"][:3, 3]
    branch = rod(elbow - [0.0, 0.0, 0.08], elbow + [0.0, 0.0, 0.08])  # upright, 16 cm
    checker = CollisionChecker(WorldModel(rigid=branch), robot)
    assert checker.config_free(q0) and checker.config_free(q1)
    found = checker.segment_collision(q0, q1)
    assert found is not None and found[1].part in ARM_LINKS, found
    # the hand alone, swept along the same joint motion (the old check), touches nothing
    poses = [kin.fk(q0 + s * (q1 - q0)) for s in np.linspace(0, 1, 200)]
    assert hand_hits(checker, poses)["rigid"] == 0
    tcp = np.array([T[:3, 3] for T in poses])
    assert np.linalg.norm(branch[:, None] - tcp[None], axis=2).min() > 0.25  # out of its reach
    assert checker.segment_hits(q0, q1)["rigid"] > 0


def test_lone_cells_are_noise_a_branch_is_not():
    lone = np.array([[0.5, 0.0, 0.5], [0.6, 0.2, 0.4]])
    assert len(denoise(lone)) == 0
    branch = rod([0.505, 0.005, 0.505], [0.595, 0.005, 0.505], 10)  # a 10 cm rod: 10 cells
    np.testing.assert_allclose(denoise(branch), branch)
    assert WorldModel(rigid=lone).objects == []


def test_the_held_fruit_counts_while_carrying(robot, kin):
    plan = plan_grasp(G, pull_up=0.0)
    q = kin.ik(plan.T_grasp, Q_PARK).q
    ahead = rod(G + [0.03, -0.01, 0.0], G + [0.03, 0.01, 0.0], 3)  # in the held fruit's place
    checker = CollisionChecker(WorldModel(rigid=ahead), robot)
    assert checker.config_free(q)
    checker.hold(0.035, opening=0.07)
    assert not checker.config_free(q)
    assert checker.collision(q).part == "held fruit"
    assert hand_hits(checker, sweep(plan.T_grasp, plan.T_detach))["rigid"] > 0
    checker.hold(None)
    assert checker.config_free(q)
    with pytest.raises(ValueError, match="radius"):
        checker.hold(0.5)


# ---------------------------------------------------------------------- the guarded arm


TRUNK = Cylinder("tree trunk", 0.55, 0.0, 0.05, 0.0, 0.5)  # under the hand at Q_HOME
LEFT, RIGHT = Q_HOME + [-0.8, 0, 0, 0, 0, 0, 0], Q_HOME + [0.8, 0, 0, 0, 0, 0, 0]


def _commanded(cell) -> list:
    return [m for _, m, _ in cell.arm.robot.moves if m.target is not None]


def _at(cell, q) -> None:
    cell.arm.robot.q = np.asarray(q, dtype=float).copy()


@pytest.mark.parametrize("where", ["keep-out", "world"])
def test_a_path_through_the_trunk_is_never_commanded(robot, where):
    cell = fake_cell()
    zones = [TRUNK] if where == "keep-out" else []
    guarded = GuardedArm(cell.arm, KeepOut(zones, cell.kinematics), robot=robot, detours=None)
    if where == "world":  # only the whole-robot check knows the trunk
        guarded.checker.set_world(WorldModel(zones=[TRUNK]))
    _at(cell, LEFT)
    assert guarded.checker.config_free(LEFT) and guarded.checker.config_free(RIGHT)
    with pytest.raises(KeepOutError, match="tree trunk"):
        guarded.move_joints(RIGHT)  # joint 1 swings the hand over the trunk's top
    with pytest.raises(KeepOutError, match="tree trunk"):
        guarded.move_to_pose(cell.kinematics.fk(RIGHT), q_hint=RIGHT)
    assert _commanded(cell) == [] and len(guarded.refusals) == 2
    guarded.move_joints(LEFT + [0.3, 0, 0, 0, 0, 0, 0])  # short of the trunk: it goes
    assert len(_commanded(cell)) == 1


def test_a_guarded_joint_move_refuses_a_branch_across_the_forearm(robot, kin):
    cell = fake_cell()
    guarded = GuardedArm(cell.arm, KeepOut([], cell.kinematics), robot=robot, detours=None)
    q1 = pregrasp(kin)
    elbow = kin.link_poses(Q_PARK + 0.5 * (q1 - Q_PARK))["link4"][:3, 3]
    guarded.checker.set_world(WorldModel(rigid=rod(elbow - [0, 0, 0.08], elbow + [0, 0, 0.08])))
    _at(cell, Q_PARK)
    with pytest.raises(CollisionRefused, match=r"joint motion refused at \d+%: the link\d"):
        guarded.move_joints(q1)
    assert _commanded(cell) == [] and "branches" in guarded.refusals[-1]
    guarded.checker.set_world(WorldModel())  # the branch gone: the same motion goes
    guarded.move_joints(q1)
    assert len(_commanded(cell)) == 1


def test_a_guarded_joint_move_goes_round_a_branch_across_the_forearm(robot, kin):
    cell = fake_cell()
    guarded = GuardedArm(cell.arm, KeepOut([], cell.kinematics), robot=robot)
    q1 = pregrasp(kin)
    elbow = kin.link_poses(Q_PARK + 0.5 * (q1 - Q_PARK))["link4"][:3, 3]
    branch = rod(elbow - [0, 0, 0.08], elbow + [0, 0, 0.08])
    guarded.checker.set_world(WorldModel(rigid=branch))
    _at(cell, Q_PARK)
    guarded.move_joints(q1)
    (move,) = _commanded(cell)  # one waypoint motion, ending where the straight one would
    waypoints = np.array([w.target for w in move.waypoints])
    assert len(waypoints) >= 2 and len(guarded.detours) == 1
    np.testing.assert_allclose(waypoints[-1], q1)
    # every segment commanded, from where the arm was, is clear of the branch by half the
    # margin at 200 configurations each (the guard's own check is coarser)
    fine = CollisionChecker(WorldModel(rigid=branch), robot, margin=MARGIN / 2)
    path = [Q_PARK, *waypoints]
    for a, b in itertools.pairwise(path):
        assert all(fine.config_free(a + s * (b - a)) for s in np.linspace(0, 1, 200))
    assert not all(fine.config_free(Q_PARK + s * (q1 - Q_PARK)) for s in np.linspace(0, 1, 200))
    assert guarded.refusals == []


def test_a_joint_move_with_no_way_round_is_refused_within_the_planners_bound(robot, kin):
    cell = fake_cell()
    guarded = GuardedArm(cell.arm, KeepOut([], cell.kinematics), robot=robot)
    q1 = pregrasp(kin)
    hand = kin.fk(q1, "tcp")[:3, 3]  # the goal itself inside a block of wood: unreachable
    d = np.arange(-0.04, 0.041, 0.01)
    wall = hand + np.stack(np.meshgrid(d, d, d), axis=-1).reshape(-1, 3)
    guarded.checker.set_world(WorldModel(rigid=wall))
    _at(cell, Q_PARK)
    t0 = time.perf_counter()
    with pytest.raises(CollisionRefused, match="no way round"):
        guarded.move_joints(q1)
    assert time.perf_counter() - t0 < guarded.planner.settings.total_budget_s + 1.0
    assert _commanded(cell) == []


def test_other_fruit_do_not_stop_a_guarded_move_and_a_motion_may_leave_a_contact(robot, kin):
    cell = fake_cell()
    guarded = GuardedArm(cell.arm, KeepOut([], cell.kinematics), robot=robot)
    q1 = pregrasp(kin)
    elbow = kin.link_poses(Q_PARK + 0.5 * (q1 - Q_PARK))["link4"][:3, 3]
    across = rod(elbow - [0, 0, 0.08], elbow + [0, 0, 0.08])
    guarded.checker.set_world(WorldModel(fruit=across))  # fruit: the planner's to rank
    _at(cell, Q_PARK)
    guarded.move_joints(q1)
    # the hand against a branch (where a blocked approach leaves it): backing out is allowed,
    # going on through is not
    wrist = kin.fk(q1, "flange")[:3, 3]
    guarded.checker.set_world(WorldModel(rigid=rod(wrist - [0, 0, 0.05], wrist + [0, 0, 0.05])))
    assert not guarded.checker.config_free(q1)
    _at(cell, q1)
    guarded.move_joints(Q_PARK)
    assert len(_commanded(cell)) == 2
    assert guarded.checker.checks > 0
