"""Harvest jobs in the service: one at a time, in a thread, recorded in the store.

A job holds the runtime's motion lock while it runs (so ``POST /home`` is refused), picks the
requested fruit with the :class:`app.harvest.controller.HarvestController`, records every
attempt (on the simulated rig with the motion-capture centre beside G, for the error) and
publishes ``harvest.*`` events: ``job_started``, ``state``, ``plan``, ``attempt_started``,
``attempt``, ``stop``, ``job_finished``.

Nothing is lost to a fault: the lock is released however the job ends; an attempt is stored
(``started``) before its first motion, and a store that refuses that keeps the arm still and
fails the job; its outcome and the job's end go through a
:class:`app.service.store.writes.WriteQueue`,
which keeps them, in order, until the database takes them.
"""

from __future__ import annotations

import datetime as dt
import functools
import logging
import threading
from collections.abc import Callable, Iterator, Sequence

import numpy as np
from sqlalchemy.exc import SQLAlchemyError

from app.harvest.controller import HarvestController
from app.harvest.layout import CellLayout
from app.harvest.phases import HarvestConfig
from app.service.events import EventBus
from app.service.perception import PerceptionSnapshot
from app.service.store.repository import Store
from app.service.store.writes import WriteQueue, first_line
from localisation.association import rough_centre
from localisation.detection.onnx import Detector
from localisation.localisers import Localiser
from localisation.registry import MethodRegistry
from robot.cell import Cell

log = logging.getLogger(__name__)


class JobRefused(RuntimeError):
    """A job cannot start now (another runs, unknown fruit, no cell); the message says why."""


class StoreUnavailable(RuntimeError):
    """The store refused a write that must come before the arm moves; nothing moved."""


class JobManager:
    """Harvest jobs on ``cell``: its methods from ``methods``, its records in ``store``, its
    events on ``events``, under ``motion_lock``; ``latest()`` is the newest perception snapshot
    (the fruit a job may name), ``truth()`` the simulator's motion-capture fruit (None on a
    real cell: evaluation only)."""

    def __init__(
        self,
        *,
        cell: Cell,
        methods: MethodRegistry,
        store: Store,
        events: EventBus,
        motion_lock: threading.Lock,
        session_id: int,
        layout: CellLayout,
        detector: Detector,
        config: HarvestConfig,
        latest: Callable[[], PerceptionSnapshot | None],
        truth: Callable[[], list[dict]] | None = None,
    ):
        self.methods, self.store, self.events = methods, store, events
        self.motion_lock, self.session_id = motion_lock, session_id
        self.latest, self.truth = latest, truth
        self.controller = HarvestController(
            cell,
            detector,
            _LazyLocalisers(methods),
            layout,
            config=config,
            on_event=self._on_event,
        )
        self._thread: threading.Thread | None = None
        self.current: int | None = None
        self._truth: list[float] | None = None
        self._rows: dict[str, int] = {}  # an attempt's key → its row, from its start
        self.writes = WriteQueue()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def submit(self, method: str, fruit_ids: Sequence[int] | None) -> int:
        self.methods.get(method)  # UnknownMethod / NotTrained before anything moves
        latch = self.controller.latch
        if latch.tripped:
            raise JobRefused(
                f"the cell is stopped ({latch.reason}): reset it first (POST /home, or resume "
                "or cancel the job that waits)"
            )
        if self.running or not self.motion_lock.acquire(blocking=False):
            raise JobRefused("the arm is busy (a harvest job or another motion)")
        try:
            targets = None if fruit_ids is None else self._targets(fruit_ids)
            try:
                job = self.store.create_job(
                    method=method,
                    request={"fruits": list(fruit_ids) if fruit_ids is not None else "all"},
                    session_id=self.session_id,
                )
            except SQLAlchemyError as e:
                raise StoreUnavailable(f"the store cannot record the job: {first_line(e)}") from e
            self.current = job.id
            self._thread = threading.Thread(
                target=self._run, args=(job.id, method, targets), name=f"harvest-job-{job.id}"
            )
            self._thread.start()
        except BaseException:
            self.current = None
            self.motion_lock.release()
            raise
        return job.id

    def _targets(self, fruit_ids: Sequence[int]) -> list[np.ndarray]:
        snap = self.latest()
        if snap is None:
            raise JobRefused("no perception yet: no fruit to choose from")
        fruits = snap.perception.fruits
        out = []
        for i in fruit_ids:
            if not 0 <= i < len(fruits) or fruits[i].fix is None:
                raise JobRefused(f"fruit {i} is not one the fixed camera sees now (GET /fruits)")
            out.append(rough_centre(fruits[i].fix.surface, self.controller.config.radius))
        return out

    def _run(self, job_id: int, method: str, targets: list[np.ndarray] | None) -> None:
        store, events = self.store, self.events
        status, error = "failed", None
        try:
            try:
                store.update_job(job_id, status="running")
            except SQLAlchemyError as e:
                raise StoreUnavailable(f"the store cannot start the job: {first_line(e)}") from e
            events.publish("harvest.job_started", {"job": job_id, "method": method})
            self.controller.harvest(method, targets)
            status = "cancelled" if self.controller.cancelled else "done"
        except Exception as e:
            log.exception("harvest job %d failed", job_id)
            error = f"{type(e).__name__}: {e}"
        finally:
            try:
                self.writes.submit(
                    f"job {job_id}'s end ({status})",
                    lambda: store.update_job(job_id, status=status, error=error),
                )
                events.publish("harvest.job_finished", {"job": job_id, "status": status})
            finally:
                self.current = None
                self.motion_lock.release()

    def _on_event(self, kind: str, data: dict) -> None:
        if kind == "plan":  # the fruit is still on the tree: its true centre, for the error
            self._truth = self._truth_near(data["G"])
        if kind == "attempt_started":  # raises: the attempt makes no motion, the job fails
            self._start_attempt(self.current, data)
        if kind == "attempt":  # stored as it happens: a crash later loses no attempt
            self._finish_attempt(self.current, data)
            self._truth = None
        self.events.publish(f"harvest.{kind}", data)

    def _start_attempt(self, job_id: int | None, a: dict) -> None:
        try:
            row = self.store.record_attempt(
                method=a["method"],
                outcome="started",
                job_id=job_id,
                session_id=self.session_id,
                started_at=dt.datetime.fromtimestamp(a["started_wall"], dt.UTC),
                detail={"key": a["key"], "target": a["target"], "retry": a["retry"]},
            )
        except SQLAlchemyError as e:
            raise StoreUnavailable(
                f"the store cannot record the attempt before it moves: {first_line(e)}"
            ) from e
        self._rows[a["key"]] = row.id

    def _finish_attempt(self, job_id: int | None, a: dict) -> None:
        truth = self._truth if a["g"] is not None else None
        started = dt.datetime.fromtimestamp(a["started_wall"], dt.UTC)
        wall = a["wall_time_s"]
        finished = started + dt.timedelta(seconds=wall) if wall else None
        detail = {
            "key": a["key"],
            "target": a["target"],
            "retry": a["retry"],
            "why": a["detail"],
            "cycle_time_s": a["cycle_time_s"],
            "timings_s": a["timings_s"],
        }
        store, row = self.store, self._rows.pop(a["key"], None)
        points = {"outcome": a["outcome"], "g": a["g"], "truth": truth, "finished_at": finished}
        if row is not None:
            write = functools.partial(store.finish_attempt, row, detail=detail, **points)
        else:  # its start was not stored (a controller driven without one)
            write = functools.partial(
                store.record_attempt,
                method=a["method"],
                job_id=job_id,
                session_id=self.session_id,
                started_at=started,
                detail=detail,
                **points,
            )
        self.writes.submit(f"attempt {a['key'][:8]} ({a['outcome']})", write)

    def _truth_near(self, g: Sequence[float]) -> list[float] | None:
        """The motion-capture centre nearest G on the simulated rig (evaluation only: a truth
        feed that does not answer leaves the error blank, never fails the attempt)."""
        if self.truth is None:
            return None
        from robot.sim.client import RigUnavailable

        try:
            fruits = self.truth()
        except RigUnavailable as e:
            log.warning("no motion-capture truth for this attempt: %s", e)
            return None
        best = min(fruits, key=lambda f: np.linalg.norm(np.subtract(f["centre"], g)), default=None)
        return best["centre"] if best is not None else None

    def stop(self) -> None:
        self.controller.stop()

    def cancel(self) -> None:
        self.controller.cancel()

    def close(self) -> None:
        if self.running:
            self.controller.stop()
            self.controller.cancel()
            self._thread.join(30)
        self.writes.close()


class _LazyLocalisers(dict):
    """The controller's localisers, looked up in the service's registry when used (so a model
    trained while the service runs is picked up)."""

    def __init__(self, registry: MethodRegistry):
        super().__init__()
        self.registry = registry

    def __contains__(self, name: object) -> bool:
        try:
            self.registry.get(name)
        except Exception:
            return False
        return True

    def __getitem__(self, name: str) -> Localiser:
        return self.registry.get(name)

    def __iter__(self) -> Iterator[str]:
        return iter(self.registry.enabled_names)
