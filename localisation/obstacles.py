"""What the hand must not run into, from what a camera sees: the tree near a fruit, and the
other fruit on it, as base-frame points.

A depth frame is back-projected (every ``stride``-th pixel) and expressed in the base frame with
the camera's calibrated pose; then

- pixels of a leaf's colour are dropped: leaves (and the green stem, which passes between the
  fingers) give way to a hand, and a planner that avoided every leaf would find no way in;
- points farther than ``radius`` from the fruit are dropped (the hand's paths stay near it);
- points within the fruit's radius plus ``exclude_margin`` of its centre (or of another
  estimate of it) are dropped: they are the fruit the hand is to grasp.

What is left — bark and branches, which stop a hand, and other fruit, which a hand knocks off —
is what :mod:`robot.safety.clearance` checks the hand's paths against, one point per centimetre cube
(:func:`voxel_downsample`). Only what the camera sees counts: a branch hidden behind a leaf is
not there for the planner.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from localisation import geometry as g
from localisation.surface.points import fruit_colour_mask
from localisation.types import RGBDFrame


@dataclass(frozen=True)
class ObstacleConfig:
    """Attributes (metres unless stated):
    stride: every how many pixels, in both directions, a point is taken.
    radius: points this far from the fruit's centre and beyond are left out.
    exclude_margin: points within the fruit's radius plus this are the fruit itself.
    min_depth: nearer points are left out (the hand's own fingers, seen by the arm camera).
    leaf_hue_deg: a leaf-coloured pixel's hue lies in this range (green)...
    leaf_min_saturation: ...and its saturation is at least this.
    """

    stride: int = 2
    radius: float = 0.35
    exclude_margin: float = 0.015
    min_depth: float = 0.12
    leaf_hue_deg: tuple[float, float] = (65.0, 180.0)
    leaf_min_saturation: float = 0.2


def leaf_colour_mask(rgb: np.ndarray, config: ObstacleConfig = ObstacleConfig()) -> np.ndarray:
    """Which pixels of a ``uint8 (..., 3)`` RGB image have a leaf's colour: a green hue, and
    saturated enough that it is not grey bark in shadow."""
    c = rgb.astype(np.float32) / 255.0
    r, gr, b = c[..., 0], c[..., 1], c[..., 2]
    hi, lo = c.max(axis=-1), c.min(axis=-1)
    chroma = np.maximum(hi - lo, 1e-6)
    hue = np.where(
        hi == r,
        60.0 * ((gr - b) / chroma % 6.0),
        np.where(hi == gr, 60.0 * ((b - r) / chroma + 2.0), 60.0 * ((r - gr) / chroma + 4.0)),
    )
    lo_hue, hi_hue = config.leaf_hue_deg
    return (
        (hue >= lo_hue)
        & (hue <= hi_hue)
        & (hi - lo >= config.leaf_min_saturation * np.maximum(hi, 1e-6))
    )


@dataclass(frozen=True)
class Obstacles:
    """Base-frame ``(N, 3)`` points of what the hand must keep clear of: ``rigid`` (bark,
    branches: they stop the hand) and ``fruit`` (other fruit: they swing away, or fall)."""

    rigid: np.ndarray
    fruit: np.ndarray

    @staticmethod
    def merge(parts: list[Obstacles], voxel: float = 0.01) -> Obstacles:
        """All of ``parts``, one point per occupied cube of ``voxel`` in each kind."""
        return Obstacles(
            voxel_downsample(np.concatenate([o.rigid for o in parts]), voxel),
            voxel_downsample(np.concatenate([o.fruit for o in parts]), voxel),
        )


def obstacle_points(
    frame: RGBDFrame,
    centre: np.ndarray,
    fruit_radius: float,
    config: ObstacleConfig = ObstacleConfig(),
    also_fruit: Sequence[np.ndarray] = (),
) -> Obstacles:
    """What ``frame`` sees near the fruit at ``centre`` (base frame) that is neither a leaf
    nor that fruit, told apart by colour (:func:`~localisation.surface.points.fruit_colour_mask`);
    see the module docstring. ``also_fruit`` are more estimates of the fruit's centre (e.g. the
    rough one from a surface point): what lies near any of them is the fruit too, so that a
    poor estimate does not make the fruit its own obstacle."""
    centre = np.asarray(centre, dtype=np.float64)
    if centre.shape != (3,) or not np.all(np.isfinite(centre)):
        raise ValueError(f"centre must be a finite 3-vector, got {centre!r}")
    centres = np.vstack([centre, *(np.asarray(c, dtype=np.float64) for c in also_fruit)])
    s = config.stride
    depth = frame.depth[::s, ::s]
    colour = frame.color[::s, ::s]
    keep = (depth > config.min_depth) & ~leaf_colour_mask(colour, config)
    p_cam = g.depth_to_points(frame.intrinsics, frame.depth, stride=s)[keep]
    p = g.transform_points(frame.T_base_cam, p_cam)
    d = np.linalg.norm(p[:, None, :] - centres[None], axis=2)  # (N, centres)
    near = (d[:, 0] < config.radius) & np.all(d > fruit_radius + config.exclude_margin, axis=1)
    is_fruit = fruit_colour_mask(colour[keep])
    return Obstacles(p[near & ~is_fruit], p[near & is_fruit])


def voxel_downsample(points: np.ndarray, size: float = 0.01) -> np.ndarray:
    """One point per occupied cube of ``size`` (the first one seen): what the points occupy,
    with a far-off camera's and a near one's counted alike, and fewer of them to check."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    _, first = np.unique(np.floor(points / size).astype(np.int64), axis=0, return_index=True)
    return points[np.sort(first)]
