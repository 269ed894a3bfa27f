"""Client side of the rig channel (robot/sim/protocol.py).

:class:`RigChannel` is the connection; :class:`Mocap` wraps the truth commands so that code
that reads truth says so in its types (collection and evaluation only). Cameras use
:class:`robot.cameras.sim.SimCamera`.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from typing import Any

import numpy as np

from robot.sim.protocol import MessageReader, RigProtocolError, send_message

DEFAULT_PORT = 1340


class RigError(RuntimeError):
    """The rig refused a request; the message says why."""


class RigUnavailable(ConnectionError):
    """No rig answers at the address (not started, or it died)."""


class RigChannel:
    """A thread-safe connection to a running rig process; reconnects after a failure."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, *, timeout: float = 10.0):
        self.host, self.port, self.timeout = host, port, timeout
        self._sock: socket.socket | None = None
        self._reader: MessageReader | None = None
        self._lock = threading.Lock()

    def request(self, cmd: str, **args: Any) -> tuple[dict, dict[str, np.ndarray]]:
        with self._lock:
            try:
                if self._sock is None:
                    self._connect()
                send_message(self._sock, {"cmd": cmd, **args})
                msg = self._reader.read()
            except (OSError, RigProtocolError) as e:
                self._close()
                raise RigUnavailable(f"rig at {self.host}:{self.port} is not answering: {e}") from e
            if msg is None:
                self._close()
                raise RigUnavailable(f"rig at {self.host}:{self.port} closed the connection")
        header, blobs = msg
        if not header.pop("ok", False):
            raise RigError(header.get("error", "unknown error"))
        return header, blobs

    def hello(self) -> dict:
        return self.request("hello")[0]

    def status(self) -> dict:
        return self.request("status")[0]

    def frame(
        self, camera: str, *, after: int = 0, timeout: float = 2.0, labels: bool = False
    ) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray | None]:
        """Newest frame of ``camera`` after seq ``after``: (header, color, depth, instances)."""
        header, blobs = self.request(
            "frame", camera=camera, after=after, timeout=timeout, labels=labels
        )
        return header, blobs["color"], blobs["depth"], blobs.get("instances")

    def joints(self) -> dict:
        """``q`` (7 joint positions, rad), ``gripper_width`` (m) and ``sim_time`` (s)."""
        return self.request("joints")[0]

    def place_board(self, T_base_board: np.ndarray | None, timeout: float = 10.0) -> None:
        """Have the rig put the calibration board at ``T_base_board`` (``None``: stow it), as
        an operator would place it on a real cell. Calibration must not use this pose.

        Returns once each camera has a frame rendered with the board where it now is (an
        operator's placement is done when it is in view), so that a frame read after this
        call shows it; the cameras render a little behind the physics."""
        T = None if T_base_board is None else np.asarray(T_base_board, dtype=float).tolist()
        placed = float(self.request("place_board", T_base_board=T)[0]["sim_time"])
        deadline = time.monotonic() + timeout
        for camera in self.hello()["cameras"]:
            seq = 0
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RigError(
                        f"camera {camera!r} rendered no frame with the board moved "
                        f"within {timeout:.0f} s"
                    )
                header, *_ = self.frame(camera, after=seq, timeout=min(left, 2.0))
                if float(header["stamp"]) >= placed:
                    break
                seq = int(header["seq"])

    def reset_fruit(self) -> None:
        """Put every fruit back on its stem (simulated trials repeat attempts on one world)."""
        self.request("reset_fruit")

    def shutdown(self) -> None:
        with contextlib.suppress(RigUnavailable):
            self.request("shutdown")

    def close(self) -> None:
        with self._lock:
            self._close()

    def _connect(self) -> None:
        sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock, self._reader = sock, MessageReader(sock)

    def _close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock, self._reader = None, None


class Mocap:
    """The motion-capture feed: true fruit centres (with the scenario's mocap noise) and the
    harvest truth. For data collection and evaluation only — never for perception."""

    def __init__(self, channel: RigChannel):
        self.channel = channel

    def fruits(self) -> list[dict]:
        """Per fruit: ``id``, ``centre`` (m, base), ``radius``, ``radii``, ``attached``,
        ``held``, ``in_bin``."""
        return self.channel.request("truth")[0]["fruits"]

    def contact_log(self, *, reset: bool = True) -> dict:
        """The rig's contact log since its last reset (``contact_log`` in
        robot/sim/protocol.py), and, with ``reset``, a new one started."""
        return self.channel.request("contact_log", reset=reset)[0]

    def true_extrinsics(self) -> tuple[np.ndarray, np.ndarray]:
        """``(T_base_fix, T_flange_eih)`` as the rig really mounts the cameras."""
        h = self.channel.request("true_extrinsics")[0]
        return np.array(h["T_base_fix"]), np.array(h["T_flange_eih"])
