"""A perception snapshot made up for the scene and recorder tests: two cameras looking at two
fruits, each seen by both, located by two methods (no cell, no rig)."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np

from localisation import geometry as g
from localisation.localisers import Located, NotLocated
from localisation.types import Detection, Intrinsics, RGBDFrame

K = Intrinsics(width=640, height=480, fx=600.0, fy=600.0, cx=320.0, cy=240.0)
CENTRES = [np.array([0.55, -0.05, 0.5]), np.array([0.6, 0.12, 0.42])]
RADIUS = 0.04
Q = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.785])


def frame(key: str, T: np.ndarray, seq: int) -> RGBDFrame:
    rng = np.random.default_rng(seq)
    colour = rng.integers(0, 255, (K.height, K.width, 3), dtype=np.uint8)
    depth = np.full((K.height, K.width), 0.8, np.float32)
    return RGBDFrame(colour, depth, K, T, time.time(), "fixed" if key == "fix" else "eih")


def snapshot(seq: int = 1, methods=("analytical", "sphere_fit"), *, fruits: int = 2):
    T = {
        "fix": g.look_at(np.array([-0.15, 0.0, 1.15]), CENTRES[0]),
        "eih": g.look_at(np.array([0.3, 0.0, 0.7]), CENTRES[0]),
    }
    det = Detection((300.0, 200.0, 340.0, 240.0), 0.9, 0, "orange")
    estimates = []
    rng = np.random.default_rng(seq)
    for c in CENTRES[:fruits]:
        sights = {}
        for key in ("fix", "eih"):
            d = rng.normal(size=(60, 3))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            surface = SimpleNamespace(p_base=c - RADIUS * T[key][:3, 2], cloud_base=c + RADIUS * d)
            sights[key] = SimpleNamespace(detection=det, surface=surface)
        est = {m: Located(c + rng.normal(0, 0.003, 3), m) for m in methods}
        est["eye_in_hand"] = NotLocated("no depth", "eye_in_hand")
        estimates.append(SimpleNamespace(fix=sights["fix"], eih=sights["eih"], estimates=est))
    perception = SimpleNamespace(
        fruits=estimates, detections={"fix": [det], "eih": [det]}, timings_ms={"detect": 12.0}
    )
    frames = {k: frame(k, T[k], seq) for k in T}
    now = time.time()
    return SimpleNamespace(
        seq=seq,
        capture_started=now,
        finished=now,
        frames=frames,
        perception=perception,
        capture_ms=5.0,
        fruits=[],
    )


def truth() -> list[dict]:
    return [{"id": i, "centre": c.tolist(), "radius": RADIUS} for i, c in enumerate(CENTRES)]
