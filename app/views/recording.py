"""Recording a session: a thread that feeds a :class:`~app.views.rerun_log.Recorder` from what the
service (or a command) already has, so recording never slows the loops.

- :class:`SessionRecording` (the service, and any command with a cell): joints and link poses at
  ``hz`` from the telemetry's robot view while the arm moves (at rest, once a second:
  :class:`~app.views.snapshot.RobotDeadband`), each new perception snapshot (camera poses,
  colour and boxes and the fruit clouds at most ``image_hz``, depth at most ``depth_hz``,
  fruits, G, truth, timings), and every event (harvest state, plans, attempts, stops) as it
  happens. Flushed every second; the disk rules of :mod:`app.views.quota` hold (a cap per
  file, a cap for the folder, an age limit, a free-space minimum), and its thread is
  supervised (:mod:`app.service.supervisor`).
- a command's recording is :mod:`app.views.command_recording`'s.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from app.service.supervisor import ErrorLog, Supervised, describe
from app.views import names as N
from app.views.quota import Quota, free_bytes, low_disk, prune
from app.views.rerun_log import Recorder
from app.views.snapshot import RobotDeadband, SceneSources, cameras_of, fruits_of, match_truth
from robot.visual import arm_poses

if TYPE_CHECKING:  # for annotations: the perception loop loads the detector, kinematics pinocchio
    from app.service.perception import PerceptionSnapshot
    from robot.kinematics import FR3Kinematics

log = logging.getLogger(__name__)

FLUSH_EVERY_S = 1.0
PRUNE_EVERY_S = 60.0
FULL_BELOW_BYTES = 1_000_000  # a flush failing with less free than this: the disk is full


def event_text(kind: str, data: dict | None) -> tuple[str, str]:
    """``(text, level)`` of an event for the harvest log."""
    d = data or {}
    if kind == "harvest.state":
        return f"state: {d.get('state')}", "DEBUG"
    if kind == "harvest.attempt":
        g = d.get("g")
        where = f" at G = {np.round(np.multiply(g, 1e3)).astype(int).tolist()} mm" if g else ""
        cycle = d.get("cycle_time_s")
        took = f", cycle {cycle:.1f} s" if cycle else ""
        why = f" ({d['detail']})" if d.get("detail") else ""
        level = "INFO" if d.get("outcome") == "picked" else "WARN"
        return f"attempt with {d.get('method')}: {d.get('outcome')}{where}{took}{why}", level
    if kind == "harvest.plan":
        g = np.round(np.multiply(d.get("G", [0, 0, 0]), 1e3)).astype(int).tolist()
        return f"plan: grasp at G = {g} mm", "INFO"
    if kind in ("harvest.stop", "arm.stopped"):
        return f"EMERGENCY STOP {json.dumps(d, default=str)}", "WARN"
    level = "ERROR" if "error" in kind or "failed" in kind else "INFO"
    return f"{kind} {json.dumps(d, default=str)}", level


class SessionRecording:
    """See the module docstring. Call :meth:`on_event` from the event bus (a listener).

    Args:
        recorder: an open :class:`Recorder`, or the path of the file to open in :meth:`start`
            (after the quota's checks: a disk short of space opens nothing).
        quota: the disk rules (:mod:`app.views.quota`): past recordings are pruned when it
            starts and every PRUNE_EVERY_S; a file over ``file_max_bytes`` is closed and the
            session goes on in ``<name>-part<n>.rrd``; free space below ``min_free_bytes``
            (checked each flush) stops the recording, closed whole. :attr:`stopped` says why.
    """

    def __init__(
        self,
        recorder: Recorder | Path,
        kinematics: FR3Kinematics,
        sources: SceneSources,
        *,
        hz: float = 25.0,
        image_hz: float = 2.0,
        depth_hz: float = 0.1,
        quota: Quota | None = None,
        name: str = "serve",
    ):
        self.recorder = recorder if isinstance(recorder, Recorder) else None
        self._first = self.recorder.path if self.recorder else Path(recorder)
        self._path, self.part, self.name = self._first, 1, name
        self.kin, self.sources = kinematics, sources
        self.quota = quota or Quota()
        self.period = 1.0 / hz
        self.image_period = 1.0 / image_hz if image_hz > 0 else np.inf
        self.depth_period = 1.0 / depth_hz if depth_hz > 0 else np.inf
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self.thread = Supervised("recorder", self._run)
        self.failures = ErrorLog(log, "recording a sample failed")
        self.stopped: str | None = None  # why the recording stopped before the session ended
        self._robot_t: float | None = None
        self._robot_moved = RobotDeadband()
        self._seq: int | None = None
        self._reset_rates()
        self._pruned_at = time.monotonic()
        self.samples = 0

    @property
    def path(self) -> Path:
        """The file being written (the last one, once stopped)."""
        return self._path

    @property
    def folder(self) -> Path:
        return self._path.parent

    def problem(self) -> str | None:
        """What ``/health`` should say about the recording, or None."""
        if self.stopped is not None:
            return f"recording stopped: {self.stopped}"
        return self.thread.problem()

    def start(self) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        prune(self.folder, self.quota, keep=[self._path])
        self._pruned_at = time.monotonic()
        why = low_disk(self.folder, self.quota)
        if why is not None:
            self._end(why, close=False)
            return
        if self.recorder is None:
            self.recorder = Recorder(self._path, name=self.name)
        self.thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        if not self.thread.stop(timeout) or self.recorder is None:
            return  # still writing (stuck in rerun): leave the recorder to it
        try:
            self.sample()  # what came in since the last tick
        except Exception as e:
            self.failures.report(e)
        self._close()

    def on_event(self, kind: str, data: object) -> None:
        if self.recorder is not None:
            self._events.put((time.time(), kind, data))

    def _run(self, stop: threading.Event) -> None:
        if self.recorder is None:  # a restart after a new part failed to open
            self.recorder = Recorder(self._path, name=self.name)
        flushed = time.monotonic()
        while not stop.wait(self.period):
            try:
                self.sample()
            except Exception as e:  # logged; recording goes on with the next sample
                self.failures.report(e)
            if time.monotonic() - flushed >= FLUSH_EVERY_S:
                flushed = time.monotonic()
                if not (self._within_quota() and self._flush()):
                    return

    def _flush(self) -> bool:
        """Flush; False when a full disk stopped the recording (any other failure raises: the
        supervisor restarts the loop)."""
        try:
            self.recorder.flush()
        except Exception:  # a full disk times rerun's flush out: say so, and stop
            free = free_bytes(self.folder)
            if free < max(self.quota.min_free_bytes, FULL_BELOW_BYTES):
                self._end(f"the disk is full ({free / 1e6:.1f} MB free); the file may be cut")
                return False
            raise
        return True

    def _within_quota(self) -> bool:
        """Stop for the disk, go on in a new file, prune: False when the recording stopped."""
        why = low_disk(self.folder, self.quota)
        if why is not None:
            self._end(why)
            return False
        cap = self.quota.file_max_bytes
        if cap is not None and self._size() >= cap:
            self._next_part()
        if time.monotonic() - self._pruned_at >= PRUNE_EVERY_S:
            self._pruned_at = time.monotonic()
            prune(self.folder, self.quota, keep=[self._path])
        return True

    def _size(self) -> int:
        try:
            return self._path.stat().st_size
        except OSError:
            return 0

    def _next_part(self) -> None:
        self._close()
        self.part += 1
        self._path = self._first.with_name(f"{self._first.stem}-part{self.part}.rrd")
        log.info("the recording reached its cap: the session goes on in %s", self._path.name)
        self.recorder = None  # until it opens (a failure here restarts the loop, which opens it)
        self.recorder = Recorder(self._path, name=self.name)
        self._reset_rates()  # the new file gets its own first images and depth
        prune(self.folder, self.quota, keep=[self._path])

    def _end(self, why: str, *, close: bool = True) -> None:
        self.stopped = why
        log.error("recording stopped: %s (the service goes on; %s)", why, self._path.name)
        if close:
            self._close()
        self.recorder = None

    def _close(self) -> None:
        try:
            self.recorder.close()
        except Exception as e:
            log.error("closing the recording %s failed: %s", self._path.name, describe(e))

    def _reset_rates(self) -> None:
        self._image_at = {k: -np.inf for k in N.CAMERA_KEYS}
        self._depth_at = {k: -np.inf for k in N.CAMERA_KEYS}

    def sample(self) -> None:
        """Log what is new since the last call."""
        rec = self.recorder
        robot = self.sources.robot()
        if robot is not None and robot.get("time_s") != self._robot_t:
            self._robot_t = robot.get("time_s")
            q, width = np.asarray(robot["q"], dtype=np.float64), robot.get("gripper_width")
            if self._robot_moved.moved(q, width):  # an arm at rest: once a second
                rec.at(time.time(), robot_time=self._robot_t)
                rec.robot(arm_poses(self.kin, q, width), q, self.kin.fk(q, "tcp"))
                self.samples += 1
        snap = self.sources.snapshot()
        if snap is not None and snap.seq != self._seq:
            self._seq = snap.seq
            self._snapshot(snap)
        while True:
            try:
                t, kind, data = self._events.get_nowait()
            except queue.Empty:
                break
            rec.at(t)
            text, level = event_text(kind, data)
            rec.text(text, level=level)
            if kind == "harvest.plan":
                rec.plan(data)

    def _snapshot(self, snap: PerceptionSnapshot) -> None:
        rec, t = self.recorder, snap.capture_started
        rec.at(t, seq=snap.seq)
        any_image = False
        for key, view in cameras_of(snap).items():
            image = t - self._image_at.get(key, -np.inf) >= self.image_period
            depth = t - self._depth_at.get(key, -np.inf) >= self.depth_period
            rec.camera(view, image=image, depth=depth)
            if image:
                self._image_at[key] = t
                any_image = True
            if depth:
                self._depth_at[key] = t
        fruits = fruits_of(snap)
        truth = self.sources.truth
        matched = match_truth(fruits, truth.fruits()) if truth else {}
        rec.fruits(fruits, self.sources.methods(), matched, clouds=any_image)  # clouds: image rate
        rec.timings(snap.perception.timings_ms)
