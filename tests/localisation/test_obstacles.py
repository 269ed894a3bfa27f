"""Obstacle points from a depth frame: bark and other fruit kept, leaves and the target dropped."""

import numpy as np
import pytest

from localisation import geometry as g
from localisation.obstacles import ObstacleConfig, leaf_colour_mask, obstacle_points
from localisation.types import Intrinsics, RGBDFrame

BARK, LEAF, SHADED_LEAF, ORANGE = (110, 80, 55), (40, 150, 40), (10, 45, 12), (240, 120, 20)
INTR = Intrinsics(64, 48, 60.0, 60.0, 31.5, 23.5)


def frame(colour, depth, T=None) -> RGBDFrame:
    h, w = INTR.height, INTR.width
    c = np.empty((h, w, 3), np.uint8)
    c[:] = colour
    T = np.eye(4) if T is None else T
    return RGBDFrame(c, np.full((h, w), depth, np.float32), INTR, T, 0.0, "eih")


def test_leaf_colours_are_green_and_saturated_bark_and_fruit_are_not():
    rgb = np.array([[BARK, LEAF, SHADED_LEAF, ORANGE, (90, 90, 90)]], np.uint8)
    assert leaf_colour_mask(rgb).tolist() == [[False, True, True, False, False]]


def test_a_wall_of_bark_is_kept_a_wall_of_leaves_is_not():
    centre = np.array([0.0, 0.0, 0.5])  # a fruit 20 cm in front of the wall
    bark = obstacle_points(frame(BARK, 0.7), centre, 0.035)
    assert len(bark) > 100
    assert np.allclose(bark[:, 2], 0.7)
    assert np.all(np.linalg.norm(bark - centre, axis=1) < ObstacleConfig().radius)
    assert len(obstacle_points(frame(LEAF, 0.7), centre, 0.035)) == 0


def test_the_fruit_itself_and_what_is_too_near_or_too_far_are_left_out():
    wall = 0.5
    on_wall = np.array([0.0, 0.0, wall])
    pts = obstacle_points(frame(ORANGE, wall), on_wall, 0.035)
    assert len(pts) > 0  # another fruit's colour is an obstacle ...
    assert np.all(np.linalg.norm(pts - on_wall, axis=1) > 0.035 + 0.015)  # ... but not this one
    assert len(obstacle_points(frame(BARK, 0.1), np.array([0, 0, 0.1]), 0.035)) == 0  # too near
    assert len(obstacle_points(frame(BARK, 0.5), np.array([0, 0, 2.0]), 0.035)) == 0  # too far


def test_points_are_in_the_base_frame_at_their_full_resolution_pixel():
    T = g.make_transform(g.rot_z(0.3) @ g.rot_x(2.5), [0.2, -0.1, 1.0])
    expect = g.transform_points(T, g.deproject(INTR, np.array([40.0, 30.0]), 0.6)[None])[0]
    pts = obstacle_points(frame(BARK, 0.6, T), expect, 0.0, ObstacleConfig(exclude_margin=-1))
    # pixel (40, 30) is on the stride-2 grid (float32 depth: micrometres)
    assert np.min(np.linalg.norm(pts - expect, axis=1)) < 1e-6
    assert len(pts) == len(np.unique(pts.round(9), axis=0))


def test_a_centre_that_is_not_a_point_is_refused():
    with pytest.raises(ValueError, match="finite 3-vector"):
        obstacle_points(frame(BARK, 0.6), np.array([np.nan, 0, 0]), 0.035)
