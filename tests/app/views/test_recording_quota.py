"""The recordings' disk rules, broken on purpose: old recordings pruned oldest first and never
the current one; a small disk (a real tmpfs where it can be mounted) stops the recording
before it fills, with the reason stored, logged and in its problem, and the file verifies; a
disk filled to the last byte stops it too and nothing crashes; a file over its cap goes on in
a new one; a failing flush (rerun's own call, made to raise) restarts the recorder thread,
whose problem names the cause and clears once it works again."""

from __future__ import annotations

import logging
import os
import re
import time
from pathlib import Path

import pytest
import rerun

from app.service.settings import Settings
from app.views.quota import BUSY_S, Quota, prune
from app.views.recording import SessionRecording
from app.views.rerun_log import Recorder
from robot.kinematics import FR3Kinematics
from tests.fixtures.recordings import contents, live_sources, session, verify
from tests.fixtures.small_disk import small_disk

MB = 1_000_000


def wait_for(fn, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if fn():
            return
        time.sleep(0.05)
    pytest.fail(f"{what} within {timeout} s")


def past(folder: Path, name: str, size: int, age_s: float) -> Path:
    p = folder / name
    p.write_bytes(b"\0" * size)
    t = time.time() - age_s
    os.utime(p, (t, t))
    return p


def test_prune_deletes_the_oldest_past_recordings_first_and_never_the_current_one(tmp_path):
    current = past(tmp_path, "a-session1.rrd", MB, 5000)  # the oldest: a long session
    b, c, d = (
        past(tmp_path, f"{n}-session.rrd", MB, a)
        for n, a in (("b", 4000), ("c", 3000), ("d", 2000))
    )
    e = past(tmp_path, "e-collect.rrd", MB, 1000)
    busy = past(tmp_path, "f-trial.rrd", MB, 1)  # another process may be writing it
    notes = past(tmp_path, "notes.txt", 10 * MB, 9000)
    deleted = prune(tmp_path, Quota(total_max_bytes=3 * MB), keep=[current])
    assert deleted == [b, c, d]  # oldest first, until 3 MB are left
    assert current.exists() and e.exists() and busy.exists() and notes.exists()
    assert prune(tmp_path, Quota(total_max_bytes=1), keep=[current]) == [e]
    assert current.exists() and busy.exists()  # the current one, and one written just now


def test_prune_deletes_past_recordings_older_than_the_age_limit(tmp_path):
    old = past(tmp_path, "old.rrd", 10, 3 * 86400)
    current = past(tmp_path, "current.rrd", 10, 3 * 86400)
    young = past(tmp_path, "young.rrd", 10, BUSY_S + 10)
    assert prune(tmp_path, Quota(max_age_s=86400), keep=[current]) == [old]
    assert current.exists() and young.exists()
    assert prune(tmp_path, Quota(), keep=[]) == []  # no limits: nothing goes


def test_a_session_recording_prunes_past_ones_as_the_settings_say_when_it_starts(
    tmp_path, monkeypatch
):
    monkeypatch.setenv("PICKPOINT_RECORDINGS_MAX_BYTES", str(12 * MB))
    monkeypatch.setenv("PICKPOINT_RECORDINGS_MAX_AGE_DAYS", "30")
    settings = Settings(_env_file=None, rig="none", recordings_min_free_bytes=0)
    quota = Quota.of(settings)
    assert quota == Quota(2_000_000_000, 12 * MB, 30 * 86400.0, 0)
    ancient = past(tmp_path, "20240101T000000Z-session1.rrd", 10, 40 * 86400)
    older = past(tmp_path, "20250101T000000Z-session2.rrd", 7 * MB, 2 * 86400)
    newer = past(tmp_path, "20250102T000000Z-session3.rrd", 7 * MB, 86400)
    s = session(tmp_path / "20250103T000000Z-session4.rrd", quota)
    s.start()
    try:
        assert not ancient.exists() and not older.exists()  # too old; then over the cap
        assert newer.exists() and s.path.exists()
    finally:
        s.stop()


def test_a_small_disk_stops_the_recording_before_it_fills_and_the_file_verifies(
    tmp_path, monkeypatch, caplog
):
    with small_disk(tmp_path / "disk", 16, monkeypatch) as (folder, kind):
        path = folder / "session.rrd"
        s = session(path, Quota(min_free_bytes=10 * 2**20))
        with caplog.at_level(logging.ERROR, logger="app.views.recording"):
            s.start()
            wait_for(lambda: s.stopped is not None, 60, f"the recording to stop ({kind})")
        m = re.fullmatch(r"disk has (\d+\.\d) MB free, below the 10 MB minimum", s.stopped)
        assert m, s.stopped
        assert 6.0 < float(m.group(1)) < 10.5, s.stopped  # stopped with room left
        assert s.problem() == f"recording stopped: {s.stopped}"
        assert any(s.stopped in r.getMessage() for r in caplog.records)
        wait_for(lambda: not s.thread.alive, 5, "the thread to end")
        assert s.thread.state == "finished" and s.thread.problem() is None  # not a crash
        s.on_event("harvest.state", {"state": "idle"})  # events are let go, not queued
        assert s._events.empty()
        s.stop()
        r = verify(path)
        assert r.returncode == 0, kind + r.stdout + r.stderr
        entities, _ = contents(path)
        assert "world/fixed_cam/image/rgb" in entities


def test_a_disk_short_of_space_opens_no_recording(tmp_path, monkeypatch):
    with small_disk(tmp_path / "disk", 16, monkeypatch) as (folder, _):
        s = session(folder / "session.rrd", Quota(min_free_bytes=64 * 2**20))
        s.start()
        assert s.problem() == (
            f"recording stopped: disk has {16 * 2**20 / MB:.1f} MB free, below the 67 MB minimum"
        )
        assert not s.thread.alive and not list(folder.iterdir())
        s.stop()


# Run in a process of its own on a real full disk: there, rerun's file sink can block for ever
# in disconnect() and in rerun's own shutdown at exit (seen once in three full-suite runs),
# which would hang the test process. The child leaves with os._exit after reporting.
FULL_DISK_CHILD = """
import os, sys, time
from pathlib import Path
from app.views.quota import Quota
from tests.fixtures.recordings import session
s = session(Path(sys.argv[1]), Quota(), depth_hz=5.0)
s.start()
end = time.monotonic() + 90
while s.stopped is None and time.monotonic() < end:
    time.sleep(0.05)
print("STOPPED", s.stopped, flush=True)
print("PROBLEM", s.problem(), flush=True)
s.stop(timeout=10)
print("THREAD", s.thread.state, flush=True)
os._exit(0)
"""


def test_a_disk_filled_to_the_last_byte_stops_the_recording_and_nothing_crashes(
    tmp_path, monkeypatch
):
    """No free-space minimum: rerun's writes fail with ENOSPC and its flush times out."""
    import subprocess
    import sys

    with small_disk(tmp_path / "disk", 4, monkeypatch) as (folder, kind):
        path = folder / "session.rrd"
        if kind == "tmpfs":
            child = subprocess.run(
                [sys.executable, "-c", FULL_DISK_CHILD, str(path)],
                capture_output=True,
                text=True,
                timeout=180,
                cwd=Path(__file__).resolve().parents[3],
            )
            lines = dict(line.split(" ", 1) for line in child.stdout.splitlines() if " " in line)
            assert child.returncode == 0, child.stdout + child.stderr[-2000:]
            assert lines["STOPPED"].startswith("the disk is full"), child.stdout
            assert lines["PROBLEM"].startswith("recording stopped: the disk is full")
            print(f"recorder thread after stop(): {lines['THREAD']}")
            return
        monkeypatch.setattr(  # no tmpfs here: what rerun does on a full disk
            rerun.RecordingStream,
            "flush",
            lambda self, **kw: (_ for _ in ()).throw(RuntimeError("Flush timed out")),
        )
        s = session(path, Quota(), depth_hz=5.0)
        s.start()
        wait_for(lambda: s.stopped is not None, 90, f"the recording to stop ({kind})")
        assert s.stopped.startswith("the disk is full"), s.stopped
        assert s.problem().startswith("recording stopped: the disk is full")
        s.stop(timeout=60)
        assert s.thread.state == "finished"


def test_a_recording_over_its_cap_goes_on_in_a_new_file(tmp_path):
    path = tmp_path / "20250101T000000Z-session3.rrd"
    s = session(path, Quota(file_max_bytes=3 * MB))
    s.start()
    wait_for(lambda: s.part >= 2, 60, "a second part")
    s.stop()
    second = tmp_path / "20250101T000000Z-session3-part2.rrd"
    assert s.path.name.startswith(second.stem) and s.stopped is None and s.problem() is None
    assert path.stat().st_size >= 3 * MB
    for p in (path, second):
        r = verify(p)
        assert r.returncode == 0, p.name + r.stdout + r.stderr
        entities, _ = contents(p)
        assert "world/robot/link0" in entities  # each file has the arm's meshes


def test_a_failing_flush_restarts_the_recorder_thread_and_its_problem_clears(
    tmp_path, monkeypatch, caplog
):
    flush, calls = rerun.RecordingStream.flush, []

    def failing(self, **kw):
        calls.append(kw)
        if len(calls) <= 2:
            raise RuntimeError("Flush timed out - not all log messages were sent")
        return flush(self, **kw)

    monkeypatch.setattr(rerun.RecordingStream, "flush", failing)
    path = tmp_path / "session.rrd"
    s = SessionRecording(Recorder(path), FR3Kinematics(), live_sources(), hz=10.0)
    s.thread.healthy_after_s = 1.0
    try:
        with caplog.at_level(logging.ERROR, logger="app.service.supervisor"):
            s.start()
            wait_for(lambda: s.thread.state == "restarting", 10, "a restart")
            assert "recorder thread failed (RuntimeError: Flush timed out" in s.problem()
            wait_for(lambda: len(calls) >= 3, 20, "a flush that works")
        wait_for(lambda: s.problem() is None, 10, "the problem to clear")
        assert s.thread.restarts == 2 and s.thread.alive and s.stopped is None
        assert any(r.exc_info for r in caplog.records if "recorder thread" in r.getMessage())
    finally:
        s.stop()
    r = verify(path)
    assert r.returncode == 0, r.stdout + r.stderr
