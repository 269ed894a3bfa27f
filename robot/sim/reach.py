"""Whether a scenario's fruit region lies where the FR3 can put its TCP on a fruit centre."""

from __future__ import annotations

import math

import numpy as np

from robot.kinematics import TCP_OFFSET
from robot.safety import limits

Vec3 = tuple[float, float, float]


def check_region_reachable(region_min: Vec3, region_max: Vec3) -> None:
    """Every corner of the fruit region must be reachable with the TCP at the fruit centre;
    a ValueError names ``fruit.region`` and the corner otherwise."""
    reach = limits.MAX_REACH + TCP_OFFSET - 0.05  # keep 5 cm from full stretch
    ws = limits.Workspace()
    for corner in _corners(region_min, region_max):
        r = float(np.linalg.norm(np.array(corner) - limits.SHOULDER))
        if r > reach:
            raise ValueError(
                f"fruit.region: corner {_fmt(corner)} m is {r:.3f} m from the shoulder, beyond the "
                f"FR3's reach to the fruit centre ({reach:.3f} m)"
            )
        for i, name in enumerate("xyz"):
            if not (ws.lower[i] <= corner[i] <= ws.upper[i]):
                raise ValueError(
                    f"fruit.region: corner {_fmt(corner)} m has {name} outside the workspace "
                    f"[{ws.lower[i]}, {ws.upper[i]}] m"
                )
        if math.hypot(corner[0], corner[1]) < 0.3:
            raise ValueError(
                f"fruit.region: corner {_fmt(corner)} m is within 0.3 m of the robot's base axis"
            )


def _corners(lo: Vec3, hi: Vec3) -> list[Vec3]:
    return [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]


def _fmt(p: Vec3) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in p) + ")"
