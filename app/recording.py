"""Recording a session: a thread that feeds a :class:`~app.recorder.Recorder` from what the
service (or a command) already has, so recording never slows the loops.

- :class:`SessionRecording` (the service, and any command with a cell): joints and link poses at
  ``hz`` from the telemetry's robot view, each new perception snapshot (camera poses, colour and
  boxes and the fruit clouds at most ``image_hz``, depth at most ``depth_hz``, fruits, G,
  truth, timings), and every
  event (harvest state, plans, attempts, stops) as it happens. Flushed every second.
- :func:`record_command` (``collect``, ``trial``, ``calibrate``): the arm's joints, the rig's
  own cameras and truth over the rig channel, and the command's progress messages, into
  ``<recordings>/<command>-<time>.rrd``; the command's logic is untouched.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import logging
import queue
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from robot.visual import arm_poses

from . import scene_names as N
from .recorder import Recorder
from .scene_data import SceneSources, cameras_of, fruits_of, match_truth

log = logging.getLogger(__name__)

FLUSH_EVERY_S = 1.0


def event_text(kind: str, data) -> tuple[str, str]:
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
    """See the module docstring. Call :meth:`on_event` from the event bus (a listener)."""

    def __init__(
        self,
        recorder: Recorder,
        kinematics,
        sources: SceneSources,
        *,
        hz: float = 25.0,
        image_hz: float = 2.0,
        depth_hz: float = 0.1,
    ):
        self.recorder, self.kin, self.sources = recorder, kinematics, sources
        self.period = 1.0 / hz
        self.image_period = 1.0 / image_hz if image_hz > 0 else np.inf
        self.depth_period = 1.0 / depth_hz if depth_hz > 0 else np.inf
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._robot_t: float | None = None
        self._seq: int | None = None
        self._image_at = {k: -np.inf for k in N.CAMERA_KEYS}
        self._depth_at = {k: -np.inf for k in N.CAMERA_KEYS}
        self.samples = 0
        self.errors = 0

    @property
    def path(self) -> Path:
        return self.recorder.path

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self.sample()  # what came in since the last tick
        self.recorder.close()

    def on_event(self, kind: str, data) -> None:
        self._events.put((time.time(), kind, data))

    def _run(self) -> None:
        flushed = time.monotonic()
        while not self._stop.wait(self.period):
            try:
                self.sample()
            except Exception:  # logged; recording goes on with the next sample
                self.errors += 1
                if self.errors <= 3 or self.errors % 100 == 0:
                    log.exception("recording a sample failed (%d so far)", self.errors)
            if time.monotonic() - flushed >= FLUSH_EVERY_S:
                self.recorder.flush()
                flushed = time.monotonic()

    def sample(self) -> None:
        """Log what is new since the last call."""
        rec = self.recorder
        robot = self.sources.robot()
        if robot is not None and robot.get("time_s") != self._robot_t:
            self._robot_t = robot.get("time_s")
            q = np.asarray(robot["q"], dtype=np.float64)
            rec.at(time.time(), robot_time=self._robot_t)
            poses = arm_poses(self.kin, q, robot.get("gripper_width"))
            rec.robot(poses, q, self.kin.fk(q, "tcp"))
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

    def _snapshot(self, snap) -> None:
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


def command_file(folder: Path, command: str) -> Path:
    return Path(folder) / f"{dt.datetime.now(dt.UTC):%Y%m%dT%H%M%SZ}-{command}.rrd"


@contextlib.contextmanager
def record_command(
    command: str, host: str, port: int, folder: Path = Path("recordings"), *, image_hz: float = 2.0
) -> Iterator[Recorder]:
    """Record a command's run (see the module docstring): yields the recorder, whose
    :meth:`~app.recorder.Recorder.text` the command's progress messages can go to. The rig may
    start after this is entered (the command starts it); frames are taken once it answers."""
    from .rig_recording import RigSampler

    recorder = Recorder(command_file(folder, command), name=command)
    lock = threading.Lock()
    sampler = RigSampler(recorder, lock, host, port, image_hz=image_hz)
    sampler.start()
    try:
        yield _Locked(recorder, lock)
    finally:
        sampler.stop()
        recorder.close()


class _Locked:
    """The recorder as a command's thread sees it: text only, serialised with the sampler."""

    def __init__(self, recorder: Recorder, lock: threading.Lock):
        self._recorder, self._lock = recorder, lock
        self.path = recorder.path

    def text(self, text: str, *, level: str = "INFO") -> None:
        with self._lock:
            self._recorder.at(time.time())
            self._recorder.text(text, level=level, path=N.EVENTS_LOG)
