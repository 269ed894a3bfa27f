"""The simulated D415: frames rendered by the rig process, read over the rig channel.

The rig renders at the true camera mounting and applies the D415 noise model; this backend
only fetches the newest frame and stamps it with its *mount*'s pose (the calibration), like any
other backend: for the eye-in-hand camera, the calibration at the arm's joints when the frame
was exposed (the rig sends them with each frame, the robot's own state then, not the camera's
true mounting). See robot/sim/protocol.py for the channel.
"""

from __future__ import annotations

import logging

import numpy as np

from localisation.types import Intrinsics, RGBDFrame
from robot.cameras.base import CameraBase, CameraError, CameraTimeout, Mount
from robot.sim.client import RigChannel, RigError, RigUnavailable

log = logging.getLogger(__name__)


class SimCamera(CameraBase):
    """One of the rig's cameras (``"fixed"`` or ``"eih"``).

    Args:
        name: the rig's camera name.
        mount: gives ``T_base_cam`` (calibration; FK + hand-eye for the eye-in-hand camera).
        host, port: the rig channel.
        channel: share an existing :class:`RigChannel` instead of opening one.
    """

    def __init__(
        self,
        name: str,
        *,
        mount: Mount,
        host: str = "127.0.0.1",
        port: int = 1340,
        channel: RigChannel | None = None,
    ):
        super().__init__(name, mount=mount)
        self._channel = channel or RigChannel(host, port)
        self._intrinsics: Intrinsics | None = None
        self._last_seq = 0

    @property
    def is_connected(self) -> bool:
        return self._intrinsics is not None

    @property
    def intrinsics(self) -> Intrinsics:
        self._require_connected()
        return self._intrinsics

    def connect(self) -> None:
        try:
            hello = self._channel.hello()
        except RigUnavailable as e:
            raise CameraError(f"camera {self.name!r}: {e}") from e
        if self.name not in hello["cameras"]:
            raise CameraError(
                f"the rig has no camera {self.name!r}; it has {', '.join(hello['cameras'])}"
            )
        self._intrinsics = Intrinsics(**hello["cameras"][self.name])

    def disconnect(self) -> None:
        self._intrinsics = None

    def clock(self) -> float:
        """The rig's simulated time now: the clock of the frames' stamps (the time of the
        physics snapshot each frame was rendered from)."""
        self._require_connected()
        try:
            return float(self._channel.joints()["sim_time"])
        except RigUnavailable as e:
            raise CameraError(f"camera {self.name!r}: {e}") from e

    def read(self, timeout: float = 1.0) -> RGBDFrame:
        """The next frame newer than the last one read, waiting up to ``timeout`` seconds."""
        self._require_connected()
        try:
            header, color, depth, _ = self._channel.frame(
                self.name, after=self._last_seq, timeout=timeout
            )
        except RigError as e:
            raise CameraTimeout(f"camera {self.name!r}: {e}") from e
        except RigUnavailable as e:
            raise CameraError(f"camera {self.name!r}: {e}") from e
        # the mount's pose at the frame's exposure: the arm's joints in the snapshot it was
        # rendered from (a rig without them: when the frame arrives, see EyeInHandMount)
        q = header.get("q")
        pose = self._pose(None if q is None else np.asarray(q, dtype=np.float64))
        self._last_seq = int(header["seq"])
        return RGBDFrame(
            color=color.copy(),
            depth=depth.copy(),
            intrinsics=self._intrinsics,
            T_base_cam=pose,
            stamp=float(header["stamp"]),
            camera=self.name,
            meta={"seq": self._last_seq},
        )
