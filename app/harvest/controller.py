"""The harvest controller: scan → observe → perceive → localise → plan → approach → grasp →
detach → place, for each fruit, with named outcomes, one retry where it helps, and an
emergency stop that halts the arm from any state.

The fixed camera's view is taken at the scan, with the arm parked out of it (at an observation
pose the arm stands between the fixed camera and the fruit), and fused with each eye-in-hand
view; the controller's home is that parking pose. It drives the cell only through
:class:`robot.safety.guarded.GuardedArm` (keep-out, then the arm's limit and workspace checks) and
the gripper; it sees the fruit only through the cameras and the calibration. Its state and every
attempt are published through ``on_event(type, data)`` (the service's event bus, the
recorder): types ``state``, ``attempt_started`` (before the attempt's first motion: a
listener that raises keeps the arm still and fails the job), ``attempt``, ``plan``, ``stop``.

The stop is the cell's latch (:mod:`robot.safety.estop`), not a flag of a job: :meth:`stop` trips it
and halts the arm; every motion and every state change of a job is refused while it holds, and
only the operator releases it (:meth:`resume`, :meth:`home`, :meth:`cancel`). State changes
take one lock, so a stop never races a transition.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from app.harvest.layout import CellLayout
from app.harvest.operator import OperatorCommands
from app.harvest.phases import AttemptPhases, HarvestConfig, reach_of
from app.harvest.states import (
    ALWAYS_ALLOWED,
    RETRYABLE,
    TOUCHED,
    Abort,
    Attempt,
    Outcome,
    State,
    check_transition,
    failure,
)
from localisation.association import rough_centre
from localisation.detection.base import Detector
from localisation.localisers import Localiser, NotLocated
from localisation.pipeline import perceive
from robot.arm.base import MotionStopped
from robot.cell import Cell
from robot.gripper.base import GripperStopped
from robot.kinematics import Q_PARK
from robot.safety.limits import LimitError

log = logging.getLogger(__name__)


class HarvestController:
    """See the module docstring; ``phases`` is the class of its :class:`AttemptPhases` (the
    tests give one that only moves a stand-in arm)."""

    def __init__(
        self,
        cell: Cell,
        detector: Detector,
        localisers: Mapping[str, Localiser],
        layout: CellLayout,
        *,
        config: HarvestConfig | None = None,
        on_event: Callable[[str, dict], None] | None = None,
        phases: type[AttemptPhases] = AttemptPhases,
    ):
        self.cell, self.detector, self.localisers = cell, detector, localisers
        self.layout, self.config = layout, config or HarvestConfig()
        self.latch = cell.latch
        self.arm = layout.guard(cell.arm)
        self.gripper = cell.gripper
        self.on_event = on_event or (lambda kind, data: None)
        self._state = State.IDLE
        self._state_lock = threading.RLock()
        self._job_running = False
        self.operator = OperatorCommands(self.latch)
        self._cancel = threading.Event()
        self.attempts: list[Attempt] = []
        self.phases = phases(
            cell=cell,
            arm=self.arm,
            detector=detector,
            localisers=localisers,
            layout=self.layout,
            config=self.config,
            on_event=self.on_event,
            step=self._set,
            state=lambda: self._state,
        )

    # ------------------------------------------------------------------ state

    @property
    def state(self) -> State:
        return self._state

    def _set(self, state: State) -> None:
        """Go to ``state``, unless the cell is stopped: then the state is STOPPED and
        :class:`MotionStopped` is raised (a stop between two motions halts nothing that moves,
        so the job must end its step here); a job that ends (IDLE) ends STOPPED instead."""
        with self._state_lock:
            if self.latch.tripped and state not in ALWAYS_ALLOWED:
                self._state = State.STOPPED
                if state is State.IDLE:
                    return
                raise MotionStopped(f"stopped by the operator before {state}")
            check_transition(self._state, state)
            self._state = state
            self.on_event("state", {"state": str(state)})

    def _to_stopped(self) -> None:
        with self._state_lock:
            self._state = State.STOPPED

    # ------------------------------------------------------------------ operator

    def stop(self, *, on_preempted: Callable[[], None] | None = None) -> float:
        """Emergency stop from any thread: the cell's latch trips and the arm halts at once
        (before any lock of the controller is taken); a running job waits for the operator
        (:meth:`resume`, :meth:`home`, :meth:`cancel`). Returns the seconds the halt took."""
        prev, took = self._state, float("nan")
        try:
            took = self.cell.stop("operator stop", on_preempted=on_preempted)
        finally:
            self.operator.void()  # a command given before this stop does not undo it
            self._to_stopped()
            self.on_event("stop", {"from_state": str(prev), "took_s": took})
            log.warning("emergency stop (from %s) in %.0f ms", prev, took * 1e3)
        return took

    def resume(self) -> None:
        self.operator.give("resume")

    @property
    def cancelled(self) -> bool:
        """The last job was cancelled."""
        return self._cancel.is_set()

    def cancel(self) -> None:
        """End the running job: after the current fruit, or at once when it waits stopped."""
        self._cancel.set()
        self.operator.give("cancel")

    def home(self, q: np.ndarray | None = None) -> dict | None:
        """Send the arm home: a stopped job ends by going home (to the park; the job does it:
        None); with no job, release the stop and move to ``q`` (default the park) now, through
        the guarded path, and return ``q_target``, ``q`` and ``settled``."""
        if self._job_running:
            self.operator.give("home")
            return None
        self.latch.release("home")
        target = self._go_home(Q_PARK if q is None else q)
        settled = self.arm.wait_settled()
        return {"q_target": target.tolist(), "q": self.arm.state().q.tolist(), "settled": settled}

    # ------------------------------------------------------------------ jobs

    def scan(self) -> list[np.ndarray]:
        """Park the arm out of the fixed camera's view and find the fruit: rough centres, in
        picking order. The frame is kept for the attempts that follow."""
        self.arm.move_joints(Q_PARK, dynamics_factor=self.config.transit_factor)
        self.arm.wait_settled()
        frame = self.cell.capture(cameras=("fix",))["fix"]
        seen = perceive({"fix": frame, "eih": None}, self.detector, radius=self.config.radius)
        targets = [rough_centre(f.fix.surface, self.config.radius) for f in seen.fruits if f.fix]
        targets.sort(key=lambda c: (c[1], -c[2]))  # sweep across, top first
        self.phases.scanned(frame, targets)
        return targets

    def harvest(self, method: str, targets: Sequence[np.ndarray] | None = None) -> list[Attempt]:
        """Pick ``targets`` (rough centres; default: all the fixed camera sees) with ``method``,
        then go home. Returns the attempts made (retries included). A stopped cell (before or
        during the job) makes it wait for the operator; an unexpected error leaves the state
        FAULT and is raised, after the attempt it ended is published."""
        if method not in self.localisers:
            raise ValueError(f"unknown method {method!r}; enabled: {sorted(self.localisers)}")
        with self._state_lock:
            if self._job_running:
                raise RuntimeError(f"a harvest is already running (state {self._state})")
            self._job_running = True
        self._cancel.clear()
        done: list[Attempt] = []
        queue: list[np.ndarray] | None = None
        deferred: set[int] = set()  # queue places put off once (picked after the others)
        i = 0
        try:
            while True:
                try:
                    if self._state is not State.SCANNING:
                        self._set(State.SCANNING)
                    if queue is None:
                        seen = self.scan()  # also the fixed camera's view for the attempts
                        queue = list(targets) if targets is not None else seen
                        log.info("harvest with %s: %d targets", method, len(queue))
                    if i >= len(queue) or self._cancel.is_set():
                        self._go_home()
                        return done
                    attempts = self.pick(
                        np.asarray(queue[i], float), method, may_defer=i not in deferred
                    )
                    done += attempts
                    if attempts[-1].outcome is Outcome.DEFERRED:
                        deferred.add(len(queue))
                        queue.append(queue[i])
                    if attempts[-1].outcome is not Outcome.STOPPED:
                        i += 1
                        continue
                except (MotionStopped, GripperStopped):  # stopped while scanning or homing
                    self._to_stopped()
                cmd = self.operator.wait()
                if cmd == "cancel":
                    self._set(State.IDLE)
                    return done
                if cmd == "home":
                    i = len(queue or [])
                    queue = queue or []
                # "resume": the same fruit again (or the scan, if that was stopped)
        except Exception:
            with self._state_lock:
                if self._state is not State.STOPPED:
                    self._state = State.FAULT
            raise
        finally:
            self._job_running = False

    def pick(self, target: np.ndarray, method: str, *, may_defer: bool = False) -> list[Attempt]:
        """One fruit: an attempt and, when the outcome is worth it, one retry. Outside a job
        (after :meth:`scan`) it is a job of one fruit that ends idle, or stopped. With
        ``may_defer`` (and ``config.defer_brushing``), a fruit whose way in brushes another
        fruit ends ``deferred`` before the hand moves in: pick the others first."""
        if self._state in (State.IDLE, State.STOPPED, State.FAULT):
            self._set(State.SCANNING)  # refused (MotionStopped) while the cell is stopped
        out = []
        self.phases.new_target(may_defer=may_defer)
        side_view = False
        for retry in (0, 1):
            a = self._attempt(target, method, retry, side_view)
            out.append(a)
            if a.outcome not in RETRYABLE or retry == 1:
                break
            # a retry looks again where the fruit was located, from the same kind of view; a
            # fruit the arm camera did not see is looked for from the side and above instead
            if a.g is not None:
                target = np.asarray(a.g, dtype=float)
            side_view = a.g is None
            if a.outcome in TOUCHED:  # the fruit swung, or fell: where is it now?
                target = self._find_again(target)
                if target is None:
                    break
        if not self._job_running and self._state is State.SCANNING:
            self._set(State.IDLE)
        return out

    def _find_again(self, near: np.ndarray) -> np.ndarray | None:
        """After a try that touched the fruit: scan again (the arm parks, the fruit stops
        swinging) and return the fruit still within the target gate of ``near``, or None
        when there is none: fallen, or pushed away. (With twice the gate, the trial's retry
        picked a neighbour 12 cm off.)"""
        gate = self.config.target_gate
        seen = [t for t in self.scan() if np.linalg.norm(t - near) < gate]
        if not seen:
            log.info("no fruit near %s any more (fallen?): no retry", np.round(near, 3).tolist())
            return None
        return min(seen, key=lambda t: float(np.linalg.norm(t - near)))

    # ------------------------------------------------------------------ one attempt

    def _attempt(self, target: np.ndarray, method: str, retry: int, side_view: bool) -> Attempt:
        a = Attempt(target=target.tolist(), method=method, retry=retry, started_wall=time.time())
        t_robot0, t_wall0 = self.arm.state().time_s, time.monotonic()
        self.on_event("attempt_started", a.as_json())  # stored before anything moves
        phase = [t_robot0]

        def mark(name: str) -> None:
            now = self.arm.state().time_s
            a.timings_s[name] = a.timings_s.get(name, 0.0) + now - phase[0]
            phase[0] = now

        phases, plan, unexpected = self.phases, None, None
        phases.mark = mark  # (place marks the carry)
        try:
            fruit, result, a.extra["views"] = phases.look(target, method, side_view, mark)
            self._set(State.LOCALISING)
            if isinstance(result, NotLocated):
                raise Abort(Outcome.NOT_LOCATED, result.reason)
            G = np.asarray(result.g)
            a.g = G.tolist()
            if (reach := reach_of(result)) is not None:
                a.extra["reach_95_mm"] = round(reach * 1e3, 2)
            self._set(State.PLANNING)
            plan = phases.plan(
                G, rough_centre(fruit.eih.surface, self.config.radius), size=result.size
            )
            a.extra["opening_mm"] = round(phases.opening * 1e3, 1)  # how wide the hand goes in
            mark("plan")  # (with the localisation)
            self._set(State.APPROACHING)
            phases.approach(plan)
            mark("approach")
            self._set(State.GRASPING)
            a.extra["grasp_width_m"] = phases.grasp(plan)
            mark("grasp")
            self._set(State.DETACHING)
            phases.detach(plan)
            mark("detach")
            self._set(State.PLACING)
            phases.place()
            mark("place")
            a.outcome = Outcome.PICKED
            a.cycle_time_s = self.arm.state().time_s - t_robot0
            a.wall_time_s = time.monotonic() - t_wall0
        except Exception as e:  # every failure is an outcome; an unforeseen one fails the job
            a.outcome, a.detail = failure(e)
            unexpected = e if a.outcome is Outcome.ERROR else None
        if self.latch.tripped:
            a.outcome = Outcome.STOPPED
        # published (and stored) before anything else may fail or move
        where = np.round(target, 3).tolist()
        log.info("attempt at %s with %s: %s %s", where, method, a.outcome, a.detail)
        self.attempts.append(a)
        self.on_event("attempt", a.as_json())
        if unexpected is not None:
            raise unexpected
        if a.outcome is Outcome.STOPPED:
            self._to_stopped()
            return a
        if a.outcome is Outcome.REFLEX:
            phases.recover_reflex(plan)
        elif a.outcome is Outcome.ARM_LOST:
            phases.reconnect()
        elif a.outcome is not Outcome.PICKED:
            phases.back_off(plan)
        self._set(State.SCANNING)
        return a

    def _go_home(self, q: np.ndarray = Q_PARK) -> np.ndarray:
        """Home through the guarded path (keep-out, limits, workspace); the joint target."""
        self._set(State.HOMING)
        try:
            target = self.arm.move_joints(q, dynamics_factor=self.config.transit_factor)
        except LimitError:
            self._set(State.IDLE)  # refused before anything moved: where it was
            raise
        except BaseException:  # stopped, or the arm failed: never left "homing"
            with self._state_lock:
                self._state = State.STOPPED if self.latch.tripped else State.FAULT
            raise
        self._set(State.IDLE)  # a stop while homing leaves the state STOPPED (raised above)
        return target
