"""Cameras of the rig: one :class:`Camera` interface, a simulated and a RealSense backend.

A backend is chosen from configuration with :func:`make_camera`; each backend module (and so
its optional SDK, e.g. ``pyrealsense2``) is imported only when that kind is asked for.
"""

from __future__ import annotations

import importlib
from typing import Any

from robot.cameras.base import (
    Camera,
    CameraBase,
    CameraEndOfStream,
    CameraError,
    CameraNotConnected,
    CameraTimeout,
    EyeInHandMount,
    FixedMount,
    Mount,
)
from robot.cameras.noise import D415Noise, depth_rms

# kind → (module, class); modules are imported lazily by make_camera.
CAMERA_KINDS: dict[str, tuple[str, str]] = {
    "sim": ("robot.cameras.sim", "SimCamera"),
    "realsense": ("robot.cameras.realsense", "RealSenseCamera"),
}

__all__ = [
    "CAMERA_KINDS",
    "Camera",
    "CameraBase",
    "CameraEndOfStream",
    "CameraError",
    "CameraNotConnected",
    "CameraTimeout",
    "D415Noise",
    "EyeInHandMount",
    "FixedMount",
    "Mount",
    "depth_rms",
    "make_camera",
]


def make_camera(kind: str, **config: Any) -> Camera:
    """Build a camera backend of ``kind`` (``"sim"`` or ``"realsense"``) from keyword config.

    ``config`` goes to the backend's constructor unchanged (e.g. ``name=``, ``mount=``,
    ``serial=`` for RealSense). The backend is not connected.

    Raises:
        ValueError: an unknown ``kind``; the message lists the valid ones.
    """
    try:
        module_name, class_name = CAMERA_KINDS[kind]
    except KeyError:
        valid = ", ".join(repr(k) for k in CAMERA_KINDS)
        raise ValueError(f"unknown camera kind {kind!r}; valid kinds: {valid}") from None
    module = importlib.import_module(module_name)
    cls = getattr(module, class_name)
    return cls(**config)
