"""The rerun recording without a cell: a session fed from made-up snapshots, robot samples
and events, then `rerun rrd verify` and rerun's own reader on the file — entity paths of the
scheme, the timelines, the blueprint — and a recording cut off without close() is readable."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from app.views import names as N
from app.views.recording import SessionRecording, event_text
from app.views.rerun_log import CAPTURE_TIME, PERCEPTION_SEQ, ROBOT_TIME, Recorder, session_file
from app.views.snapshot import SceneSources, TruthFeed
from robot.kinematics import FR3Kinematics
from tests.fixtures import scene_fakes
from tests.fixtures.recordings import contents, verify

METHODS = ["analytical", "sphere_fit", "shape_fit"]


def record_session(path: Path, *, close: bool = True) -> SessionRecording:
    state = {"snap": scene_fakes.snapshot(1, METHODS), "t": 0.0}
    sources = SceneSources(
        robot=lambda: {"q": scene_fakes.Q + 0.1 * np.sin(state["t"]), "time_s": state["t"]},
        snapshot=lambda: state["snap"],
        methods=lambda: METHODS,
        truth=TruthFeed(scene_fakes.truth),
    )
    s = SessionRecording(Recorder(path), FR3Kinematics(), sources, image_hz=100, depth_hz=100)
    for i in range(5):
        state["t"] = 0.04 * (i + 1)
        state["snap"] = scene_fakes.snapshot(i + 1, METHODS, fruits=2 if i < 3 else 1)
        if i == 1:
            s.on_event("harvest.state", {"state": "planning"})
            T = np.eye(4).tolist()
            s.on_event("harvest.plan", {"G": [0.5, 0, 0.5], "T_pregrasp": T, "T_grasp": T})
            s.on_event(
                "harvest.attempt",
                {"method": "sphere_fit", "outcome": "picked", "g": [0.5, 0, 0.5], "detail": ""},
            )
        s.sample()
        time.sleep(0.01)
    s.recorder.flush()
    if close:
        s.stop()
    return s


def test_session_file_is_a_plain_name_in_the_folder(tmp_path):
    p = session_file(tmp_path, 7)
    assert p.parent == tmp_path and p.name.endswith("-session7.rrd")


def test_a_recorded_session_verifies_and_reads_back_with_every_path(tmp_path):
    path = tmp_path / "session.rrd"
    record_session(path)
    r = verify(path)
    assert r.returncode == 0, r.stdout + r.stderr
    entities, timelines = contents(path)
    assert {CAPTURE_TIME, PERCEPTION_SEQ, ROBOT_TIME} <= timelines
    want = {
        N.camera("fix"),
        N.camera_image("fix"),
        N.camera_rgb("fix"),
        N.camera_depth("fix"),
        N.camera_detections("fix"),
        N.camera("eih"),
        N.camera_rgb("eih"),
        *(N.robot_link(f"link{i}") for i in range(8)),
        N.robot_link("hand"),
        N.TCP,
        N.PREGRASP,
        N.GRASP,
        N.HARVEST_LOG,
        N.joint_series(0),
        N.joint_series(6),
        N.timing_series("detect"),
    }
    for f in (0, 1):
        want |= {
            N.fruit_surface(f, "fix"),
            N.fruit_surface(f, "eih"),
            N.fruit_cloud(f, "fix"),
            N.fruit_truth(f),
            *(N.fruit_g(f, m) for m in METHODS),
            N.fruit_g_region(f, "shape_fit"),  # the one method with a covariance
        }
    missing = want - entities
    assert not missing, sorted(missing)
    assert N.fruit_g(0, "eye_in_hand") not in entities  # it did not locate the fruit
    assert N.fruit_g_region(0, "sphere_fit") not in entities  # it gives no covariance


def test_the_file_carries_the_blueprint_with_the_3d_and_both_camera_views(tmp_path):
    from rerun.chunk import RrdReader

    path = tmp_path / "session.rrd"
    record_session(path)
    reader = RrdReader(path)
    assert reader.recordings() and reader.blueprints()
    text = " ".join(
        str(chunk.to_record_batch()) for chunk in reader.stream(store=reader.blueprints()[0])
    )
    for origin in (N.WORLD, N.camera_image("fix"), N.camera_image("eih")):
        assert origin in text, origin
    assert "cell (3D)" in text and "fixed camera" in text and "eye-in-hand camera" in text


def test_the_harvest_log_says_what_happened():
    text, level = event_text(
        "harvest.attempt",
        {
            "method": "sphere_fit",
            "outcome": "missed_grasp",
            "g": [0.5, 0.0, 0.5],
            "detail": "closed to 2 mm",
        },
    )
    assert "sphere_fit: missed_grasp at G = [500, 0, 500] mm (closed to 2 mm)" in text
    assert level == "WARN"
    assert event_text("harvest.stop", {"from_state": "approaching"})[0].startswith("EMERGENCY")


def test_a_recording_flushed_but_never_closed_is_readable(tmp_path):
    """What a crash leaves: the data flushed so far, without the file's footer."""
    path = tmp_path / "cut.rrd"
    s = record_session(path, close=False)
    copy = tmp_path / "copy.rrd"
    shutil.copyfile(path, copy)  # the file as it is on disk now
    entities, _ = contents(copy)
    assert N.camera_rgb("fix") in entities and N.joint_series(0) in entities
    s.stop()


@pytest.mark.parametrize("key", ["fix", "eih"])
def test_camera_names_are_the_scheme(key):
    assert N.camera_rgb(key).startswith(N.camera_image(key) + "/")
    with pytest.raises(ValueError, match="unknown camera"):
        N.camera("side")
