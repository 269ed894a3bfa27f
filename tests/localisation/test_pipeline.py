"""One perception cycle on two synthetic RGB-D frames of two oranges (exact depth, flat colour)."""

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from localisation.detection.colour import ColourDetector
from localisation.localisers import GEOMETRIC
from localisation.pipeline import perceive
from tests.fixtures.frames import EYES, FRUIT, R, frame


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


def test_side_by_side_every_other_fruit_is_localised_on_the_executor_in_order():
    class Where:
        name = "where"

        def __init__(self):
            self.threads = {}

        def locate(self, obs):
            self.threads[obs.fruit_id] = threading.current_thread().name
            return GEOMETRIC["sphere_fit"]().locate(obs)

    where = Where()
    frames = {cam: frame(cam) for cam in EYES}
    with ThreadPoolExecutor(1, thread_name_prefix="side") as executor:
        side = perceive(frames, ColourDetector(), [where], radius=R, executor=executor)
    assert [f.observation.fruit_id for f in side.fruits] == [0, 1]
    assert where.threads[0] == threading.current_thread().name
    assert where.threads[1].startswith("side")


def test_a_missing_camera_frame_leaves_the_fruit_seen_by_one_camera():
    with ThreadPoolExecutor(1) as executor:
        result = perceive(
            {"fix": frame("fix"), "eih": None}, ColourDetector(), radius=R, executor=executor
        )
    assert len(result.fruits) == 2 and not any(f.eih for f in result.fruits)
    assert result.detections["eih"] == []
