"""One perception cycle: two frames → detections → surface points → association → G per method.

Pure: it takes frames that already carry their calibrated poses, and returns what it saw; the
service's loop, data collection and the harvest controller all call :func:`perceive`.

The two cameras' steps (detections, then surface points) are independent; given an executor,
the arm camera's runs on it while the fixed camera's runs in the caller's thread. onnxruntime
releases the GIL, and so do the compiled pixel loops of the surface points
(``localisation.surface.kernels``), so on two cores the two cameras' steps overlap. The
association runs in the caller's thread once both are done; then the fruits are localised,
every other one on the executor (the sphere and ellipsoid fits are compiled and release the
GIL too).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import NamedTuple

from localisation.association import associate, observation
from localisation.detection.onnx import Detector
from localisation.localisers import Localiser, Result
from localisation.observation import DEFAULT_RADIUS, Observation
from localisation.surface.points import (
    NoSurfacePoint,
    SurfaceConfig,
    SurfacePoint,
    frame_surface_point,
)
from localisation.types import Detection, RGBDFrame


@dataclass
class CameraSight:
    """One camera's view of one fruit."""

    detection: Detection
    surface: SurfacePoint | NoSurfacePoint


@dataclass
class FruitEstimate:
    """A fruit seen in this cycle: what each camera saw, the observation and G per method."""

    fix: CameraSight | None
    eih: CameraSight | None
    observation: Observation
    estimates: dict[str, Result] = field(default_factory=dict)


@dataclass
class Perception:
    fruits: list[FruitEstimate]
    detections: dict[str, list[Detection]]
    rejected: dict[str, list[CameraSight]]  # detections without a surface point
    timings_ms: dict[str, float]


def perceive(
    frames: Mapping[str, RGBDFrame | None],
    detector: Detector,
    localisers: Sequence[Localiser] = (),
    *,
    radius: float = DEFAULT_RADIUS,
    gate: float = 0.04,
    surface_config: SurfaceConfig | None = None,
    executor: Executor | None = None,
) -> Perception:
    """Run one cycle on ``frames`` (keys ``"fix"`` and ``"eih"``; either may be None).

    ``timings_ms`` has each camera's ``detect_*`` and ``surface_*``, ``cameras`` (the wall time
    of both cameras' steps: their sum, unless ``executor`` ran them side by side),
    ``associate`` and ``localise``.
    """
    surface_config = surface_config or SurfaceConfig()
    timings: dict[str, float] = {}
    detections: dict[str, list[Detection]] = {}
    sights: dict[str, list[CameraSight]] = {}
    rejected: dict[str, list[CameraSight]] = {}
    t0 = time.perf_counter()

    def camera(cam: str) -> _CameraStep:
        return _camera(frames.get(cam), detector, surface_config)

    eih = executor.submit(camera, "eih") if executor is not None else None
    steps = {"fix": camera("fix")}
    steps["eih"] = eih.result() if eih is not None else camera("eih")
    for cam, step in steps.items():
        detections[cam], sights[cam], rejected[cam] = step.detections, step.good, step.bad
        timings[f"detect_{cam}"], timings[f"surface_{cam}"] = step.detect_ms, step.surface_ms
    timings["cameras"] = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    matches = associate(
        [s.surface for s in sights["fix"]],
        [s.surface for s in sights["eih"]],
        radius=radius,
        gate=gate,
    )
    timings["associate"] = (time.perf_counter() - t0) * 1e3
    T_fix = frames["fix"].T_base_cam if frames.get("fix") is not None else None
    T_eih = frames["eih"].T_base_cam if frames.get("eih") is not None else None
    t0 = time.perf_counter()

    def fruit(k: int) -> FruitEstimate:
        m = matches[k]
        fix = sights["fix"][m.fix] if m.fix is not None else None
        eih = sights["eih"][m.eih] if m.eih is not None else None
        obs = observation(
            fix.surface if fix else None,
            eih.surface if eih else None,
            T_fix,
            T_eih,
            radius=radius,
            fruit_id=k,
        )
        return FruitEstimate(fix, eih, obs, {loc.name: loc.locate(obs) for loc in localisers})

    # side by side, every other fruit is localised in the executor meanwhile (the fits run
    # without the GIL for the most part)
    ks = range(len(matches))
    side = executor is not None and len(ks) > 1 and bool(localisers)
    odd = executor.submit(lambda: {k: fruit(k) for k in ks[1::2]}) if side else None
    done = {k: fruit(k) for k in (ks[::2] if odd else ks)}
    if odd is not None:
        done |= odd.result()
    fruits = [done[k] for k in ks]
    timings["localise"] = (time.perf_counter() - t0) * 1e3
    return Perception(fruits, detections, rejected, timings)


class _CameraStep(NamedTuple):
    detections: list[Detection]
    good: list[CameraSight]  # with a surface point
    bad: list[CameraSight]  # without
    detect_ms: float
    surface_ms: float


def _camera(frame: RGBDFrame | None, detector: Detector, config: SurfaceConfig) -> _CameraStep:
    """One camera's detections and their surface points, and the milliseconds each took."""
    t0 = time.perf_counter()
    detections = detector.detect(frame.color) if frame is not None else []
    t1 = time.perf_counter()
    good, bad = [], []
    for det in detections:
        s = CameraSight(det, frame_surface_point(det, frame, config))
        (good if isinstance(s.surface, SurfacePoint) else bad).append(s)
    return _CameraStep(detections, good, bad, (t1 - t0) * 1e3, (time.perf_counter() - t1) * 1e3)
