from pathlib import Path

import numpy as np
import pytest

from localisation import geometry as g
from robot.kinematics import Q_HOME, FR3Kinematics
from robot.safety import limits


def test_joint_limit_error_names_the_joint_and_limit():
    q = Q_HOME.copy()
    q[3] = -0.05  # joint 4 must stay below −0.1518 rad
    with pytest.raises(limits.LimitError, match=r"joint 4 .* above its upper limit -0.1518"):
        limits.check_joint_target(q)
    q = Q_HOME.copy()
    q[5] = 0.1
    with pytest.raises(limits.LimitError, match=r"joint 6 .* below its lower limit 0.5445"):
        limits.check_joint_target(q)
    with pytest.raises(limits.LimitError, match="7 values"):
        limits.check_joint_target(np.zeros(6))
    with pytest.raises(limits.LimitError, match="non-finite"):
        limits.check_joint_target(np.full(7, np.nan))
    np.testing.assert_array_equal(limits.check_joint_target(Q_HOME), Q_HOME)


def test_workspace_error_names_the_limit():
    kin = FR3Kinematics()
    ws = limits.Workspace()
    ws.check(kin.fk(Q_HOME), kin.T_flange_tcp)  # home is inside
    far = g.make_transform(t=[1.5, 0.0, 0.5])
    with pytest.raises(limits.LimitError, match=r"x = 1\.500 m is above"):
        ws.check(far, kin.T_flange_tcp)
    wide = limits.Workspace(upper=(2.0, 2.0, 2.0))
    with pytest.raises(limits.LimitError, match="out of reach"):
        wide.check(far, kin.T_flange_tcp)
    low = g.make_transform(t=[0.5, 0.0, -0.1])
    with pytest.raises(limits.LimitError, match=r"z = -0\.100 m is below"):
        ws.check(low, kin.T_flange_tcp)


def test_documented_limits_are_consistent():
    assert np.all(limits.Q_MIN < limits.Q_MAX)
    # the ranges planned with lie inside the documented system limits
    assert np.all(limits.Q_MIN >= limits.SYSTEM_Q_MIN) and np.all(
        limits.Q_MAX <= limits.SYSTEM_Q_MAX
    )
    assert limits.DQ_MAX.shape == (7,)
    with pytest.raises(limits.LimitError, match="dynamics factor"):
        limits.check_dynamics_factor(1.5)


def test_planning_limits_lie_inside_the_simulated_arms_joint_ranges():
    """A target the checks accept must be one the arm can reach: franky-sim's FR3 model stops
    each joint at its ``range`` (joint 6 at 4.5169 rad, short of the system 4.6216)."""
    import xml.etree.ElementTree as ET

    from franky_sim import mujoco_simulator

    xml = Path(mujoco_simulator.__file__).parent / "assets" / "fr3.xml"
    joints = {j.get("name"): j.get("range") for j in ET.parse(xml).iter("joint")}
    ranges = np.array([[float(v) for v in joints[f"fr3_joint{i}"].split()] for i in range(1, 8)])
    assert np.all(ranges[:, 0] - 1e-9 <= limits.Q_MIN), ranges[:, 0]
    assert np.all(ranges[:, 1] + 1e-9 >= limits.Q_MAX), ranges[:, 1]
