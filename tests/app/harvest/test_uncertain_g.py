"""A G too uncertain for the open hand's margin gets another view before the grasp: the harvest
loop looks again, grasps at the surest G it saw, and refuses a G no view pinned down. (The
phases run on stand-ins for the arm, the cameras and the localiser: what is tested is the
decision, view by view.)"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from app.harvest.states import Abort, NotSeen, Outcome
from app.harvest.world import Sightings
from localisation.localisers import Located
from localisation.uncertainty import CHI2_3_95
from robot.kinematics import Q_HOME, FR3Kinematics
from tests.fixtures.phases import stand_in_phases

TARGET = np.array([0.5, 0.0, 0.6])


def sd_for_reach(reach_m: float) -> float:
    """The isotropic sd whose 95 % region reaches ``reach_m``."""
    return reach_m / np.sqrt(CHI2_3_95)


class _Arm:
    def __init__(self):
        self.moves: list[np.ndarray] = []
        self.keepout = SimpleNamespace(check_configuration=lambda q, why: None)

    def state(self):
        return SimpleNamespace(q=Q_HOME.copy())

    def move_joints(self, q, **kw):
        self.moves.append(np.asarray(q))

    def wait_settled(self, **kw):
        return True


class _Localiser:
    """G at the target, with the covariance of the view the fruit was seen from (None: the
    method gives none)."""

    cameras = ("fix", "eih")

    def __init__(self, reaches: list[float | None]):
        self.reaches = reaches

    def locate(self, obs):
        reach = self.reaches[obs]
        cov = None if reach is None else np.eye(3) * sd_for_reach(reach) ** 2
        return Located(TARGET + 0.001 * obs, "m", cov)


def phases_seeing(reaches: list[float | None], *, unseen: frozenset[int] = frozenset()):
    """Phases whose view ``i`` (0-based) sees the fruit (unless in ``unseen``), located with a
    95 % reach of ``reaches[i]``."""
    arm = _Arm()
    cell = SimpleNamespace(kinematics=FR3Kinematics())
    phases = stand_in_phases(cell, arm, localisers={"m": _Localiser(reaches)})
    phases._tree_now = Sightings
    phases.set_world = lambda *a: None

    def views(target, side_view):
        return [
            (lambda q, i=i: SimpleNamespace(q=Q_HOME + 0.01 * i, approach=(0.1 * i, 0.0)))
            for i in range(len(reaches))
        ]

    phases._views = views

    def find_in_view(target, method):
        i = len(arm.moves) - 1  # the view the arm moved to last
        if i in unseen:
            raise NotSeen(Outcome.NO_DETECTION, "no fruit at the target")
        return SimpleNamespace(observation=i)  # (the stand-in localiser reads the view)

    phases.find_in_view = find_in_view
    return phases, arm


def look(phases):
    return phases.look(TARGET, "m", False, lambda phase: None)


def test_a_sure_g_is_grasped_from_the_first_view():
    phases, arm = phases_seeing([0.002, 0.001, 0.001])
    _, result, views = look(phases)
    assert views == 1 and len(arm.moves) == 1
    assert np.allclose(result.g, TARGET)


def test_a_method_without_a_covariance_takes_the_first_view_that_sees_the_fruit():
    phases, arm = phases_seeing([None, None, None])
    assert look(phases)[2] == 1 and len(arm.moves) == 1


def test_a_too_uncertain_g_gets_another_view_and_the_grasp_is_on_its_axis():
    phases, arm = phases_seeing([0.008, 0.003, 0.001])
    _, result, views = look(phases)
    assert views == 2 and len(arm.moves) == 2  # looked again once, then sure enough
    assert np.allclose(result.g, TARGET + 0.001)  # the second view's G
    assert phases.view_approach == (0.1, 0.0)  # the grasp axis of the view it came from


def test_after_every_view_the_surest_g_seen_is_used():
    phases, arm = phases_seeing([0.009, 0.006, 0.008])
    _, result, views = look(phases)
    assert views == 3 and len(arm.moves) == 3
    assert np.allclose(result.g, TARGET + 0.001)  # the middle view's: 6 mm, the surest
    assert phases.view_approach == (0.1, 0.0)


class _Fusing(_Localiser):
    """A method that fits every view at once: its G from views i, j, … is that of the last with
    the reach it gives for the views together."""

    def __init__(self, reaches, together):
        super().__init__(reaches)
        self.together, self.calls = together, []

    def locate_views(self, views):
        self.calls.append(list(views))
        return Located(TARGET, "m", np.eye(3) * sd_for_reach(self.together[tuple(views)]) ** 2)


def test_a_method_that_can_fits_the_views_together():
    phases, _ = phases_seeing([0.008, 0.008, 0.008])
    fusing = _Fusing([0.008, 0.008, 0.008], {(0, 1): 0.004})
    phases.localisers = {"m": fusing}
    _, result, views = look(phases)
    assert fusing.calls == [[0, 1]]  # the first view alone, then both at once
    assert views == 2 and np.allclose(result.g, TARGET)


def test_a_view_that_does_not_see_the_fruit_is_passed_over():
    phases, _ = phases_seeing([0.008, 0.001, 0.001], unseen=frozenset({1}))
    _, result, views = look(phases)
    assert views == 3 and np.allclose(result.g, TARGET + 0.002)


def test_a_g_no_view_pins_down_is_not_attempted():
    phases, arm = phases_seeing([0.02, 0.03, 0.015])
    with pytest.raises(Abort) as e:
        look(phases)
    assert e.value.outcome is Outcome.NOT_LOCATED
    assert "15.0 mm off" in e.value.detail and len(arm.moves) == 3
