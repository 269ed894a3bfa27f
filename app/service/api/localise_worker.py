"""Where ``POST /localise``'s work (:mod:`app.service.api.localise_batch`) runs: on the event
loop, in a thread, or in a process of its own, by the size of the body.

A body of a few observations (at most :data:`LOOP_MAX_BYTES`) is answered on the event loop,
where a thread's hand-over would cost more than the work (a tenth of a millisecond), unless
it needs a learner's model loaded first (:meth:`MethodRegistry.ready`) or the fast reader
declines it (pydantic then judges it): those go to a thread, as do bodies up to
:data:`INLINE_MAX_BYTES`. A larger one is handed, as the bytes that came in, to one worker
process (spawned, at a lower CPU priority, :data:`WORKER_NICE`) that does everything and hands
back the reply's bytes: a batch near the body limit (1000 observations, 0.8 MB) is parsed
in one call that holds the interpreter lock for milliseconds, and in the service's process
that would take the lock, and on a loaded machine the CPU, from the event loop that answers
``POST /stop``. When a batch was ~130 ms of pydantic validation, three clients posting such
batches in the service's process put the stop's p99 at 155 ms (``pickpoint bench stop``); read
with orjson into arrays a batch is ~15 ms, and every batch in a thread still put it at
~150 ms (median 33 ms) under that load, where with the worker it stays as it was (p99
26–52 ms over four runs, 28–41 ms before the fast path, alone 22–60 ms: the 2-core VM's
noise; medians 7–8 ms), while the load got 2–17 times more batches answered. The thread and
the process each run one batch at a time.

The worker holds its own :class:`~localisation.registry.MethodRegistry` over the same models folder,
so it serves the same localisers and reloads a learner retrained meanwhile. A worker that dies
(killed, out of memory) is replaced: the batch it was computing is answered 503, one that
finds it dead before it starts goes to the new one.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import os
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from starlette.concurrency import run_in_threadpool

from app.service.api.localise_batch import Reply, answer, compute, read
from localisation.registry import MethodRegistry

log = logging.getLogger(__name__)

LOOP_MAX_BYTES = 8 * 1024  # ~10 observations without clouds: ~0.1 ms, on the event loop
INLINE_MAX_BYTES = 64 * 1024  # ~75 observations without clouds: a few ms, done in a thread
WORKER_NICE = 5  # the worker's CPU priority below the service's (the stop's) own
PARENT_CHECK_S = 0.5  # how often the worker looks for the service that started it


_registry: MethodRegistry | None = None  # the worker process's own


def _start_worker(models_dir: Path, methods: list[str], service: int) -> None:
    global _registry
    os.nice(WORKER_NICE)
    _watch_parent(service)
    _registry = MethodRegistry(models_dir, methods)


def _watch_parent(parent: int, period: float = PARENT_CHECK_S) -> None:
    """End this worker when the service that started it, process ``parent``, is gone. A
    service killed outright (``kill -9``, the out-of-memory killer) never closes the pool, and
    the worker, which holds both ends of its call queue, would wait on it for ever: one orphan
    of some 300 MB per restart (seen after the test suite's killed services). The service
    passes its own pid: asked here, ``os.getppid()`` is already init's when the service died
    while the worker was still importing, and that worker was never let go."""

    def watch() -> None:  # (a daemon thread: it ends with the process)
        while os.getppid() == parent:
            time.sleep(period)
        os._exit(0)  # nothing of the worker's is worth keeping; its parent is not there to ask

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _in_worker(raw: bytes) -> Reply:
    assert _registry is not None, "the worker was started without its registry"
    return compute(_registry, raw)


def _ready() -> int:
    return os.getpid()


class LocaliseWorker:
    """Runs :func:`compute` for the ``/localise`` route: inline under a lock for a small body,
    in the worker process for a large one. The process starts on the first large batch, or
    at :meth:`warm`; :meth:`close` ends it."""

    def __init__(self, registry: MethodRegistry):
        self.registry = registry
        self._pool: ProcessPoolExecutor | None = None
        self._pool_lock = threading.Lock()
        self._inline_lock = threading.Lock()

    def warm(self) -> Future:
        """Start the worker now (it takes a few seconds to import); the future gives its pid."""
        return self._current().submit(_ready)

    def quick(self, raw: bytes) -> bytes | None:
        """The 200 reply's bytes for a body answered on the event loop (small, taken by the
        fast reader, its method ready); None for any other body, or another reply."""
        if len(raw) > LOOP_MAX_BYTES:
            return None
        body = read(raw)  # None: one for pydantic to judge, in the thread
        if body is None or not self.registry.ready(body[0]):
            return None
        status, value = answer(self.registry, *body)
        return value if status == 200 else None

    async def run(self, raw: bytes) -> Reply:
        if len(raw) <= LOOP_MAX_BYTES:
            body = read(raw)  # None: one for pydantic to judge, in the thread
            if body is not None and self.registry.ready(body[0]):
                return answer(self.registry, *body)
        if len(raw) <= INLINE_MAX_BYTES:
            return await run_in_threadpool(self._inline, raw)
        pool = self._current()
        try:
            future = pool.submit(_in_worker, raw)
        except BrokenProcessPool:  # it died before this batch: the batch goes to a new one
            self._replace(pool, "it was found dead")
            pool = self._current()
            future = pool.submit(_in_worker, raw)
        try:
            return await asyncio.wrap_future(future)
        except BrokenProcessPool:
            self._replace(pool, "it died while computing a batch")
            return 503, (
                "the localise worker died while computing this batch (killed, or out of "
                "memory); a new one takes the next batch"
            )

    def close(self) -> None:
        with self._pool_lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    def _inline(self, raw: bytes) -> Reply:
        with self._inline_lock:
            return compute(self.registry, raw)

    def _current(self) -> ProcessPoolExecutor:
        with self._pool_lock:
            if self._pool is None:
                self._pool = ProcessPoolExecutor(
                    max_workers=1,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=_start_worker,
                    initargs=(
                        self.registry.models_dir,
                        self.registry.enabled_names,
                        os.getpid(),
                    ),
                )
            return self._pool

    def _replace(self, broken: ProcessPoolExecutor, why: str) -> None:
        with self._pool_lock:
            if self._pool is broken:
                self._pool = None
                log.error("the localise worker is gone (%s); starting a new one", why)
        broken.shutdown(wait=False, cancel_futures=True)
