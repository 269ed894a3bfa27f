"""What the 3D scene and the recording show, taken out of a perception snapshot as plain arrays
(metres, base frame): the cameras (pose, intrinsics, images, boxes) and the fruits (surface
points, clouds, G per method and its 95 % region), and the simulator's truth matched to them.

Both :mod:`app.views.scene` (viser) and :mod:`app.views.rerun_log` (rerun) read these, so the two
show the same thing.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from localisation.localisers import Located
from localisation.types import Intrinsics
from localisation.uncertainty import region_95

if TYPE_CHECKING:  # for annotations: the perception loop's module loads the detector
    from app.service.perception import PerceptionSnapshot

log = logging.getLogger(__name__)

TRUTH_GATE_M = 0.06  # a true centre this near a fruit's estimate is that fruit's truth


@dataclass(frozen=True)
class CameraView:
    key: str  # "fix" | "eih"
    T_base_cam: np.ndarray | None  # 4×4 from the calibration (and FK); None: not known
    intrinsics: Intrinsics
    color: np.ndarray  # uint8 H×W×3 RGB
    depth: np.ndarray  # float32 H×W, m
    stamp: float  # capture time, s (wall clock)
    boxes: np.ndarray  # (N, 4) x0, y0, x1, y1, pixels
    labels: list[str]


@dataclass(frozen=True)
class FruitView:
    id: int
    surface: dict[str, np.ndarray] = field(default_factory=dict)  # camera key → C (3,)
    clouds: dict[str, np.ndarray] = field(default_factory=dict)  # camera key → (N, 3)
    g: dict[str, np.ndarray] = field(default_factory=dict)  # method → G (3,)
    # method → G's covariance (3, 3) m², for the methods that give one
    covariance: dict[str, np.ndarray] = field(default_factory=dict)

    def region_95(self, method: str) -> tuple[np.ndarray, np.ndarray] | None:
        """The 95 % region of ``method``'s G: ``(semi_axes (3,) m, axes (3, 3))``, or None."""
        cov = self.covariance.get(method)
        return None if cov is None else region_95(cov)

    @property
    def centre(self) -> np.ndarray | None:
        """A rough position: the mean of its G, else of its surface points."""
        pts = list(self.g.values()) or list(self.surface.values())
        return np.mean(pts, axis=0) if pts else None


def cameras_of(snap: PerceptionSnapshot) -> dict[str, CameraView]:
    """The snapshot's frames with their detections."""
    out = {}
    for key, frame in snap.frames.items():
        if frame is None:
            continue
        dets = snap.perception.detections.get(key, [])
        boxes = np.array([d.bbox_xyxy for d in dets], dtype=np.float64).reshape(-1, 4)
        labels = [f"{d.class_name} {d.score:.2f}" for d in dets]
        out[key] = CameraView(
            key=key,
            T_base_cam=np.asarray(frame.T_base_cam, dtype=np.float64),
            intrinsics=frame.intrinsics,
            color=frame.color,
            depth=frame.depth,
            stamp=snap.capture_started,
            boxes=boxes,
            labels=labels,
        )
    return out


def fruits_of(snap: PerceptionSnapshot) -> list[FruitView]:
    """Every fruit of the snapshot, with what each camera and each method made of it."""
    out = []
    for k, f in enumerate(snap.perception.fruits):
        surface, clouds = {}, {}
        for key in ("fix", "eih"):
            sight = getattr(f, key)
            s = getattr(sight, "surface", None)
            p = getattr(s, "p_base", None)
            if p is None:
                continue
            surface[key] = np.asarray(p, dtype=np.float64)
            cloud = getattr(s, "cloud_base", None)
            if cloud is not None and len(cloud):
                clouds[key] = np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
        located = {name: r for name, r in f.estimates.items() if isinstance(r, Located)}
        g = {name: np.asarray(r.g, dtype=np.float64) for name, r in located.items()}
        cov = {name: r.covariance for name, r in located.items() if r.covariance is not None}
        out.append(FruitView(k, surface, clouds, g, cov))
    return out


def match_truth(fruits: list[FruitView], truth: list[dict]) -> dict[int, np.ndarray]:
    """Each fruit's true centre: the nearest one within TRUTH_GATE_M of its rough position."""
    centres = [np.asarray(t["centre"], dtype=np.float64) for t in truth]
    out = {}
    for f in fruits:
        c = f.centre
        if c is None or not centres:
            continue
        d = [float(np.linalg.norm(t - c)) for t in centres]
        i = int(np.argmin(d))
        if d[i] < TRUTH_GATE_M:
            out[f.id] = centres[i]
    return out


@dataclass
class SceneSources:
    """What the 3D scene and the recorder read; every callable returns at once (None:
    nothing yet)."""

    robot: Callable[[], dict | None]  # the telemetry's robot view: "q" (rad), "time_s", ...
    snapshot: Callable[[], PerceptionSnapshot | None]  # the newest perception
    methods: Callable[[], list[str]]  # the enabled localisation methods
    truth: TruthFeed | None = None  # the simulated rig's motion capture (sim only)


class TruthFeed:
    """The simulator's motion-capture fruit, fetched at most every ``max_age_s`` (thread-safe).

    Args:
        fetch: returns ``Mocap.fruits()``-style dicts (``id``, ``centre``, ``radius``, …).
    """

    def __init__(self, fetch: Callable[[], list[dict]], *, max_age_s: float = 0.2):
        self._fetch, self.max_age_s = fetch, max_age_s
        self._lock = threading.Lock()
        self._at = -np.inf
        self._fruits: list[dict] = []
        self._error: str | None = None

    def fruits(self) -> list[dict]:
        with self._lock:
            now = time.monotonic()
            if now - self._at >= self.max_age_s:
                self._at = now
                try:
                    self._fruits = list(self._fetch())
                    self._error = None
                except Exception as e:  # the rig went away: shown without truth, logged once
                    message = f"{type(e).__name__}: {e}"
                    if message != self._error:
                        log.warning("simulator truth unavailable: %s", message)
                    self._error, self._fruits = message, []
            return self._fruits


class RobotDeadband:
    """Whether a robot sample is worth drawing or logging: the joints or the hand moved by
    more than ``rad`` / ``m`` since the last one that was, or ``every_s`` passed. An arm at rest
    is drawn and logged once a second instead of at every sample; each one logged costs the
    interpreter lock some twenty calls into viser or rerun, time ``POST /stop`` waited behind
    (``pickpoint bench stop``). 0.1 mrad is 0.1 mm at a metre's reach: nothing a viewer sees,
    and above an encoder's noise at rest."""

    def __init__(self, rad: float = 1e-4, m: float = 1e-4, every_s: float = 1.0):
        self.rad, self.m, self.every_s = rad, m, every_s
        self._q: np.ndarray | None = None
        self._width: float | None = None
        self._at = -np.inf

    def moved(self, q: np.ndarray, width: float | None, now: float | None = None) -> bool:
        """True (and remembered as the last one) when this sample is to be drawn."""
        now = time.monotonic() if now is None else now
        q = np.asarray(q, dtype=np.float64)
        due = (
            self._q is None
            or self._q.shape != q.shape
            or float(np.max(np.abs(q - self._q))) > self.rad
            or (width is None) != (self._width is None)
            or (width is not None and abs(width - self._width) > self.m)
            or now - self._at >= self.every_s
        )
        if due:
            self._q, self._width, self._at = q.copy(), width, now
        return due
