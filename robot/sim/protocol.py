"""The rig channel: how frames and truth cross from the rig process to its clients.

A plain TCP connection on the loopback interface (default ``127.0.0.1:1340``, the scenario's
``robot.rig_port``), beside franky-sim's libfranka ports 1337/1338 on the same host.

Each request is one line of JSON: ``{"cmd": NAME, ...arguments}``. Each reply is one line of
JSON, ``{"ok": true, ...fields, "blobs": [{"name", "dtype", "shape"}, ...]}`` or
``{"ok": false, "error": "message"}``, followed by the raw bytes of each blob in order
(C-contiguous, little-endian, ``prod(shape) * itemsize`` bytes each). Commands:

=================  ====================================================================
``hello``          scenario (as validated), camera intrinsics, the robot's host
``status``         simulated time, physics and render rates, overruns, active stems
``frame``          newest frame of ``camera`` (``after``: wait for a newer seq than this;
                   ``labels``: also the instance mask and boxes): blobs ``color``
                   (uint8 H×W×3 RGB), ``depth`` (float32 H×W metres, 0 = none)
                   and with labels ``instances`` (int16 H×W fruit id, −1 = none);
                   the header's ``stamp`` (sim time) and ``q`` (the arm's joints, rad) are
                   those of the physics snapshot it was rendered from: the robot's own
                   state at exposure, as a real cell reads it from the robot's stamped
                   state stream
``truth``          motion-capture truth: fruit centres (with the scenario's mocap noise),
                   attached / held / in-bin state. For collection and evaluation only.
``contacts``       contacts between the robot and the world (names, normal force, N), of the
                   current physics step only
``contact_log``    every robot–world and held fruit–world contact since the last reset,
                   accumulated each physics step: per pair what touched (link, hand,
                   held_fruit) and what was touched (branch, trunk, fruit, leaf, bin,
                   ground, other), first/last sim time, steps, max normal force (N);
                   ``reset`` (default true) starts a new log. For evaluation only.
``joints``         the arm's joint positions (rad) and the hand's width (m), as the robot
                   itself reports them (for recordings of commands that hold the arm)
``true_extrinsics``  the cameras' true mounting. For evaluation only.
``shutdown``       stop the rig process
=================  ====================================================================
"""

from __future__ import annotations

import json
import socket
import socketserver
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

MAX_HEADER = 1 << 20


class RigProtocolError(RuntimeError):
    """The other side sent something that does not follow the rig channel's format."""


def send_message(
    sock: socket.socket, header: dict[str, Any], blobs: dict[str, np.ndarray] | None = None
) -> None:
    blobs = blobs or {}
    arrays = {k: np.ascontiguousarray(v) for k, v in blobs.items()}
    header = dict(header)
    header["blobs"] = [
        {"name": k, "dtype": a.dtype.str, "shape": list(a.shape)} for k, a in arrays.items()
    ]
    data = [json.dumps(header, separators=(",", ":")).encode() + b"\n"]
    data += [memoryview(a).cast("B") for a in arrays.values()]
    sock.sendall(b"".join(data))


class MessageReader:
    """Reads header lines and blobs from a socket, buffering across reads."""

    def __init__(self, sock: socket.socket):
        self.sock = sock
        self._buf = bytearray()

    def read(self) -> tuple[dict[str, Any], dict[str, np.ndarray]] | None:
        """Next message, or None when the peer closed the connection cleanly."""
        line = self._read_line()
        if line is None:
            return None
        try:
            header = json.loads(line)
        except json.JSONDecodeError as e:
            raise RigProtocolError(f"header is not JSON: {e}") from None
        if not isinstance(header, dict):
            raise RigProtocolError("header must be a JSON object")
        blobs = {}
        for spec in header.pop("blobs", []):
            dtype = np.dtype(spec["dtype"])
            shape = tuple(int(s) for s in spec["shape"])
            n = int(np.prod(shape)) * dtype.itemsize
            blobs[spec["name"]] = np.frombuffer(self._read_exact(n), dtype=dtype).reshape(shape)
        return header, blobs

    def _read_line(self) -> bytes | None:
        while True:
            i = self._buf.find(b"\n")
            if i >= 0:
                line = bytes(self._buf[:i])
                del self._buf[: i + 1]
                return line
            if len(self._buf) > MAX_HEADER:
                raise RigProtocolError("header line too long")
            chunk = self.sock.recv(65536)
            if not chunk:
                if self._buf:
                    raise RigProtocolError("connection closed in the middle of a header")
                return None
            self._buf += chunk

    def _read_exact(self, n: int) -> bytearray:
        """``n`` bytes, received straight into the one buffer returned (a frame is megabytes:
        each copy made here would hold the interpreter lock)."""
        out = bytearray(n)
        have = min(n, len(self._buf))
        out[:have] = self._buf[:have]
        del self._buf[:have]
        view = memoryview(out)
        while have < n:
            got = self.sock.recv_into(view[have:], min(n - have, 1 << 22))
            if not got:
                raise RigProtocolError("connection closed in the middle of a blob")
            have += got
        return out


def serve(
    host: str, port: int, handle: Callable[[dict], tuple[dict, dict]]
) -> socketserver.ThreadingTCPServer:
    """Serve the rig channel on ``host:port`` in threads of its own, one per client: each
    request goes to ``handle(request) -> (header, blobs)`` and its answer back with ``ok``; a
    ValueError, TimeoutError or KeyError is answered ``ok: false`` with its message. Returns
    the server (``shutdown()`` and ``server_close()`` end it); RuntimeError if the address is
    taken."""

    class Handler(socketserver.BaseRequestHandler):
        def handle(self) -> None:
            self.request.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            reader = MessageReader(self.request)
            while True:
                msg = reader.read()
                if msg is None:
                    return
                req, _ = msg
                try:
                    header, blobs = handle(req)
                    send_message(self.request, {"ok": True, **header}, blobs)
                except (ValueError, TimeoutError, KeyError) as e:
                    send_message(self.request, {"ok": False, "error": str(e)})

    class Server(socketserver.ThreadingTCPServer):
        daemon_threads = True
        allow_reuse_address = True

    try:
        srv = Server((host, port), Handler)
    except OSError as e:
        raise RuntimeError(f"cannot open the rig channel on {host}:{port}: {e}") from e
    threading.Thread(target=srv.serve_forever, name="rig-channel", daemon=True).start()
    return srv
