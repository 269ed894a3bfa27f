"""An Intel RealSense (D415) camera, live or replayed from a recorded ``.bag``, on pyrealsense2.

pyrealsense2 is the optional ``realsense`` extra and is imported only in
:meth:`RealSenseCamera.connect`; without it ``connect`` raises :class:`CameraError` naming the
extra. Depth is aligned to the colour stream with ``rs.align``, so both images share the colour
stream's intrinsics, and is converted from the device's z16 units to float32 metres.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from localisation.types import Intrinsics, RGBDFrame
from robot.cameras.base import (
    CameraBase,
    CameraEndOfStream,
    CameraError,
    CameraNotConnected,
    CameraTimeout,
    Mount,
)
from robot.cameras.configs import RealSenseCameraConfig

log = logging.getLogger(__name__)

INSTALL_HINT = "pip install 'pickpoint[realsense]'"


def _import_rs() -> Any:
    try:
        import pyrealsense2 as rs
    except ModuleNotFoundError as e:
        if e.name != "pyrealsense2":
            raise
        raise CameraError(
            f"the RealSense backend needs pyrealsense2, which is not installed: {INSTALL_HINT}"
        ) from e
    except ImportError as e:  # installed, but a system library it loads is missing
        raise CameraError(
            f"pyrealsense2 is installed but does not load ({e}): scripts/system-deps.sh real "
            "installs the system libraries it needs"
        ) from e
    return rs


class RealSenseCamera(CameraBase):
    """A RealSense RGB-D camera; each :meth:`read` returns one aligned :class:`RGBDFrame`.

    Args:
        name: the camera's name in frames (``"fixed"`` or ``"eih"``).
        serial: the device's serial number; ``None`` takes the first device found.
        width, height, fps: the stream mode of both colour and depth (D415: 1280×720 at up to
            30 fps, 640×480 at up to 90 fps). Ignored for a recording, which plays what it holds.
        mount: gives ``T_base_cam`` for each frame (calibration, never ground truth).
        bag: a recorded ``.bag`` to replay instead of a live device (then ``serial`` must be
            ``None``). Frames play once, in order, none dropped unless ``real_time``.
        real_time: replay at the recorded pace (dropping frames a slow reader misses).
        warmup_frames: live frames discarded after start while auto-exposure settles.

    ``read`` waits for the newest frameset the pipeline holds (its queue keeps the latest),
    so a frame may be up to one frame period old when a reader is slower than ``fps``.
    The mount is asked for the pose when the frame is read; for the eye-in-hand camera keep
    the arm at rest for millimetre measurements. Use from one thread.
    """

    def __init__(
        self,
        name: str,
        *,
        serial: str | None = None,
        width: int = 640,
        height: int = 480,
        fps: int = 30,
        mount: Mount,
        bag: str | Path | None = None,
        real_time: bool = False,
        warmup_frames: int = 10,
    ) -> None:
        super().__init__(name, mount=mount)
        RealSenseCameraConfig(  # the one validation of these fields
            name, serial, width, height, fps, bag, real_time, warmup_frames
        )
        self.serial = serial
        self.width, self.height, self.fps = width, height, fps
        self.bag = Path(bag) if bag is not None else None
        self.real_time = bool(real_time)
        self.warmup_frames = int(warmup_frames)
        self._rs: Any = None
        self._pipeline: Any = None
        self._align: Any = None
        self._playback: Any = None
        self._intrinsics: Intrinsics | None = None
        self._depth_scale = 0.0
        self._global_time = False  # the last frame's stamp was in the host's clock

    # ------------------------------------------------------------------ properties

    @property
    def is_connected(self) -> bool:
        return self._pipeline is not None

    @property
    def intrinsics(self) -> Intrinsics:
        """Of the colour stream (and the depth aligned to it), as reported by the device."""
        if self._intrinsics is None:
            raise CameraNotConnected(
                f"camera {self.name!r}: intrinsics come from the device; call connect() first"
            )
        return self._intrinsics

    @property
    def depth_scale(self) -> float:
        """Metres per z16 depth unit, from the device (D415: 0.001 by default)."""
        self._require_connected()
        return self._depth_scale

    # ------------------------------------------------------------------ connection

    def connect(self) -> None:
        """Start the pipeline (live device or recording) and read intrinsics and depth scale.

        Raises:
            CameraError: pyrealsense2 missing, no such device or file, or the mode refused.
        """
        if self.is_connected:
            log.debug("camera %r already connected", self.name)
            return
        rs = _import_rs()
        config = rs.config()
        if self.bag is not None:
            if not self.bag.is_file():
                raise CameraError(f"camera {self.name!r}: recording {self.bag} does not exist")
            config.enable_device_from_file(str(self.bag), repeat_playback=False)
            config.enable_stream(rs.stream.depth)  # whatever mode was recorded
            config.enable_stream(rs.stream.color)
            source = f"recording {self.bag}"
        else:
            if self.serial is not None:
                config.enable_device(self.serial)
            w, h, fps = self.width, self.height, self.fps
            config.enable_stream(rs.stream.depth, w, h, rs.format.z16, fps)
            config.enable_stream(rs.stream.color, w, h, rs.format.rgb8, fps)
            source = f"device {self.serial or '(first found)'} at {w}×{h} {fps} fps"

        pipeline = rs.pipeline()
        try:
            profile = pipeline.start(config)
        except RuntimeError as e:
            raise CameraError(f"camera {self.name!r}: cannot start {source}: {e}") from e
        try:
            device = profile.get_device()
            if self.bag is not None:
                self._playback = device.as_playback()
                self._playback.set_real_time(self.real_time)
            self._depth_scale = float(device.first_depth_sensor().get_depth_scale())
            stream = profile.get_stream(rs.stream.color).as_video_stream_profile()
            self._intrinsics = self._to_intrinsics(stream.get_intrinsics())
        except Exception as e:
            self._playback = None
            try:
                pipeline.stop()
            except RuntimeError:
                log.debug("camera %r: stop after a failed start also failed", self.name)
            raise CameraError(f"camera {self.name!r}: cannot configure {source}: {e}") from e

        self._rs, self._pipeline, self._align = rs, pipeline, rs.align(rs.stream.color)
        log.info(
            "camera %r connected to %s: %s, depth scale %.6f m/unit",
            self.name,
            source,
            self._intrinsics,
            self._depth_scale,
        )
        if self.bag is None:
            for _ in range(self.warmup_frames):
                pipeline.try_wait_for_frames(1000)

    def disconnect(self) -> None:
        """Stop the pipeline; safe to call twice."""
        if self._pipeline is None:
            return
        try:
            self._pipeline.stop()
        except RuntimeError as e:  # already stopped, device unplugged
            log.warning("camera %r: stopping the pipeline failed: %s", self.name, e)
        finally:
            self._pipeline = self._align = self._playback = None
            log.info("camera %r disconnected", self.name)

    # ------------------------------------------------------------------ reading

    def clock(self) -> float | None:
        """The host's time, where the device stamps its frames in librealsense's global time
        domain (the host's clock, the default for D400 cameras); otherwise (a recording, or
        the device's own clock) ``None``, and :meth:`read_fresh` skips one frame instead."""
        return time.time() if self._global_time and self._playback is None else None

    def read(self, timeout: float = 1.0) -> RGBDFrame:
        """The newest aligned frame, waiting up to ``timeout`` seconds.

        Returns:
            An :class:`RGBDFrame`: RGB ``uint8 (H, W, 3)``, depth ``float32 (H, W)`` metres
            (0 = no depth), the colour intrinsics, ``T_base_cam`` from the mount, and the
            colour frame's timestamp in seconds (the SDK's clock; its domain is in ``meta``).
        Raises:
            CameraNotConnected, CameraTimeout, CameraEndOfStream (a recording ran out),
            CameraError (a frame in a format this backend does not read).
        """
        self._require_connected()
        rs = self._rs
        deadline = time.monotonic() + max(0.0, float(timeout))
        while True:
            remaining_ms = max(1, int(1000 * (deadline - time.monotonic())))
            ok, frames = self._pipeline.try_wait_for_frames(remaining_ms)
            if not ok:
                if self._playback is not None and (
                    self._playback.current_status() == rs.playback_status.stopped
                ):
                    raise CameraEndOfStream(f"camera {self.name!r}: {self.bag} has no more frames")
                raise CameraTimeout(f"camera {self.name!r}: no frame within {timeout:.3f} s")
            aligned = self._align.process(frames)
            depth_frame = aligned.get_depth_frame()
            color_frame = aligned.get_color_frame()
            if depth_frame and color_frame:
                break
            if time.monotonic() >= deadline:
                raise CameraTimeout(f"camera {self.name!r}: no complete frameset in {timeout} s")

        domain = color_frame.get_frame_timestamp_domain()
        self._global_time = domain == rs.timestamp_domain.global_time
        intr = self.intrinsics
        color = self._to_rgb(color_frame)
        depth = np.asanyarray(depth_frame.get_data()).astype(np.float32)
        depth *= np.float32(self._depth_scale)
        if depth.shape != (intr.height, intr.width):
            raise CameraError(
                f"camera {self.name!r}: aligned depth is {depth.shape}, colour is "
                f"{(intr.height, intr.width)}"
            )
        return RGBDFrame(
            color=color,
            depth=depth,
            intrinsics=intr,
            T_base_cam=self._pose(),
            stamp=float(color_frame.get_timestamp()) / 1000.0,  # SDK timestamps are ms
            camera=self.name,
            meta={
                "frame_number": int(color_frame.get_frame_number()),
                "timestamp_domain": str(domain),
                "depth_stamp": float(depth_frame.get_timestamp()) / 1000.0,
            },
        )

    # ------------------------------------------------------------------ helpers

    def _to_rgb(self, color_frame: Any) -> np.ndarray:
        """Colour frame → a fresh ``uint8 (H, W, 3)`` RGB array (recordings may hold BGR)."""
        rs = self._rs
        fmt = color_frame.get_profile().format()
        data = np.asanyarray(color_frame.get_data())
        if fmt == rs.format.rgb8:
            return data.copy()
        if fmt == rs.format.bgr8:
            return np.ascontiguousarray(data[..., ::-1])
        if fmt == rs.format.rgba8:
            return np.ascontiguousarray(data[..., :3])
        if fmt == rs.format.bgra8:
            return np.ascontiguousarray(data[..., 2::-1])
        raise CameraError(
            f"camera {self.name!r}: colour format {fmt} is not supported (rgb8, bgr8, rgba8, "
            "bgra8); record colour in one of them"
        )

    def _to_intrinsics(self, intr: Any) -> Intrinsics:
        """``rs.intrinsics`` → :class:`Intrinsics` (pinhole). A D415's colour stream reports
        zero distortion coefficients; non-zero ones are logged, not corrected."""
        coeffs = [float(c) for c in intr.coeffs]
        if any(abs(c) > 1e-9 for c in coeffs):
            log.warning(
                "camera %r: colour stream reports distortion %s %s; treated as pinhole",
                self.name,
                intr.model,
                coeffs,
            )
        return Intrinsics(
            int(intr.width),
            int(intr.height),
            float(intr.fx),
            float(intr.fy),
            float(intr.ppx),
            float(intr.ppy),
        )
