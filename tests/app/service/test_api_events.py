"""The event bus and the WebSocket: events reach clients; a slow client never holds anyone up."""

from __future__ import annotations

import asyncio
import gc
import json
import threading
import time

import numpy as np
from fastapi import WebSocketDisconnect

from app.service.api import ws as ws_api
from app.service.events import EventBus
from tests.fixtures.service import WS, offline_client


def test_publish_never_waits_for_a_slow_subscriber_and_counts_what_it_drops():
    async def scenario():
        bus = EventBus(slow_after_s=0.05)
        slow = bus.subscribe(maxsize=4)  # never read
        fast = bus.subscribe(maxsize=1000)
        got = []

        async def reader():
            while len(got) < 200:
                got.append(json.loads(await fast.get()))

        task = asyncio.create_task(reader())

        def publisher():
            for k in range(200):
                bus.publish("tick", {"k": k, "q": np.arange(3.0)})
                time.sleep(0.001)

        t0 = time.perf_counter()
        thread = threading.Thread(target=publisher)
        thread.start()
        while thread.is_alive():
            await asyncio.sleep(0.01)
        elapsed = time.perf_counter() - t0
        await asyncio.wait_for(task, 5)
        return elapsed, got, slow

    elapsed, got, slow = asyncio.run(scenario())
    assert [m["data"]["k"] for m in got] == list(range(200))  # in order, none lost
    assert got[0]["type"] == "tick" and got[0]["data"]["q"] == [0.0, 1.0, 2.0]
    assert slow.queue.qsize() == 4 and slow.dropped == 196
    assert slow.overflowed.is_set()
    assert elapsed < 2.0


def test_a_published_event_reaches_websocket_clients_as_json(tmp_path):
    with offline_client(tmp_path) as c:
        bus = c.app.state.runtime.events
        with c.websocket_connect(WS) as a, c.websocket_connect(WS) as b:
            assert a.receive_json()["type"] == "hello" and b.receive_json()["type"] == "hello"
            deadline = time.monotonic() + 5
            while bus.subscribers < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
            threading.Thread(target=bus.publish, args=("harvest.test", {"fruit": 3})).start()
            for ws in (a, b):
                m = ws.receive_json()
                assert m["type"] == "harvest.test" and m["data"] == {"fruit": 3}
                assert abs(m["time"] - time.time()) < 5
            a.send_text('{"type": "ping"}')
            assert a.receive_json()["type"] == "pong"
        deadline = time.monotonic() + 5
        while bus.subscribers and time.monotonic() < deadline:
            time.sleep(0.01)
        assert bus.subscribers == 0  # both unsubscribed on close


class _LeavingSocket:
    """A WebSocket whose client leaves just after ``hello``: the next send and the next receive
    both fail at once, so both of the handler's tasks end in the same loop turn."""

    def __init__(self, bus: EventBus):
        self.headers, self.query_params = {}, {}
        self.bus, self.sent = bus, []

    async def accept(self):
        pass

    async def send_text(self, text: str):
        if self.sent:
            raise WebSocketDisconnect(1000)
        self.sent.append(text)
        self.bus.publish("harvest.test", {})  # queued before the handler starts its tasks

    async def receive_text(self):
        raise WebSocketDisconnect(1000)


def test_a_client_that_leaves_leaves_no_task_error_unretrieved(tmp_path, caplog):
    with offline_client(tmp_path) as c:
        runtime = c.app.state.runtime
        sock = _LeavingSocket(runtime.events)
        asyncio.run(ws_api.ws(sock, runtime))
    gc.collect()
    assert json.loads(sock.sent[0])["type"] == "hello"
    assert runtime.events.subscribers == 0
    assert not [r for r in caplog.records if "never retrieved" in r.getMessage()]
