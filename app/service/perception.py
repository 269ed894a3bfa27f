"""The perception loop: a background thread that captures both cameras continuously, runs the
perception cycle (:func:`localisation.pipeline.perceive`) and keeps the newest result.

Readers never wait for it: :attr:`PerceptionLoop.latest` is one immutable snapshot, replaced
whole each cycle. Code that needs a result captured after some moment (the harvest controller,
once the arm has settled) calls :meth:`PerceptionLoop.wait_newer`. The loop is the cameras'
only reader while it runs; take frames from its snapshots, not from the cameras.
"""

from __future__ import annotations

import logging
import os
import statistics
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from app.service.supervisor import ErrorLog, Supervised
from localisation.detection.onnx import Detector
from localisation.localisers import Localiser, Located, Result
from localisation.observation import DEFAULT_RADIUS
from localisation.pipeline import CameraSight, FruitEstimate, Perception, perceive
from localisation.types import Detection, RGBDFrame
from localisation.uncertainty import reach_95
from robot.arm.base import ArmError
from robot.cameras import CameraError

log = logging.getLogger(__name__)

STALE_AFTER_S = 5.0  # no cycle for this long: perception counts as stalled
RATE_WINDOW_S = 5.0


def estimate_view(result: Result) -> dict:
    """A localiser's result as the API shows it: ``{"g": [x, y, z]}`` or ``{"error": why}``;
    a G with a covariance also has it (``covariance_mm2``) and its 95 % region's semi-axes."""
    if not isinstance(result, Located):
        return {"error": result.reason}
    return {"g": result.g.tolist(), **uncertainty_view(result.covariance)}


def uncertainty_view(covariance: np.ndarray | None) -> dict:
    """``{"covariance_mm2": 3×3, "reach_95_mm": r}`` for a covariance (m²), ``{}`` for None:
    ``reach_95_mm`` is the 95 % region's longest semi-axis."""
    if covariance is None:
        return {}
    cov = np.asarray(covariance, dtype=np.float64)
    return {
        "covariance_mm2": np.round(cov * 1e6, 6).tolist(),
        "reach_95_mm": round(reach_95(cov) * 1e3, 3),
    }


def fruit_view(k: int, fruit: FruitEstimate) -> dict:
    """One fruit as the API and telemetry show it: surface points (m, base frame), scores,
    boxes (pixels) and per method :func:`estimate_view`'s G (with its uncertainty) or reason."""

    def sight(
        s: CameraSight | None,
    ) -> tuple[list[float] | None, float | None, Detection | None]:
        if s is None:
            return None, None, None
        p = getattr(s.surface, "p_base", None)
        return (None if p is None else np.asarray(p).tolist()), s.detection.score, s.detection

    c_fix, score_fix, det_fix = sight(fruit.fix)
    c_eih, score_eih, det_eih = sight(fruit.eih)
    return {
        "id": k,
        "c_fix": c_fix,
        "c_eih": c_eih,
        "score_fix": score_fix,
        "score_eih": score_eih,
        "box_fix": list(det_fix.bbox_xyxy) if det_fix else None,
        "box_eih": list(det_eih.bbox_xyxy) if det_eih else None,
        "estimates": {name: estimate_view(r) for name, r in fruit.estimates.items()},
    }


@dataclass(frozen=True)
class PerceptionSnapshot:
    """One finished cycle. Times are wall-clock seconds (``time.time()``)."""

    seq: int
    capture_started: float
    finished: float
    frames: dict[str, RGBDFrame]
    perception: Perception
    capture_ms: float
    fruits: list[dict] = field(default_factory=list)  # fruit_view of each fruit


class RateMeter:
    """Events per second over the last few seconds."""

    def __init__(self, window_s: float = RATE_WINDOW_S):
        self.window_s = window_s
        self._t: deque[float] = deque()

    def tick(self, t: float | None = None) -> None:
        t = time.monotonic() if t is None else t
        self._t.append(t)
        while self._t and self._t[0] < t - self.window_s:
            self._t.popleft()

    @property
    def hz(self) -> float:
        t = list(self._t)
        if len(t) < 2 or time.monotonic() - t[-1] > self.window_s:
            return 0.0
        return (len(t) - 1) / (t[-1] - t[0])


class PerceptionLoop:
    """Capture → perceive, again and again, at most ``max_hz`` cycles a second.

    Args:
        cameras: ``{"fix": Camera, "eih": Camera}`` (connected).
        detector: the detector, used from this loop's threads only (onnxruntime sessions may run
            from two threads at once).
        localisers: called each cycle for the localisers to run (so newly trained ones count).
        max_hz: upper bound on the cycle rate (the cameras' rate bounds it too).
        parallel_cameras: run the two cameras' detections and surface points side by side (a
            second thread); by default when the machine has more than one core.
    """

    def __init__(
        self,
        cameras: dict,
        detector: Detector,
        localisers: Callable[[], Sequence[Localiser]],
        *,
        max_hz: float = 15.0,
        read_timeout: float = 2.0,
        radius: float = DEFAULT_RADIUS,
        parallel_cameras: bool | None = None,
    ):
        self.cameras, self.detector, self.localisers = cameras, detector, localisers
        if parallel_cameras is None:
            parallel_cameras = (os.cpu_count() or 1) > 1
        self.parallel_cameras = parallel_cameras
        self._executor: ThreadPoolExecutor | None = None
        self.radius = radius
        self.period = 1.0 / max_hz
        self.read_timeout = read_timeout
        self.latest: PerceptionSnapshot | None = None
        self.cycle_rate = RateMeter()
        self.camera_rate = {k: RateMeter() for k in cameras}
        self.last_frame_at: dict[str, float] = {}
        self.failures = ErrorLog(log, "perception failed")
        self._timings: deque[dict[str, float]] = deque(maxlen=50)
        self._new = threading.Condition()
        self.thread = Supervised("perception", self._run)
        self._stop = self.thread.stopping

    def start(self) -> None:
        if self.parallel_cameras:
            self._executor = ThreadPoolExecutor(1, thread_name_prefix="perception-eih")
        self.thread.start()
        log.info(
            "perception loop started (at most %.0f Hz, cameras %s)",
            1 / self.period,
            "side by side" if self.parallel_cameras else "in turn",
        )

    def stop(self, timeout: float = 5.0) -> None:
        self.thread.stop(timeout)
        if self._executor is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
        with self._new:
            self._new.notify_all()

    @property
    def running(self) -> bool:
        return self.thread.alive

    @property
    def last_error(self) -> str | None:
        return self.failures.last_error

    @property
    def stalled(self) -> bool:
        """No cycle finished within the last STALE_AFTER_S seconds."""
        s = self.latest
        return s is None or time.time() - s.finished > STALE_AFTER_S

    def wait_newer(self, after: float, timeout: float = 5.0) -> PerceptionSnapshot | None:
        """The first snapshot whose capture started after wall time ``after``, or None."""
        deadline = time.monotonic() + timeout
        with self._new:
            while True:
                s = self.latest
                if s is not None and s.capture_started > after:
                    return s
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set():
                    return None
                self._new.wait(left)

    def stats(self) -> dict:
        """Rates (Hz), median stage timings (ms) over the last 50 cycles, and errors."""
        timings = list(self._timings)
        keys = timings[0].keys() if timings else ()
        return {
            "running": self.running,
            "cycle_hz": round(self.cycle_rate.hz, 2),
            "camera_hz": {k: round(m.hz, 2) for k, m in self.camera_rate.items()},
            "timings_ms": {k: round(statistics.median(t[k] for t in timings), 3) for k in keys},
            "seq": self.latest.seq if self.latest else None,
            "errors": self.failures.errors,
            "last_error": self.failures.last_error,
            "last_error_at": self.failures.last_error_at,
        }

    def _run(self, stop: threading.Event) -> None:
        seq = self.latest.seq if self.latest else 0  # a restarted loop goes on counting
        while not stop.is_set():
            t_start = time.monotonic()
            try:
                snapshot = self._cycle(seq + 1)
            except Exception as e:  # a camera or the arm is down: keep trying, visibly
                # a camera or the arm going away is reported as such; anything else is a bug
                self.failures.report(e, trace=not isinstance(e, CameraError | ArmError))
                stop.wait(0.5)
                continue
            seq = snapshot.seq
            with self._new:
                self.latest = snapshot
                self._new.notify_all()
            stop.wait(max(0.0, self.period - (time.monotonic() - t_start)))
        log.info("perception loop stopped")

    def _cycle(self, seq: int) -> PerceptionSnapshot:
        started = time.time()
        t0 = time.perf_counter()
        frames = {}
        for key, cam in self.cameras.items():
            frames[key] = cam.read(timeout=self.read_timeout)
            self.camera_rate[key].tick()
            self.last_frame_at[key] = time.time()
        capture_ms = (time.perf_counter() - t0) * 1e3
        t1 = time.perf_counter()
        result = perceive(
            frames,
            self.detector,
            self.localisers(),
            radius=self.radius,
            executor=self._executor,
        )
        timings = {"capture": capture_ms, **result.timings_ms}
        timings["cycle"] = capture_ms + (time.perf_counter() - t1) * 1e3
        self._timings.append(timings)
        self.cycle_rate.tick()
        fruits = [fruit_view(k, f) for k, f in enumerate(result.fruits)]
        return PerceptionSnapshot(seq, started, time.time(), frames, result, capture_ms, fruits)
