"""FrankyArm against a real franky-sim server (MuJoCo FR3 speaking the libfranka protocol).

The server runs in a subprocess on its own loopback address, started once for the module.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest

from localisation import geometry as g
from robot.arm.base import (
    Arm,
    ArmConnectionError,
    ArmError,
    MotionRefused,
    MotionStopped,
    ReflexError,
)
from robot.arm.franky import FrankyArm
from robot.kinematics import Q_HOME, FR3Kinematics
from robot.safety import limits
from tests.fixtures.franky_server import franky_sim_server

log = logging.getLogger(__name__)

HOST = "127.0.0.57"


@pytest.fixture(scope="module")
def kin() -> FR3Kinematics:
    return FR3Kinematics()


@pytest.fixture(scope="module")
def arm(kin) -> Iterator[FrankyArm]:
    with franky_sim_server(HOST), FrankyArm(HOST, kinematics=kin) as arm:
        yield arm


@pytest.fixture
def home(arm) -> FrankyArm:
    """The arm at rest in the home configuration."""
    arm.move_joints(Q_HOME)
    assert arm.wait_settled()
    return arm


def rot_z(a: float) -> np.ndarray:
    return g.make_transform(g.rot_z(a))


def test_frankyarm_is_an_arm(arm):
    assert isinstance(arm, Arm) and arm.is_connected


def test_franky_end_effector_is_our_tcp_frame(home, kin):
    """franky's end effector (F_T_EE, O_T_EE) is kinematics' "tcp" frame.

    franky-sim reports O_T_EE at the desired joints q_d, not the measured q (its kinematics()
    returns a view into pinocchio data that the q_d pose then overwrites), so the exact
    comparison is with fk(q_d); at rest fk(q) differs by the tracking error only.
    """
    from scipy.spatial.transform import Rotation

    s = home.robot.state  # one snapshot
    np.testing.assert_allclose(s.F_T_EE.matrix, kin.T_flange_tcp, atol=1e-6)
    for T_ee in (s.O_T_EE.matrix, home.robot.current_cartesian_state.pose.end_effector_pose.matrix):
        T_ours = kin.fk(np.array(s.q_d))
        assert np.linalg.norm(T_ee[:3, 3] - T_ours[:3, 3]) <= 1e-6
        assert g.rotation_error(T_ee[:3, :3], T_ours[:3, :3]) <= 1e-6
        assert np.linalg.norm(T_ee[:3, 3] - kin.fk(np.array(s.q))[:3, 3]) <= 1e-4
    # franky quaternions are (x, y, z, w), as scipy's
    ee = home.robot.current_cartesian_state.pose.end_effector_pose
    R_q = Rotation.from_quat(np.array(ee.quaternion)).as_matrix()
    assert g.rotation_error(R_q, np.array(ee.matrix)[:3, :3]) <= 1e-6


def test_joint_move_reaches_target(home):
    target = Q_HOME + np.array([0.25, -0.2, 0.15, 0.3, -0.2, 0.25, -0.3])
    commanded = home.move_joints(target)
    np.testing.assert_array_equal(commanded, target)
    assert home.wait_settled(tolerance_rad=1e-3)
    err = float(np.max(np.abs(home.state().q - target)))
    log.info("joint move: max joint error after wait_settled %.2e rad", err)
    assert err < 1e-3


def test_waiting_until_the_tcp_is_near_its_goal_ends_before_the_joints_rest(home, kin):
    T0 = home.state().T_base_tcp
    goal = T0.copy()
    goal[:3, 3] += [0.0, 0.12, -0.08]
    home.move_linear(goal)
    seen = []

    def near(s):
        seen.append(np.abs(s.dq).max())
        return np.linalg.norm(s.T_base_tcp[:3, 3] - goal[:3, 3]) < 2e-3

    t0 = home.state().time_s
    assert home.wait_settled(tolerance_rad=1e-4, until=near)
    early = home.state().time_s - t0
    assert np.linalg.norm(home.state().T_base_tcp[:3, 3] - goal[:3, 3]) < 2.5e-3
    assert home.wait_settled(tolerance_rad=1e-4)  # the rest of the settling, for comparison
    log.info("until near: %.3f s of robot time, the rest %.3f s", early, home.state().time_s - t0)
    assert seen[-1] > 1e-4 / 0.3  # it returned with the joints still moving faster than at rest


def test_move_to_pose_within_1mm(home, kin):
    T = kin.fk(Q_HOME) @ rot_z(0.3)
    T[:3, 3] += [0.05, -0.1, -0.12]
    q = home.move_to_pose(T)
    np.testing.assert_allclose(kin.fk(q), T, atol=1e-5)
    assert home.wait_settled(tolerance_rad=1e-4)
    T_reached = kin.fk(home.state().q)
    err = np.linalg.norm(T_reached[:3, 3] - T[:3, 3])
    log.info("move_to_pose: TCP error %.3f mm", err * 1e3)
    assert err < 1e-3
    assert g.rotation_error(T_reached[:3, :3], T[:3, :3]) < np.radians(0.1)


def test_move_linear_within_1mm_and_straight(home, kin):
    T0 = home.state().T_base_tcp
    T = T0 @ rot_z(-0.4)
    T[:3, 3] += [-0.1, 0.15, -0.15]
    home.move_linear(T, asynchronous=True)
    path = []
    while home.robot.is_in_control:
        path.append(home.state().T_base_tcp[:3, 3])
        time.sleep(0.01)
    assert home.wait_settled(tolerance_rad=1e-4)
    T_reached = kin.fk(home.state().q)
    err = np.linalg.norm(T_reached[:3, 3] - T[:3, 3])
    d = (T[:3, 3] - T0[:3, 3]) / np.linalg.norm(T[:3, 3] - T0[:3, 3])
    off = [np.linalg.norm((p - T0[:3, 3]) - np.dot(p - T0[:3, 3], d) * d) for p in path]
    log.info(
        "move_linear: TCP error %.3f mm; %d samples, max %.2f mm off the line",
        err * 1e3,
        len(path),
        max(off) * 1e3,
    )
    assert err < 1e-3
    assert g.rotation_error(T_reached[:3, :3], T[:3, :3]) < np.radians(0.1)
    assert len(path) > 10 and max(off) < 5e-3


def assert_refused(arm: FrankyArm, call, match: str) -> None:
    """``call`` raises MotionRefused naming the limit, and nothing was commanded or moved."""
    assert arm.wait_settled(tolerance_rad=1e-4)
    q_before, q_d_before = arm.state().q, np.array(arm.robot.state.q_d)
    with pytest.raises(MotionRefused, match=match) as info:
        call()
    assert isinstance(info.value, limits.LimitError)
    time.sleep(0.3)
    assert not arm.robot.is_in_control
    np.testing.assert_allclose(arm.robot.state.q_d, q_d_before, atol=1e-9)  # nothing commanded
    moved = float(np.max(np.abs(arm.state().q - q_before)))
    assert moved < 1e-4, f"the arm moved {moved:.2e} rad after a refused target"


def test_joint_target_above_joint_4_limit_is_refused(home):
    q = Q_HOME.copy()
    q[3] = -0.05
    assert_refused(home, lambda: home.move_joints(q), r"joint 4 .* upper limit -0\.1518")


@pytest.mark.parametrize(
    ("xyz", "match"),
    [((1.5, 0.0, 0.4), "workspace's upper bound"), ((0.85, 0.85, 1.0), "out of reach")],
)
def test_far_pose_is_refused(home, kin, xyz, match):
    T = kin.fk(Q_HOME)
    T[:3, 3] = xyz
    assert_refused(home, lambda: home.move_to_pose(T), match)
    assert_refused(home, lambda: home.move_linear(T), match)


def test_linear_path_through_the_base_is_refused(home, kin):
    start, goal = kin.fk(Q_HOME), kin.fk(Q_HOME)
    start[:3, 3] = [0.35, 0.35, 0.3]
    goal[:3, 3] = [-0.35, -0.35, 0.3]
    home.workspace.check(goal, kin.T_flange_tcp)  # the goal itself is fine …
    assert kin.ik(goal, Q_HOME).success
    home.move_to_pose(start)
    assert home.wait_settled()
    # … the line to it passes through the base
    assert_refused(home, lambda: home.move_linear(goal), "along the line.*too close to the base")


def test_linear_path_past_joint_7_limit_is_refused(arm, kin):
    q = Q_HOME.copy()
    q[6] = 3.0  # 0.05 rad short of joint 7's limit
    arm.move_joints(q)
    assert arm.wait_settled()
    goal = kin.fk(q) @ rot_z(0.6)  # turning the hand on would take joint 7 past its limit
    assert kin.ik(goal, q).success  # (the pose itself is reachable with joint 7 unwound)
    assert_refused(arm, lambda: arm.move_linear(goal), "no continuous path.*joint 7")


def test_stop_halts_a_long_motion_at_once(home):
    far = Q_HOME + np.array([-1.2, 0.5, 0.0, -0.5, 0.0, 0.0, -1.2])
    home.move_joints(far, asynchronous=True)
    time.sleep(0.8)
    speed = float(np.max(np.abs(home.state().dq)))
    assert speed > 0.3, "the arm should be moving fast before the stop"
    # stop() from another thread, as an operator's e-stop would come; this one watches
    # Timed on the robot's own clock: the simulated FR3 runs slower than real time when the
    # machine is loaded, and what must stay under 100 ms is the robot's stopping time.
    stopper = threading.Thread(target=home.stop)
    t0_robot = home.state().time_s
    t0 = time.perf_counter()
    stopper.start()
    while np.max(np.abs((s := home.state()).dq)) >= 0.01:
        assert time.perf_counter() - t0 < 2.0, "the arm did not stop"
        time.sleep(0.001)  # a busy loop here slows franky's own threads on a small machine
    t_still_wall = time.perf_counter() - t0
    t_still = s.time_s - t0_robot
    stopper.join()
    t_call = time.perf_counter() - t0
    log.info(
        "stop(): from %.2f rad/s to |dq| < 0.01 rad/s in %.1f ms robot time, %.1f ms wall "
        "(stop() returned after %.1f ms wall)",
        speed,
        t_still * 1e3,
        t_still_wall * 1e3,
        t_call * 1e3,
    )
    assert t_still < 0.1
    q_stopped = home.state().q
    assert np.max(np.abs(q_stopped - far)) > 0.3  # it stopped well short of the goal
    with pytest.raises(MotionStopped):
        home.wait()
    time.sleep(0.3)
    assert np.max(np.abs(home.state().q - q_stopped)) < 1e-3  # and it holds there
    with pytest.raises(MotionStopped, match="refused: the cell is stopped"):
        home.move_joints(Q_HOME)  # the stop is latched: nothing moves
    assert np.max(np.abs(home.state().q - q_stopped)) < 1e-3
    assert home.latch.release("test")
    home.move_joints(Q_HOME)  # until it is released: then it moves again
    assert home.wait_settled()


def test_connection_error_names_the_host():
    with pytest.raises(ArmConnectionError, match=r"127\.0\.0\.59"):
        FrankyArm("127.0.0.59").connect()


def test_bad_dynamics_factor_is_refused(home):
    with pytest.raises(limits.LimitError, match="dynamics factor"):
        FrankyArm(HOST, dynamics_factor=1.5)
    assert_refused(home, lambda: home.move_joints(Q_HOME, dynamics_factor=0.0), "dynamics factor")


def test_commands_need_a_connection(kin):
    with pytest.raises(ArmError, match="not connected"):
        FrankyArm(HOST, kinematics=kin).move_joints(Q_HOME)


class _ReflexRobot:
    """Stands in for franky.Robot: every motion ends in a reflex (franky-sim has none)."""

    def __init__(self, franky):
        self.franky, self.recoveries, self.has_errors = franky, 0, False

    def move(self, motion, asynchronous=False):
        self.has_errors = True
        raise self.franky.ControlException(
            'libfranka: Move command aborted: motion aborted by reflex! ["cartesian_reflex"]'
        )

    def recover_from_errors(self):
        self.recoveries += 1
        self.has_errors = False
        return True

    @property
    def state(self):
        raise self.franky.NetworkException("no state in this stand-in")


def test_reflex_is_raised_after_one_automatic_recovery(kin):
    import franky

    arm = FrankyArm("stand-in", kinematics=kin)
    fake = _ReflexRobot(franky)
    arm._franky, arm._robot = franky, fake  # as connect() would have set them
    with pytest.raises(ReflexError, match="cartesian_reflex") as info:
        arm.move_joints(Q_HOME)
    assert info.value.recovered and fake.recoveries == 1 and not fake.has_errors


def test_franky_commands_the_path_the_guard_checks_not_the_straight_line(home):
    """What franky commands (``q_d``, read every ~2 ms of a joint motion) lies on
    ``commanded_path``'s polyline, and off the straight line the guard used to check."""
    from robot.arm.dynamics import commanded_path
    from robot.safety.clearance import shared_robot

    start = np.array(home._robot.state.q_d)  # (franky plans from what it commanded last)
    target = Q_HOME + np.array([0.5, -0.2, 0.3, 0.3, -0.4, 0.3, 1.0])
    path = commanded_path(start, target, home.dynamics_factor, shared_robot().lever, 1e-4)
    home.move_joints(target, asynchronous=True)
    q_d = []
    deadline = time.monotonic() + 10.0
    while not home.wait(0.0) and time.monotonic() < deadline:
        q_d.append(np.array(home._robot.state.q_d))
        time.sleep(0.002)
    home.finish()
    q_d = np.array(q_d)
    d = target - start
    s = ((q_d - start) @ d) / (d @ d)
    # the last tenth: franky settles onto the target its own way (up to 0.6 mrad off seen
    # from s = 0.95 on, 3.2 mrad in the last 1 %), held to a bound of its own below
    body = q_d[(s > 0.02) & (s < 0.9)]
    assert len(body) > 50
    a, step = path[:-1], np.diff(path, axis=0)  # the polyline's pieces

    def to_polyline(q: np.ndarray) -> float:
        u = np.clip(np.einsum("ij,ij->i", q - a, step) / np.einsum("ij,ij->i", step, step), 0, 1)
        return float(np.abs(q - (a + u[:, None] * step)).max(axis=1).min())

    off = np.array([to_polyline(q) for q in body])
    chord = np.abs(body - (start + np.clip(s[(s > 0.02) & (s < 0.9)], 0, 1)[:, None] * d)).max(1)
    end = np.array([to_polyline(q) for q in q_d[s >= 0.9]])
    log.info(
        "q_d from the commanded path: max %.2f mrad; from the chord: max %.2f mrad",
        off.max() * 1e3,
        chord.max() * 1e3,
    )
    log.info(
        "median %.3f mrad, worst at s=%.3f",
        np.median(off) * 1e3,
        s[(s > 0.02) & (s < 0.97)][int(np.argmax(off))],
    )
    assert off.max() < 5e-4  # rad
    assert chord.max() > 5 * off.max()
    assert len(end) > 5 and end.max() < 5e-3  # rad
