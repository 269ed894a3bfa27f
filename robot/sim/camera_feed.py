"""The rig's side of its cameras: the camera process (robot/sim/render_worker.py) started and
stopped, the physics' snapshots handed to it, and its frames received and served.

The rig (robot/sim/server.py) owns one :class:`CameraFeed`: the physics loop calls
:meth:`CameraFeed.snapshot` every few steps, the channel threads call
:meth:`CameraFeed.wait_frame`. A rig whose camera process does not start does not start either
(:meth:`CameraFeed.start` raises with the process's own reason).
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from localisation.types import Intrinsics
from robot.sim.render_worker import FrameSlots, StateBuffer, start_worker
from robot.sim.scenario import Scenario
from robot.sim.scene import CAMERAS

log = logging.getLogger(__name__)

CAMERA_START_TIMEOUT = 60.0  # s


@dataclass
class PublishedFrame:
    seq: int
    stamp: float
    color: np.ndarray
    depth: np.ndarray
    instances: np.ndarray | None = None
    labels: list[dict] | None = None
    q: list[float] | None = None  # the arm's joints (rad) in the snapshot it was rendered from


class CameraFeed:
    """Both simulated cameras, rendered in a process of their own from the physics' snapshots.

    Args:
        scenario: the world the camera process builds its own copy of.
        intrinsics: each camera's, by the rig's camera name.
        nq: the model's number of joint positions (the snapshot's size).
        on_frame: called with the camera's name for each frame received (the rig's rates).
    """

    def __init__(
        self,
        scenario: Scenario,
        intrinsics: dict[str, Intrinsics],
        nq: int,
        on_frame: Callable[[str], None],
    ):
        self.scenario, self.intrinsics, self.nq, self._on_frame = scenario, intrinsics, nq, on_frame
        self.alive = False
        self.stopping = False
        self._latest: dict[str, tuple | None] = dict.fromkeys(CAMERAS)
        self._cond = threading.Condition()
        self._labels_wanted = dict.fromkeys(CAMERAS, 0)
        self._pipe_lock = threading.Lock()

    def start(self, qpos: np.ndarray, sim_time: float) -> None:
        """Start the camera process with the first snapshot; raises RuntimeError with the
        cause when it does not come up (a rig without cameras must not say it is ready)."""
        self._proc, self._pipe, self._state_shm, self._frames_shm = start_worker(
            self.scenario, self.nq
        )
        self._state = StateBuffer(self._state_shm, self.nq)
        self._slots = FrameSlots(self._frames_shm, self.intrinsics)
        self.snapshot(qpos, sim_time)
        self._ready = threading.Event()
        self._failure: str | None = None
        threading.Thread(target=self._receive, name="rig-frames", daemon=True).start()
        started = self._ready.wait(CAMERA_START_TIMEOUT)
        if started and self.alive:
            return
        self._proc.join(timeout=5)
        why = self._failure or (
            f"exit code {self._proc.exitcode}"
            if started
            else f"it did not start within {CAMERA_START_TIMEOUT:.0f} s"
        )
        self.stop()
        gl, display = os.environ.get("MUJOCO_GL", ""), os.environ.get("DISPLAY", "")
        hint = "" if gl == "egl" else "; without a display, unset MUJOCO_GL or set it to egl"
        raise RuntimeError(
            f"the camera process failed to start: {why} "
            f"(MUJOCO_GL={gl!r}, DISPLAY={display!r}{hint})"
        )

    def stop(self) -> None:
        self.stopping = True
        with self._pipe_lock, contextlib.suppress(OSError):
            self._pipe.send(("stop",))
        self._proc.join(timeout=5)
        if self._proc.is_alive():
            self._proc.terminate()
        for shm in (self._state_shm, self._frames_shm):
            shm.close()
            shm.unlink()

    def snapshot(self, qpos: np.ndarray, sim_time: float) -> None:
        """The joint positions the cameras render next (the physics' lock held)."""
        self._state.write(qpos, sim_time)

    def wait_frame(self, cam: str, after: int, timeout: float, labels: bool) -> PublishedFrame:
        """The newest frame of ``cam`` after seq ``after`` (with its instance labels if asked),
        waiting up to ``timeout`` s; TimeoutError if none comes."""
        if cam not in CAMERAS:
            raise ValueError(f"unknown camera {cam!r}; cameras: {', '.join(CAMERAS)}")
        end = time.monotonic() + timeout
        if labels:
            self._want_labels(cam, +1)
        try:
            while True:
                with self._cond:
                    latest = self._latest[cam]
                    if latest is None or latest[0] <= after or (labels and latest[2] is None):
                        left = end - time.monotonic()
                        if left <= 0 or not self.alive:
                            why = "" if self.alive else " (the camera process is down)"
                            raise TimeoutError(f"no new {cam} frame within {timeout:.1f} s{why}")
                        self._cond.wait(left)
                        continue
                seq, stamp, lab, q = latest
                data = self._slots.read(cam, seq)
                if data is not None:
                    return PublishedFrame(
                        seq,
                        stamp,
                        data["color"],
                        data["depth"],
                        data["instances"] if lab is not None else None,
                        lab,
                        q,
                    )
                after = seq - 1  # overwritten while copying: take the next one
        finally:
            if labels:
                self._want_labels(cam, -1)

    def _receive(self) -> None:
        while True:
            try:
                kind, cam, seq, payload = self._pipe.recv()
            except (EOFError, OSError):
                if self.alive and not self.stopping:
                    log.error("the camera process stopped (exit code %s)", self._proc.exitcode)
                self.alive = False
                self._ready.set()
                with self._cond:
                    self._cond.notify_all()
                return
            if kind == "ready":
                self.alive = True
                self._ready.set()
                log.info("camera process ready")
                continue
            if kind == "failed":  # then the process exits, and the pipe ends
                self._failure = payload
                continue
            stamp, labels, q = payload
            with self._cond:
                self._latest[cam] = (seq, stamp, labels, q)
                self._on_frame(cam)
                self._cond.notify_all()

    def _want_labels(self, cam: str, delta: int) -> None:
        with self._pipe_lock:
            before = self._labels_wanted[cam]
            self._labels_wanted[cam] += delta
            if (before > 0) != (self._labels_wanted[cam] > 0):
                self._pipe.send(("labels", cam, self._labels_wanted[cam] > 0))
