"""The running service, in one object: rig, cell, loops, store, events, methods and training.

Routers get it as a dependency (``app.service.api.deps.RuntimeDep``) and never reach into globals.
:meth:`Runtime.start` opens everything in order on one :class:`contextlib.ExitStack` and
:meth:`Runtime.stop` closes it in reverse (loops, cell, own rig process, MQTT link, store).

Harvest jobs (:class:`~app.service.harvest_jobs.JobManager`, on a cell with a bin) hold
:attr:`motion_lock` while they move the arm, so ``POST /home`` refuses meanwhile;
:attr:`Runtime.harvest` is their controller, whose ``state`` ``/state`` shows.

The stop is the cell's latch (:mod:`robot.safety.estop`): :meth:`trip_stop` latches it at once (from
the event loop, never waiting on a thread), :meth:`stop_arm` halts the arm and the hand on a
thread of their own, and only the operator releases it (home, or resume / cancel a job).
Every motion the service makes goes through the guarded path (keep-out, limits, workspace).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from functools import partial
from typing import TYPE_CHECKING

import numpy as np

from app import __version__
from app.service.events import EventBus
from app.service.mqtt import MqttLink, start_link
from app.service.open_cell import CalibrationInfo, CellSite, open_cell
from app.service.perception import PerceptionLoop
from app.service.priority import raise_this_thread
from app.service.settings import Settings
from app.service.store import Heartbeat, Store
from app.service.telemetry import TelemetryLoop
from app.service.training_jobs import Trainer
from localisation.registry import MethodRegistry
from robot.cell import Cell

if TYPE_CHECKING:  # annotations only: these modules are imported where they are started
    from app.harvest.controller import HarvestController
    from app.service.harvest_jobs import JobManager
    from app.views.recording import SessionRecording
    from app.views.scene import Scene3D
    from robot.safety.guarded import GuardedArm

log = logging.getLogger(__name__)


class Busy(RuntimeError):
    """The arm is already being driven (a job or another motion)."""


class NoCell(RuntimeError):
    """The service runs without a cell, or the cell is not connected."""


class Runtime:
    """See the module docstring.

    Args:
        settings: the service settings.
        cell: an already built cell to use instead of opening the configured one (connected
            here if it is not; a test or a script that manages its own rig passes one).
        store: a store to use instead of opening ``settings.database_url``.
    """

    def __init__(self, settings: Settings, *, cell: Cell | None = None, store: Store | None = None):
        self.settings = settings
        self.cell = cell
        self.store = store
        self.site: CellSite | None = None  # where the cell stands (see CellSite); set at start
        self.calibration: CalibrationInfo | None = (
            CalibrationInfo(cell.calibration) if cell is not None else None
        )
        self.calibration_id: int | None = None
        self.events = EventBus(cell=settings.cell_id)
        self.mqtt: MqttLink | None = None  # the farm's broker, when settings.mqtt_url is set
        self.methods = MethodRegistry(settings.models_dir, settings.methods)
        self.perception: PerceptionLoop | None = None
        self.telemetry: TelemetryLoop | None = None
        self.trainer: Trainer | None = None
        self.harvest: HarvestController | None = None  # None without a cell or a bin
        self.scene: Scene3D | None = None  # when the 3D scene is on
        self.recording: SessionRecording | None = None  # when recording
        self.jobs: JobManager | None = None
        self.motion_lock = threading.Lock()
        self.guarded: GuardedArm | None = None  # how the service moves the arm
        # halts run here, never in the request thread pool (two: one may hang on a lost arm)
        self._halts = ThreadPoolExecutor(
            2,
            thread_name_prefix="estop",
            initializer=partial(raise_this_thread, what="the halt threads")
            if settings.stop_priority
            else None,
        )
        self._halt_lock = threading.Lock()
        self._halt_running: tuple[int, Future, Future] | None = None  # (releases, both futures)
        self.session_id: int | None = None
        self.started_at: float | None = None
        self._stack = contextlib.ExitStack()

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Open store, cell and loops; on any failure, close what was opened and raise."""
        s = self.settings
        s.check_exposure()
        try:
            self._open(s)
        except BaseException:
            self._stack.close()
            raise
        self.started_at = time.time()

    def _open(self, s: Settings) -> None:
        if self.store is None:
            self.store = Store.open(s.database_url, cell=s.cell_id)
            self._stack.callback(self.store.close)
        rig = None
        if self.cell is None:
            rig, self.cell, self.calibration = open_cell(s, self._stack)
        elif not self.cell.arm.is_connected:
            self._stack.enter_context(self.cell)
        self.site = CellSite.of(s, rig)
        if (c := self.calibration) is not None:
            self.calibration_id = self.store.record_calibration(
                source=c.calibration.source,
                T_base_fix=c.calibration.T_base_fix,
                T_flange_eih=c.calibration.T_flange_eih,
                calibrated_at=c.calibrated_at,
                meta=c.meta,
            )
        self.session_id = self.store.start_session(
            version=__version__,
            rig=s.rig,
            scenario=self.site.scenario,
            seed=self.site.seed,
            calibration_id=self.calibration_id,
            settings=s.describe(),
        )
        self._stack.callback(self.store.end_session, self.session_id)
        self.mqtt = start_link(self, self._stack)  # before close_interrupted: it stores outcomes
        self.store.close_interrupted(self.session_id)
        self._stack.enter_context(Heartbeat(self.store, self.harvest_state, s, self.session_id))
        for name in self.methods.untrained_enabled():
            log.warning("method %s is enabled but not trained: its estimates say so", name)
        self.trainer = Trainer(s.datasets_dir, s.models_dir, self.store, self.events)
        self._stack.callback(self.trainer.shutdown)
        if self.cell is not None:
            self._start_loops(s)

    def _start_loops(self, s: Settings) -> None:
        from localisation.detection.onnx import default_detector

        detector = default_detector(s.detector_model, score_threshold=s.detector_score)
        self.radius = self.site.radius
        self.perception = PerceptionLoop(
            self.cell.cameras,
            detector,
            self.methods.enabled,
            max_hz=s.perception_max_hz,
            radius=self.radius,
        )
        self.perception.start()
        self._stack.callback(self.perception.stop)
        self.telemetry = TelemetryLoop(
            self.cell.arm,
            self.cell.gripper,
            self.events,
            perception=self.perception,
            harvest_state=self.harvest_state,
            hz=s.telemetry_hz,
            motion_lock=self.motion_lock,
        )
        self.telemetry.start()
        self._stack.callback(self.telemetry.stop)
        layout = self.site.layout
        if layout is not None:
            from app.service.harvest_jobs import JobManager

            self.jobs = JobManager(
                cell=self.cell,
                methods=self.methods,
                store=self.store,
                events=self.events,
                motion_lock=self.motion_lock,
                session_id=self.session_id,
                layout=layout,
                detector=detector,
                config=self.site.harvest_config,
                latest=lambda: self.perception.latest,
                truth=self.site.truth,
            )
            self.harvest = self.jobs.controller
            self.guarded = self.harvest.arm
            self._stack.callback(self.jobs.close)
        else:
            log.warning("no PICKPOINT_BIN_POSITION: harvest jobs are disabled on this cell")
            from robot.safety.guarded import GuardedArm
            from robot.safety.keepout import KeepOut

            self.guarded = GuardedArm(self.cell.arm, KeepOut((), self.cell.kinematics))
        self._start_viewers(s)

    def _start_viewers(self, s: Settings) -> None:
        """The 3D scene and the session recording (:mod:`app.views.start`)."""
        if not (s.scene or s.record):
            return
        from app.views.snapshot import SceneSources, TruthFeed
        from app.views.start import start_views

        sources = SceneSources(
            robot=lambda: self.telemetry.robot if self.telemetry else None,
            snapshot=lambda: self.perception.latest if self.perception else None,
            methods=lambda: list(self.methods.enabled_names),
            truth=TruthFeed(self.site.truth) if self.site.truth is not None else None,
        )
        self.scene, self.recording = start_views(
            s, sources, self.session_id, self.events, self._stack
        )

    def stop(self) -> None:
        self._stack.close()
        self._halts.shutdown(wait=False, cancel_futures=False)
        log.info("service runtime stopped")

    # ------------------------------------------------------------------ state

    def harvest_state(self) -> str:
        # the controller's state; without one "idle", or "stopped" while the stop is latched
        if self.harvest is not None:
            return str(self.harvest.state)
        return "stopped" if self.cell is not None and self.cell.latch.tripped else "idle"

    def require_cell(self) -> Cell:
        if self.cell is None:
            raise NoCell("this service runs without a cell (PICKPOINT_RIG=none)")
        if not self.cell.arm.is_connected:
            raise NoCell("the cell is not connected")
        return self.cell

    def problems(self) -> list[str]:
        """What is wrong now (empty when all is well); ``/health`` is degraded when not empty."""
        out = self.mqtt.problems() if self.mqtt is not None else []
        if self.cell is None:
            return out if self.settings.rig == "none" else ["the cell is not open"]
        proc = self.site.process if self.site is not None else None
        if proc is not None and proc.poll() is not None:
            out.append(f"the rig process exited with code {proc.returncode}")
        for name, part in (("arm", self.cell.arm), ("hand", self.cell.gripper)):
            if not part.is_connected:
                out.append(f"the {name} is not connected (the robot was lost; reconnecting)")
        p = self.perception
        if p is not None and p.stalled:
            out.append(f"perception has not finished a cycle lately (last error: {p.last_error})")
        if self.telemetry is not None and self.telemetry.robot_error:
            out.append(f"robot: {self.telemetry.robot_error}")
        for thread in (self.perception, self.telemetry, self.scene):  # app.service.supervisor
            problem = thread.thread.problem() if thread is not None else None
            if problem:
                out.append(problem)
        problem = self.recording.problem() if self.recording is not None else None
        if problem:
            out.append(problem)
        if self.jobs is not None and self.jobs.writes.problem:
            out.append(self.jobs.writes.problem)
        return out

    # ------------------------------------------------------------------ motions

    def trip_stop(self, reason: str = "operator stop") -> tuple[Future, Future]:
        """Latch the cell's stop now (nothing starts after this returns), then halt the arm
        and the hand (and the harvest job) on a halt thread. Returns two futures: the first
        is done once the arm's motion is preempted (what ``POST /stop`` waits for), the
        second once the arm holds still (the seconds the halt took); each raises the halt's
        error, and the stop stays latched either way."""
        if self.cell is None:
            raise NoCell("this service runs without a cell (PICKPOINT_RIG=none)")
        latch = self.cell.latch
        latch.trip(reason)
        preempted: Future = Future()

        def halt() -> float:
            try:
                return self.stop_arm(on_preempted=lambda: preempted.set_result(True))
            except BaseException as e:
                if not preempted.done():
                    preempted.set_exception(e)
                raise

        with self._halt_lock:
            # a halt under way that began after the latch was last released covers this stop:
            # no motion can have started since (stops in a burst answer at once, not queued)
            running = self._halt_running
            if running is not None and not running[2].done() and running[0] == latch.releases:
                return running[1], running[2]
            held = self._halts.submit(halt)
            self._halt_running = (latch.releases, preempted, held)
        return preempted, held

    def stop_arm(self, *, on_preempted: Callable[[], None] | None = None) -> float:
        """Stop the harvest job (when there is one) and the arm, at once; always allowed.
        Returns the seconds the halt took."""
        if self.cell is None:
            raise NoCell("this service runs without a cell (PICKPOINT_RIG=none)")
        took = float("nan")
        try:
            if self.harvest is not None:  # latches and halts the cell first thing
                took = self.harvest.stop(on_preempted=on_preempted)
            else:
                took = self.cell.stop("operator stop", on_preempted=on_preempted)
            return took
        finally:
            self.events.publish("arm.stopped", {"reason": self.cell.latch.reason, "took_s": took})

    @property
    def home_q(self) -> np.ndarray:
        """Where ``POST /home`` goes: ``settings.home_q``, else the cell's (see
        :class:`~app.service.open_cell.CellSite`)."""
        return self.site.home_q.copy()

    def home_arm(self) -> dict:
        """Reset the stop and go home through the guarded path (keep-out, limits,
        workspace), then wait for the joints to settle; returns ``q_target``, the measured
        ``q`` (rad) and whether it ``settled``. A job stopped and waiting ends by going to
        its park instead (``q_target`` None: the job moves)."""
        cell = self.require_cell()
        home = self.home_q
        if self.jobs is not None and self.jobs.running:
            if str(self.harvest.state) != "stopped":
                raise Busy("a harvest job is running: stop it (or cancel it) first")
            self.harvest.home()  # the stopped job ends by going home (the controller's park)
            self.events.publish("arm.homing", {"job": self.jobs.current})
            return {"q_target": None, "q": cell.arm.state().q.tolist(), "settled": False}
        if not self.motion_lock.acquire(blocking=False):
            raise Busy("the arm is busy (a harvest job or another motion); stop it first")
        try:
            self.events.publish("arm.homing", {"q_target": home.tolist()})
            try:
                if self.harvest is not None:  # its state goes home too
                    done = self.harvest.home(home)
                else:
                    cell.latch.release("home")
                    target = self.guarded.move_joints(home)
                    settled = self.guarded.wait_settled()
                    done = {"q_target": target.tolist(), "q": cell.arm.state().q.tolist()}
                    done["settled"] = settled
            except Exception as e:
                self.events.publish("arm.error", {"action": "home", "error": str(e)})
                raise
            self.events.publish("arm.homed", done)
            return done
        finally:
            self.motion_lock.release()
