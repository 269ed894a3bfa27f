"""Obstacle points from a depth frame: bark and other fruit kept, leaves and the target dropped."""

import numpy as np
import pytest

from localisation import geometry as g
from localisation.obstacles import (
    ObstacleConfig,
    Obstacles,
    leaf_colour_mask,
    obstacle_points,
    voxel_downsample,
)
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
    seen = obstacle_points(frame(BARK, 0.7), centre, 0.035)
    bark = seen.rigid
    assert len(bark) > 100 and len(seen.fruit) == 0
    assert np.allclose(bark[:, 2], 0.7)
    assert np.all(np.linalg.norm(bark - centre, axis=1) < ObstacleConfig().radius)
    leaves = obstacle_points(frame(LEAF, 0.7), centre, 0.035)
    assert len(leaves.rigid) == len(leaves.fruit) == 0


def test_the_fruit_itself_and_what_is_too_near_or_too_far_are_left_out():
    wall = 0.5
    on_wall = np.array([0.0, 0.0, wall])
    seen = obstacle_points(frame(ORANGE, wall), on_wall, 0.035)
    pts = seen.fruit
    assert len(pts) > 0 and len(seen.rigid) == 0  # another fruit's colour: a fruit ...
    assert np.all(np.linalg.norm(pts - on_wall, axis=1) > 0.035 + 0.015)  # ... but not this one
    near = obstacle_points(frame(BARK, 0.1), np.array([0, 0, 0.1]), 0.035)
    far = obstacle_points(frame(BARK, 0.5), np.array([0, 0, 2.0]), 0.035)
    assert len(near.rigid) == len(far.rigid) == 0


def test_points_are_in_the_base_frame_at_their_full_resolution_pixel():
    T = g.make_transform(g.rot_z(0.3) @ g.rot_x(2.5), [0.2, -0.1, 1.0])
    expect = g.transform_points(T, g.deproject(INTR, np.array([40.0, 30.0]), 0.6)[None])[0]
    pts = obstacle_points(frame(BARK, 0.6, T), expect, 0.0, ObstacleConfig(exclude_margin=-1)).rigid
    # pixel (40, 30) is on the stride-2 grid (float32 depth: micrometres)
    assert np.min(np.linalg.norm(pts - expect, axis=1)) < 1e-6
    assert len(pts) == len(np.unique(pts.round(9), axis=0))


def test_a_centre_that_is_not_a_point_is_refused():
    with pytest.raises(ValueError, match="finite 3-vector"):
        obstacle_points(frame(BARK, 0.6), np.array([np.nan, 0, 0]), 0.035)


def test_one_point_per_occupied_centimetre_cube():
    rng = np.random.default_rng(0)
    cube_a = rng.uniform(0.0, 0.01, (500, 3)) + [0.20, 0.0, 0.5]  # all in one 1 cm cube
    cube_b = rng.uniform(0.0, 0.01, (5, 3)) + [0.30, 0.0, 0.5]
    out = voxel_downsample(np.vstack([cube_a, cube_b]))
    assert len(out) == 2
    assert np.allclose(out[0], cube_a[0]) and np.allclose(out[1], cube_b[0])  # the first seen
    assert voxel_downsample(np.empty((0, 3))).shape == (0, 3)


def test_merged_obstacles_keep_their_kinds_one_point_per_cube():
    a = Obstacles(np.array([[0.001, 0.0, 0.5], [0.5, 0.0, 0.5]]), np.empty((0, 3)))
    b = Obstacles(np.array([[0.002, 0.001, 0.501]]), np.array([[0.3, 0.0, 0.5]]))
    m = Obstacles.merge([a, b])
    assert len(m.rigid) == 2 and len(m.fruit) == 1  # the first two rigid points share a cube


def test_what_lies_near_another_estimate_of_the_fruit_is_the_fruit_too():
    wall = 0.5
    on_wall = np.array([0.0, 0.0, wall])
    off = on_wall + [0.04, 0.0, 0.0]  # a method's G 4 cm off the fruit
    alone = obstacle_points(frame(ORANGE, wall), off, 0.035).fruit
    both = obstacle_points(frame(ORANGE, wall), off, 0.035, also_fruit=[on_wall]).fruit
    assert np.any(np.linalg.norm(alone - on_wall, axis=1) < 0.05)  # the fruit, as its obstacle
    assert np.all(np.linalg.norm(both - on_wall, axis=1) > 0.05)
