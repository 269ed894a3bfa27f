"""The camera interface, its errors, and the mounts that give a camera its pose.

A camera backend (simulated or RealSense) yields :class:`~localisation.types.RGBDFrame` s whose
``T_base_cam`` comes from the camera's :class:`Mount`: the extrinsic calibration for the fixed
camera, forward kinematics composed with the hand-eye transform for the eye-in-hand camera (the
paper's Eq. 2). A backend never stamps a frame with simulator truth.

Frames follow DESIGN.md: ``T_<to>_<from>`` 4×4 float64, OpenCV camera axes (x right, y down,
z forward), metres.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from types import TracebackType
from typing import Protocol, Self, runtime_checkable

import numpy as np

from localisation.geometry import is_rigid, rotation_error
from localisation.types import Intrinsics, RGBDFrame

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------- errors


class CameraError(RuntimeError):
    """A camera could not be opened, configured or read."""


class CameraTimeout(CameraError):
    """No new frame arrived within the time asked for."""


class CameraNotConnected(CameraError):
    """The camera was used before :meth:`Camera.connect` (or after :meth:`Camera.disconnect`)."""


class CameraEndOfStream(CameraError):
    """A recording being replayed has no more frames."""


# ----------------------------------------------------------------------------- mounts


@runtime_checkable
class Mount(Protocol):
    """Where a camera is: its pose ``T_base_cam`` (4×4, float64) at the moment of the call."""

    def pose(self) -> np.ndarray:
        """``T_base_cam`` now: maps camera-frame points (OpenCV axes, metres) to the base frame."""
        ...


def _rigid(T: np.ndarray, name: str) -> np.ndarray:
    arr = np.array(T, dtype=np.float64)  # a copy: the caller's array may change later
    if arr.shape != (4, 4):
        raise ValueError(f"{name} must be a 4×4 transform, got shape {arr.shape}")
    if not is_rigid(arr):
        raise ValueError(f"{name} is not a rigid transform (orthonormal R, det +1, last row 0001)")
    return arr


class FixedMount:
    """A camera bolted to the platform; its pose is the extrinsic calibration.

    Args:
        T_base_cam: 4×4 pose of the camera in the base frame, from calibration.
    """

    def __init__(self, T_base_cam: np.ndarray) -> None:
        self._T_base_cam = _rigid(T_base_cam, "T_base_cam")

    def pose(self) -> np.ndarray:
        """The calibrated ``T_base_cam`` (a copy, 4×4)."""
        return self._T_base_cam.copy()

    def __repr__(self) -> str:
        return f"FixedMount(t={np.round(self._T_base_cam[:3, 3], 4).tolist()} m)"


class _EyeInHandKinematics(Protocol):
    def eye_in_hand_pose(self, q: np.ndarray, T_flange_cam: np.ndarray) -> np.ndarray: ...


class EyeInHandMount:
    """A camera on the arm: ``T_base_cam = FK(q) · T_flange_cam`` (the paper's Eq. 2).

    Args:
        get_q: returns the arm's measured joint positions ``(7,)`` in radians *now*
            (e.g. from the arm's last robot state).
        kinematics: any object with ``eye_in_hand_pose(q, T_flange_cam) -> (4, 4)``,
            normally :class:`robot.kinematics.FR3Kinematics`. Its scratch data is not
            thread-safe: give each thread that reads poses its own instance.
        T_flange_cam: 4×4 camera pose in the flange frame, from hand-eye calibration.

    :meth:`pose` is the pose when it is called; :meth:`pose_at` that at given joint
    positions. A backend that knows the arm's joints at a frame's exposure (the simulated
    cameras: the rig renders each frame from a snapshot of the robot's state) stamps the frame
    with ``pose_at`` those; any other with :meth:`pose` when the frame is read, which lags a
    moving arm by the frame's latency (read frames with the arm at rest for millimetre work).
    """

    def __init__(
        self,
        get_q: Callable[[], np.ndarray],
        kinematics: _EyeInHandKinematics,
        T_flange_cam: np.ndarray,
    ) -> None:
        if not callable(get_q):
            raise TypeError("get_q must be a callable returning the joint positions (7,)")
        if not hasattr(kinematics, "eye_in_hand_pose"):
            raise TypeError("kinematics must provide eye_in_hand_pose(q, T_flange_cam)")
        self._get_q = get_q
        self._kinematics = kinematics
        self._T_flange_cam = _rigid(T_flange_cam, "T_flange_cam")

    @property
    def T_flange_cam(self) -> np.ndarray:
        """The hand-eye transform (a copy, 4×4)."""
        return self._T_flange_cam.copy()

    def pose(self) -> np.ndarray:
        """``T_base_cam`` at the arm's current joint positions (4×4)."""
        return self.pose_at(self._get_q())

    def pose_at(self, q: np.ndarray) -> np.ndarray:
        """``T_base_cam`` with the arm at joint positions ``q`` (7,), rad (4×4)."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (7,):
            raise CameraError(f"eye-in-hand pose needs the arm's 7 joints, got shape {q.shape}")
        T = np.asarray(self._kinematics.eye_in_hand_pose(q, self._T_flange_cam), dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise CameraError(f"eye-in-hand pose is not a finite 4×4 transform (q={q.tolist()})")
        return T


# ----------------------------------------------------------------------------- camera

STILL_M = 2e-4  # m: a mount that moved less than this while a frame was taken stood still
_LEVER_M = 0.4  # m in front of the camera, where a turn of the mount is measured


def pose_change(T_a: np.ndarray, T_b: np.ndarray) -> float:
    """How far a point ``_LEVER_M`` in front of a camera moves from pose ``T_a`` to ``T_b``,
    at most (the translation plus the lever times the turn), m."""
    return float(
        np.linalg.norm(T_b[:3, 3] - T_a[:3, 3])
        + _LEVER_M * rotation_error(T_a[:3, :3], T_b[:3, :3])
    )


class Camera(Protocol):
    """An RGB-D camera: connect, read the newest frame, disconnect.

    Not ``runtime_checkable``: on Python 3.11 ``isinstance`` would evaluate ``intrinsics``,
    which a real camera only knows once connected (it raises :class:`CameraNotConnected`).

    Attributes:
        name: the camera's name, stamped into every frame (``"fixed"`` or ``"eih"``).
        intrinsics: of the colour image, to which depth is aligned (valid once connected
            for a real camera, whose intrinsics come from the device).
    """

    name: str

    @property
    def intrinsics(self) -> Intrinsics: ...

    @property
    def is_connected(self) -> bool: ...

    def connect(self) -> None:
        """Open the device (or simulation channel); raises :class:`CameraError` on failure."""
        ...

    def disconnect(self) -> None:
        """Release the device; safe to call when not connected."""
        ...

    def read(self, timeout: float = 1.0) -> RGBDFrame:
        """The newest frame, waiting up to ``timeout`` seconds for a new one.

        Raises:
            CameraNotConnected: before :meth:`connect`.
            CameraTimeout: no new frame within ``timeout``.
        """
        ...

    def read_fresh(self, timeout: float = 1.0, *, still: float = ...) -> RGBDFrame:
        """A frame exposed after this call, the mount still from the call to its arrival: the
        pose read with it belongs to it (see :meth:`CameraBase.read_fresh`)."""
        ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class CameraBase:
    """Shared plumbing for backends: name, mount, connection checks, context manager.

    A backend subclasses this, implements ``connect``, ``disconnect``, ``is_connected``,
    ``intrinsics`` and ``read``, and stamps each frame's pose with :meth:`_pose`.
    """

    def __init__(self, name: str, *, mount: Mount) -> None:
        if not name:
            raise ValueError("a camera needs a non-empty name")
        if not isinstance(mount, Mount):
            raise TypeError(f"mount must have a pose() method, got {type(mount).__name__}")
        self.name = name
        self.mount = mount

    # subclasses override
    @property
    def is_connected(self) -> bool:
        raise NotImplementedError

    def connect(self) -> None:
        raise NotImplementedError

    def disconnect(self) -> None:
        raise NotImplementedError

    def clock(self) -> float | None:
        """Now, in the clock of this camera's frame stamps; ``None`` where the backend cannot
        say (then :meth:`read_fresh` can only skip a frame)."""
        return None

    def read_fresh(self, timeout: float = 1.0, *, still: float = STILL_M) -> RGBDFrame:
        """The first frame exposed after this call during which the mount stood still,
        waiting up to ``timeout`` seconds.

        Skipping the frame in hand is not enough: a frame arrives a pipeline's length after
        its exposure (the simulated cameras render from a snapshot of the physics, 85–400 ms
        before the frame arrives on a loaded machine), so the next frame may still show the
        arm settling while the pose read with it is the one at rest, an eye-in-hand cloud off
        by millimetres. Where :meth:`clock` tells the time in the stamps' clock, frames are
        read until one was exposed after the call. The frame's pose is the one its backend
        stamped it with (at its exposure where the backend knows the arm's joints then, else
        when it arrived); the mount must not have moved more than ``still`` (m, at a point
        0.4 m in front) between the call and that pose, or the frame is read again (an arm
        still settling).
        """
        deadline = time.monotonic() + timeout

        def left() -> float:
            return max(0.0, deadline - time.monotonic())

        while True:
            now, before = self.clock(), self._pose()
            if now is None:
                self.read(timeout=left())  # may have been exposed before the call
            frame = self.read(timeout=left())
            while now is not None and frame.stamp < now:
                if not left():
                    raise CameraTimeout(
                        f"camera {self.name!r}: no frame exposed after the call within "
                        f"{timeout} s (newest exposed {now - frame.stamp:.3f} s before it)"
                    )
                frame = self.read(timeout=left())
            moved = pose_change(before, frame.T_base_cam)
            if moved <= still:
                return frame
            if not left():
                raise CameraTimeout(
                    f"camera {self.name!r}: its mount kept moving ({moved * 1e3:.2f} mm in a "
                    f"frame's time, {still * 1e3:.2f} allowed) for {timeout} s"
                )
            log.debug("camera %r moved %.2f mm while its frame was taken", self.name, moved * 1e3)

    def _require_connected(self) -> None:
        if not self.is_connected:
            raise CameraNotConnected(f"camera {self.name!r} is not connected; call connect()")

    def _pose(self, q: np.ndarray | None = None) -> np.ndarray:
        """``T_base_cam`` from the mount, checked (4×4 float64): with ``q``, the arm's joints
        at a frame's exposure, where the mount is on the arm (a fixed one is where it is)."""
        at = getattr(self.mount, "pose_at", None)
        pose = self.mount.pose() if q is None or at is None else at(q)
        T = np.asarray(pose, dtype=np.float64)
        if T.shape != (4, 4):
            raise CameraError(f"mount of {self.name!r} returned a pose of shape {T.shape}")
        return T

    def __enter__(self) -> Self:
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.disconnect()

    def __repr__(self) -> str:
        state = "connected" if self.is_connected else "disconnected"
        return f"{type(self).__name__}({self.name!r}, {state})"
