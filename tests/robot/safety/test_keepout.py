"""Keep-out zones, grasp planning and the guarded arm's refusals (no rig needed)."""

from __future__ import annotations

import numpy as np
import pytest

from localisation import geometry as g
from robot.kinematics import Q_HOME
from robot.planning.grasp import plan_grasp
from robot.safety.keepout import Cylinder, KeepOut, KeepOutError

TRUNK = Cylinder("tree trunk", 0.85, 0.0, 0.075, 0.0, 1.1)


def test_cylinder_clearance_signs():
    c = Cylinder("post", 0.0, 0.0, 0.1, 0.0, 1.0)
    d = c.clearance(np.array([[0.3, 0, 0.5], [0.05, 0, 0.5], [0, 0, 1.2], [0.4, 0, 1.3]]))
    assert d[0] == pytest.approx(0.2) and d[1] < 0 and d[2] == pytest.approx(0.2)
    assert d[3] == pytest.approx(np.hypot(0.3, 0.3))


def test_grasp_plan_geometry():
    G = np.array([0.55, 0.15, 0.5])
    p = plan_grasp(G)
    assert abs(p.axis[2]) < 1e-12 and np.allclose(p.axis[:2], G[:2] / np.linalg.norm(G[:2]))
    assert np.allclose(p.T_grasp[:3, 2], p.axis)  # TCP z along the approach
    assert abs(p.T_grasp[2, 1]) < 1e-12  # fingers close horizontally
    assert g.is_rigid(p.T_grasp) and g.is_rigid(p.T_detach)
    assert np.linalg.norm(p.T_pregrasp[:3, 3] - (G - 0.15 * p.axis)) < 1e-12
    assert p.T_detach[2, 3] > G[2] and p.T_detach[:3, 3] @ p.axis < G @ p.axis
    with pytest.raises(ValueError, match="base axis"):
        plan_grasp(np.array([0.05, 0.0, 0.5]))


def test_keepout_refuses_the_hand_in_the_trunk(kin):
    ko = KeepOut([TRUNK], kin)
    fruit_near_trunk = plan_grasp(np.array([0.80, 0.0, 0.6]))
    ik = kin.ik(fruit_near_trunk.T_grasp, Q_HOME)
    assert ik.success
    with pytest.raises(KeepOutError, match="tree trunk"):
        ko.check_configuration(ik.q)
    ok = kin.ik(plan_grasp(np.array([0.5, 0.0, 0.6])).T_grasp, Q_HOME)
    ko.check_configuration(ok.q)  # a fruit in front of the tree: allowed
    with pytest.raises(KeepOutError, match="joint motion refused"):
        ko.check_joint_path(ok.q, ik.q)
    with pytest.raises(KeepOutError, match="linear path refused"):
        ko.check_tcp_path([fruit_near_trunk.T_grasp])
