"""``POST /localise``'s work: parse, validate, locate and render a batch, large batches in a
process of their own.

A batch near the body limit (1000 observations, 0.8 MB) is ~130 ms of pydantic validation and
a few ms of JSON parsing that holds the interpreter lock whole. In the service's process that
work takes the lock, and on a loaded machine the CPU, from the event loop that answers
``POST /stop``: measured with ``pickpoint bench stop``, three clients posting such batches
alone put the stop's p99 at 155 ms. So a body over :data:`INLINE_MAX_BYTES` is handed, as the
bytes that came in, to one worker process (spawned, at a lower CPU priority,
:data:`WORKER_NICE`) that does everything and hands back the reply's bytes; smaller ones (a
few observations, the common case) are done in a thread as before, without the trip. Both
run :func:`compute`, one batch at a time each.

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
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

import numpy as np
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from starlette.concurrency import run_in_threadpool

from app.service.api.bodies import parse
from app.service.api.errors import json_safe
from app.service.api.schemas import LocaliseIn, LocaliseOut, ObservationIn
from app.service.perception import estimate_view
from localisation.observation import Observation
from localisation.registry import MethodRegistry, NotTrained, UnknownMethod

log = logging.getLogger(__name__)

INLINE_MAX_BYTES = 64 * 1024  # ~75 observations without clouds: a few ms, done in a thread
WORKER_NICE = 5  # the worker's CPU priority below the service's (the stop's) own

Reply = tuple[int, Any]  # (200, JSON bytes) | (422, errors) | (400/409/503, message)


def observation(o: ObservationIn) -> Observation:
    """The localisers' input from a request body (arrays as the pipeline builds them)."""

    def arr(v, shape=None):
        return None if v is None else np.asarray(v, dtype=np.float64).reshape(shape or (-1,))

    return Observation(
        c_fix=arr(o.c_fix),
        c_eih=arr(o.c_eih),
        T_base_fix=arr(o.T_base_fix, (4, 4)),
        T_base_eih=arr(o.T_base_eih, (4, 4)),
        ray_fix=arr(o.ray_fix),
        ray_eih=arr(o.ray_eih),
        cloud_fix=arr(o.cloud_fix, (-1, 3)),
        cloud_eih=arr(o.cloud_eih, (-1, 3)),
        radius=o.radius,
    )


def compute(registry: MethodRegistry, raw: bytes) -> Reply:
    """The reply to a ``/localise`` body: G for each observation with its ``method``, an
    unusable observation with its reason."""
    try:
        body = parse(LocaliseIn, raw)
    except RequestValidationError as e:
        return 422, [_small(err) for err in e.errors()]
    try:
        localiser = registry.get(body.method.value)
    except NotTrained as e:
        return 409, str(e)
    except UnknownMethod as e:  # the schema lists the methods; kept for a stale registry
        return 400, str(e)
    results = [estimate_view(localiser.locate(observation(o))) for o in body.observations]
    return 200, LocaliseOut(method=body.method.value, results=results).model_dump_json().encode()


def _small(err: dict) -> dict:
    """A validation error as the 422 handler will echo it (``input`` cut already), so that a
    bad 1000-item batch does not come back from the worker whole."""
    err = dict(err)
    if "input" in err:
        err["input"] = json_safe(err["input"])
    if "ctx" in err:
        err["ctx"] = jsonable_encoder(err["ctx"])
    return err


_registry: MethodRegistry | None = None  # the worker process's own


def _start_worker(models_dir: Path, methods: list[str]) -> None:
    global _registry
    os.nice(WORKER_NICE)
    _registry = MethodRegistry(models_dir, methods)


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

    async def run(self, raw: bytes) -> Reply:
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
                    initargs=(self.registry.models_dir, self.registry.enabled_names),
                )
            return self._pool

    def _replace(self, broken: ProcessPoolExecutor, why: str) -> None:
        with self._pool_lock:
            if self._pool is broken:
                self._pool = None
                log.error("the localise worker is gone (%s); starting a new one", why)
        broken.shutdown(wait=False, cancel_futures=True)
