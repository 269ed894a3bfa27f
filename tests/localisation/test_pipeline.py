"""One perception cycle on two synthetic RGB-D frames of two oranges (exact depth, flat colour)."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from localisation import geometry as g
from localisation.detection.onnx import ColourDetector
from localisation.localisers import GEOMETRIC
from localisation.pipeline import perceive
from localisation.types import Intrinsics, RGBDFrame

K = Intrinsics(640, 480, 615.0, 615.0, 319.5, 239.5)
R = 0.035
FRUIT = [np.array([0.55, 0.05, 0.5]), np.array([0.58, -0.12, 0.56])]
EYES = {"fix": np.array([-0.15, 0.0, 1.15]), "eih": np.array([0.25, 0.02, 0.62])}
ORANGE, WALL = (242, 115, 13), (90, 90, 90)


def frame(cam: str) -> RGBDFrame:
    """What a camera at ``EYES[cam]`` looking at the first fruit sees: both spheres, a wall."""
    T = g.look_at(EYES[cam], FRUIT[0])
    v, u = np.mgrid[0 : K.height, 0 : K.width].astype(np.float64)
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    t = np.full(u.shape, np.inf)
    for centre in FRUIT:
        c = g.transform_points(g.invert(T), centre)
        b = rays @ c
        disc = b * b - (c @ c - R * R)
        t = np.minimum(t, np.where(disc > 0, b - np.sqrt(np.maximum(disc, 0)), np.inf))
    hit = np.isfinite(t)
    depth = np.where(hit, t * rays[..., 2], 2.5).astype(np.float32)
    color = np.where(hit[..., None], ORANGE, WALL).astype(np.uint8)
    return RGBDFrame(color, depth, K, T, 0.0, cam)


def test_a_cycle_finds_both_fruit_in_both_cameras_and_locates_them():
    frames = {cam: frame(cam) for cam in EYES}
    result = perceive(frames, ColourDetector(), [cls() for cls in GEOMETRIC.values()], radius=R)
    assert len(result.fruits) == 2 and all(f.fix and f.eih for f in result.fruits)
    for f in result.fruits:
        truth = min(FRUIT, key=lambda c: np.linalg.norm(c - f.observation.c_fix))
        assert np.linalg.norm(f.estimates["sphere_fit"].g - truth) < 1e-3
    assert {"detect_fix", "surface_eih", "cameras", "associate", "localise"} <= set(
        result.timings_ms
    )


def test_the_cameras_side_by_side_give_the_same_result_as_in_turn():
    frames = {cam: frame(cam) for cam in EYES}
    localisers = [cls() for cls in GEOMETRIC.values()]
    in_turn = perceive(frames, ColourDetector(), localisers, radius=R)
    with ThreadPoolExecutor(1) as executor:
        side = perceive(frames, ColourDetector(), localisers, radius=R, executor=executor)
    assert side.detections == in_turn.detections
    assert len(side.fruits) == len(in_turn.fruits) == 2
    for a, b in zip(side.fruits, in_turn.fruits, strict=True):
        assert a.estimates.keys() == b.estimates.keys()
        for name in a.estimates:
            np.testing.assert_array_equal(a.estimates[name].g, b.estimates[name].g)


def test_a_missing_camera_frame_leaves_the_fruit_seen_by_one_camera():
    with ThreadPoolExecutor(1) as executor:
        result = perceive(
            {"fix": frame("fix"), "eih": None}, ColourDetector(), radius=R, executor=executor
        )
    assert len(result.fruits) == 2 and not any(f.eih for f in result.fruits)
    assert result.detections["eih"] == []
