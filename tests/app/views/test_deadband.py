"""The robot deadband the scene and the recording share: a sample is drawn when the joints or
the hand moved past the band, or once a second at rest."""

from __future__ import annotations

import numpy as np

from app.views.snapshot import RobotDeadband

Q = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.785])


def test_the_first_sample_is_drawn_then_rest_waits_for_the_second():
    band = RobotDeadband(rad=1e-4, m=1e-4, every_s=1.0)
    assert band.moved(Q, 0.08, now=0.0)
    assert not band.moved(Q + 5e-5, 0.08, now=0.5)  # inside the band
    assert band.moved(Q, 0.08, now=1.0)  # a second at rest: drawn again


def test_a_joint_or_the_hand_past_the_band_is_drawn_at_once():
    band = RobotDeadband(rad=1e-4, m=1e-4, every_s=1.0)
    band.moved(Q, 0.08, now=0.0)
    q = Q.copy()
    q[6] += 2e-4
    assert band.moved(q, 0.08, now=0.01)
    assert not band.moved(q, 0.08, now=0.02)
    assert band.moved(q, 0.0795, now=0.03)  # the hand closing 0.5 mm
    assert band.moved(q, None, now=0.04)  # the hand's width no longer known


def test_drift_below_the_band_is_measured_from_the_last_drawn_sample():
    """Creeping 0.05 mrad a sample is drawn every other sample, not never."""
    band = RobotDeadband(rad=1e-4, m=1e-4, every_s=10.0)
    drawn = [band.moved(Q + k * 6e-5, 0.08, now=k * 0.01) for k in range(6)]
    assert drawn == [True, False, True, False, True, False]
