"""The harvest loop's settings: forces, dynamics factors, tolerances and the timing of each
phase (what an attempt waits for, and for how long), in SI units."""

from __future__ import annotations

from dataclasses import dataclass

from localisation.observation import DEFAULT_RADIUS
from robot.safety.limits import HAND_MAX_WIDTH

TWIST_DEG = 35.0  # wrist twist about the approach axis when a straight pull does not detach
OPEN_WIDTH = 0.075  # m: a hand this wide (of 80 mm) clears a 70 mm orange; else open it first
RELEASED = 0.006  # m wider than it held the fruit: the fingers have let go of it
WIDTH_MARGIN = 0.002  # m a grasp of the variety's largest fruit may be wider than it


@dataclass(frozen=True)
class HarvestConfig:
    grasp_force: float = 40.0  # N
    transit_factor: float = 1.0  # franky dynamics factor for joint motions (FR3's limits)
    carry_factor: float = 1.0  # joint motions with a fruit in the hand
    # for the straight motions near the tree (of the FR3's 9 m/s², robot/arm/dynamics.py):
    # at 1.0 (up to 1.7 m/s) the hand knocked 3 of 27 fruit off before the grasp in a trial
    approach_factor: float = 0.8
    brushing_factor: float = 0.25  # for those of a plan that brushes another fruit: gently
    target_gate: float = 0.06  # m: the eye-in-hand fruit must be this near the target
    detach_tolerance: float = 0.01  # m the TCP may lag the pull target (else the stem held)
    approach_tolerance: float = 0.02  # m the hand may stop short of G (else it was blocked)
    grasp_ready: float = 0.002  # m from G: the hand closes, the arm still settling
    # the arm rests to about this before a view is captured; the capture then waits for a
    # frame exposed after it with the camera still to 0.2 mm while the frame came in
    # (robot/cameras/base.py, read_fresh)
    view_settle_rad: float = 3e-3
    release_settle_rad: float = 0.02  # the arm rests to about this before the hand lets go
    # the hand's turns over the bin (deg about the vertical) the carry chooses the quickest of
    # (app/harvest/release.py). Only the unturned one by default: with (0, ±30, ±60) the carry
    # was 0.4 s shorter, but the arm's later IK, seeded from there, put joints 5 and 7 at
    # their limits 4 times as often, and 2 of 27 carries were refused from a pull that ended
    # 2 mrad past joint 5's limit
    bin_yaws_deg: tuple[float, ...] = (0.0,)
    bin_clearance: float = 0.18  # m above the bin's rim for the release
    radius: float = DEFAULT_RADIUS
    observe: str = "approach"  # first view: "approach" (on the grasp axis) or "above"
    max_views: int = 3  # views an attempt looks from before it gives the target up as unseen
    # a G whose 95 % region reaches further than this (the open hand's margin either side of
    # the fruit) gets another view; one still further after every view is not attempted
    reach_another_view: float = 0.005  # m
    reach_refused: float = 0.010  # m
    max_width_ratio: float = 1.08  # a grasp wider than this × the nominal diameter holds more
    # the hand goes in opened to the fruit's fitted width plus this either side (G's 5 mm,
    # the approach's 2 mm tolerance and a millimetre of the size's own error), never wider
    # than the Franka Hand opens: 80 mm for a 70 mm orange as before, 66 mm for a 50 mm
    # mandarin, whose fingers then keep 7 mm more from the branches beside it
    preshape_margin: float = 0.008  # m
    defer_brushing: bool = True  # a fruit whose way in brushes another waits for the others

    def opening_for(self, size: float | None) -> float:
        """How wide (m) the hand opens to go in for a fruit whose largest semi-axis the
        localiser fitted as ``size`` (None: fully)."""
        if size is None or not size > 0.0:
            return HAND_MAX_WIDTH
        return float(min(HAND_MAX_WIDTH, 2.0 * (size + self.preshape_margin)))

    @classmethod
    def for_variety(cls, radius: float, largest: float | None = None) -> HarvestConfig:
        """The defaults for a variety of nominal ``radius`` (m) whose largest fruit's largest
        semi-axis is ``largest`` (m): a grasp that wide, with a 2 mm margin, is still that
        fruit alone, not a leaf or a second fruit between the fingers (never narrower than
        the default ``max_width_ratio``)."""
        ratio = cls.max_width_ratio
        if largest is not None:
            ratio = max(ratio, (largest + WIDTH_MARGIN) / radius)
        return cls(radius=radius, max_width_ratio=ratio)
