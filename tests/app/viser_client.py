"""A minimal viser client for tests: connects as the browser does and decodes what the server
sends (zstd-compressed msgpack windows, viser's wire format), to see the scene a client gets."""

from __future__ import annotations

import time

import msgspec
import viser
import zstandard
from websockets.sync.client import connect

CREATE_SUFFIX = "Message"


def decode_window(raw: bytes) -> list[dict]:
    """The messages of one websocket frame."""
    size, compressed = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + compressed], max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


def scene_nodes(port: int, *, seconds: float = 3.0) -> dict[str, str]:
    """Node name → message type of every scene node a client holds after ``seconds``."""
    nodes: dict[str, str] = {}
    url = f"ws://127.0.0.1:{port}"
    with connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                raw = ws.recv(timeout=max(0.05, end - time.monotonic()))
            except TimeoutError:
                break
            if not isinstance(raw, bytes):
                continue
            for m in decode_window(raw):
                name, kind = m.get("name"), m.get("type", "")
                if kind == "RemoveSceneNodeMessage":
                    nodes.pop(name, None)
                elif isinstance(name, str) and name.startswith("/") and "props" in m:
                    nodes[name] = kind
    return nodes


def count_updates(port: int, name: str, *, seconds: float) -> int:
    """How many updates of node ``name`` (its pose or props) a client gets in ``seconds``."""
    n = 0
    url = f"ws://127.0.0.1:{port}"
    with connect(url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
        ws.recv(timeout=10)  # the backlog
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                raw = ws.recv(timeout=max(0.05, end - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(raw, bytes):
                n += sum(1 for m in decode_window(raw) if m.get("name") == name)
    return n
