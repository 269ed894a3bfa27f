"""One harvest attempt's phases: observe, perceive, plan, approach, grasp, detach, place, and
backing off after a failure.

:class:`AttemptPhases` moves the arm for one fruit and decides each phase's outcome;
:class:`~app.harvest.controller.HarvestController` (states, jobs, the operator, the stop) owns
one and calls its phases in order. What the phases drive and read is given to it by name (the
cell, the guarded arm, the detector, the localisers, the layout, the config, the event sink,
and the controller's state and step); what they learn of the tree and the target along the
way (the frames, the plan, the obstacles, the blocked ways in) is theirs. A phase that fails
raises :class:`Abort` with the attempt's outcome.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from app.harvest.config import RELEASED, TWIST_DEG, HarvestConfig
from app.harvest.layout import CellLayout
from app.harvest.planning import PlanError, observation_views, plan_pick, straight_in
from app.harvest.recovery import Recovery
from app.harvest.release import bin_pose, quickest_bin_pose
from app.harvest.states import Abort, NotSeen, Outcome, State
from app.harvest.world import Sightings, attempt_world
from localisation import geometry as g
from localisation.association import rough_centre
from localisation.detection.base import Detector
from localisation.localisers import Localiser, Located, Result
from localisation.obstacles import Obstacles
from localisation.pipeline import FruitEstimate, perceive
from localisation.types import RGBDFrame
from localisation.uncertainty import reach_95
from robot.cell import Cell
from robot.gripper.base import HOLDING_MIN_WIDTH, Gripper
from robot.kinematics import FR3Kinematics
from robot.planning.grasp import GraspPlan
from robot.planning.viewpoints import NoViewpoint, Viewpoint
from robot.safety.guarded import GuardedArm
from robot.safety.limits import LimitError
from robot.safety.world_model import WorldModel

log = logging.getLogger(__name__)

TREE_FRAME_MOVED = 0.05  # rad: an arm moved this far since the frame at the bin was taken
PRESHAPE_TOLERANCE = 0.002  # m: a hand this near the width it goes in at is not moved


def reach_of(result: Result) -> float | None:
    """How far off (m) a located G's true centre may be (its 95 % region's longest
    semi-axis); None for a method that gives no covariance, or no G."""
    if isinstance(result, Located) and result.covariance is not None:
        return reach_95(result.covariance)
    return None


class AttemptPhases(Recovery):
    """See the module docstring. ``step(state)`` moves the controller to a state (raising
    :class:`~robot.arm.base.MotionStopped` when the cell is stopped), ``state()`` reads it."""

    def __init__(
        self,
        *,
        cell: Cell,
        arm: GuardedArm,
        detector: Detector,
        localisers: Mapping[str, Localiser],
        layout: CellLayout,
        config: HarvestConfig,
        on_event: Callable[[str, dict], None],
        step: Callable[[State], None],
        state: Callable[[], State],
    ):
        self.cell, self.arm, self.detector, self.localisers = cell, arm, detector, localisers
        self.layout, self.config, self.on_event = layout, config, on_event
        self.step, self.state = step, state
        self.scan_frame = None  # the fixed camera's view at the last scan
        self.seen = Sightings()  # the frames this attempt saw the tree in
        self.view_approach: tuple[float, float] | None = None  # the grasp axis it is on
        self.obstacles: Obstacles | None = None  # what the last plan kept the hand clear of
        self.last_plan: GraspPlan | None = None
        self.blocked: list[np.ndarray] = []  # approach axes blocked at this target
        self.may_defer = False  # this pick may put off a fruit whose way in brushes another
        self.mark: Callable[[str], None] = lambda phase: None  # the attempt's (see look)
        self.upcoming: list[np.ndarray] = []  # the last scan's targets, in picking order
        self.target: np.ndarray | None = None  # the fruit looked for
        self.opening = config.opening_for(None)  # how wide the hand goes in (plan sets it)
        self.next_view: tuple[np.ndarray, Viewpoint] | None = None  # (see _plan_next_view)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="tree-frame")
        # the fixed camera's frame taken at the bin, and where the arm was (see _tree_now)
        self.tree_frame: tuple[Future[dict[str, RGBDFrame]], np.ndarray] | None = None

    @property
    def gripper(self) -> Gripper:
        return self.cell.gripper

    @property
    def kin(self) -> FR3Kinematics:
        return self.cell.kinematics

    def new_target(self, *, may_defer: bool) -> None:
        """Forget what the last target taught (its blocked ways in) before a new pick."""
        self.blocked = []
        self.may_defer = may_defer and self.config.defer_brushing

    def look(
        self, target: np.ndarray, method: str, side_view: bool, mark: Callable[[str], None]
    ) -> tuple[FruitEstimate, Result, int]:
        """Observe, perceive and locate until the arm camera sees the target and ``method``
        locates it surely enough: from each of :func:`observation_views` in turn (up to
        ``config.max_views``). Returns the fruit, its G (or why not) and the views it took.

        A G whose 95 % region reaches further than ``config.reach_another_view`` (the open
        hand's margin either side of the fruit) is looked at again from the next view, and a
        method that can (``locate_views``) then fits every view so far at once; after the
        last, the surest G seen is the one returned. ``mark(phase)`` adds the robot time
        since the last mark to a phase."""
        unsure: tuple[float, FruitEstimate, Result, int, tuple[float, float] | None] | None = None
        taken, seen = 0, []
        localiser = self.localisers[method]
        fuse = getattr(localiser, "locate_views", None)  # one fit of every view (shape_fit)
        for fruit, n in self._sightings(target, method, side_view, mark):
            taken = n
            seen.append(fruit.observation)
            result = fuse(seen) if fuse and len(seen) > 1 else localiser.locate(seen[-1])
            reach = reach_of(result)
            if reach is None or reach <= self.config.reach_another_view:
                return fruit, result, n
            log.info(
                "view %d: %s's G may be %.1f mm off (95 %%): looking again",
                n,
                method,
                reach * 1e3,
            )
            if unsure is None or reach < unsure[0]:
                unsure = (reach, fruit, result, n, self.view_approach)
        assert unsure is not None  # (_sightings raises when it saw the target from no view)
        reach, fruit, result, n, self.view_approach = unsure  # (the grasp axis of that view)
        if reach > self.config.reach_refused:
            raise Abort(
                Outcome.NOT_LOCATED,
                f"{method}'s G may be {reach * 1e3:.1f} mm off (95 %) from every view: "
                f"over the {self.config.reach_refused * 1e3:.0f} mm an attempt may risk",
            )
        log.info("the surest G of the views is view %d's (%.1f mm, 95 %%)", n, reach * 1e3)
        return fruit, result, taken

    def _sightings(
        self, target: np.ndarray, method: str, side_view: bool, mark: Callable[[str], None]
    ) -> Iterator[tuple[FruitEstimate, int]]:
        """The target as the arm camera sees it from each view that reaches it, with the view's
        number (1-based); raises (unseen, unreachable) when no view has seen it by the end."""
        views, self.target = self._views(target, side_view), target
        seen_any = False
        pre, self.next_view = self.next_view, None  # (planned during the last carry)
        if pre is not None and (side_view or not np.allclose(pre[0], target)):
            pre = None  # planned for another fruit than the one picked now
        # the tree as it is now, from where the arm is: at the bin or parked, out of the way
        self.seen = self._tree_now()
        self.set_world(target, target)  # the views are checked against the tree as seen so far
        unseen: Abort | None = None
        for n, plan_view in enumerate(views):
            if self.state() is not State.OBSERVING:  # (a view that cannot be planned stays)
                self.step(State.OBSERVING)
            try:
                vp = pre[1] if n == 0 and pre else plan_view(self.arm.state().q)
                self.arm.keepout.check_configuration(vp.q, "observation pose refused")
                # (the guard checks the whole robot on the way: a refused view, the next one)
                self.arm.move_joints(vp.q, dynamics_factor=self.config.transit_factor)
            except (NoViewpoint, LimitError) as e:
                log.info("view %d of %s: %s", n + 1, np.round(target, 3).tolist(), e)
                continue
            self.view_approach = vp.approach
            self.arm.wait_settled(tolerance_rad=self.config.view_settle_rad)
            mark("observe")
            self.step(State.PERCEIVING)
            try:
                fruit = self.find_in_view(target, method)
            except NotSeen as e:
                log.info("view %d: %s; looking from elsewhere", n + 1, e.detail)
                unseen = e
                continue
            finally:
                mark("perceive")
            seen_any = True
            yield fruit, n + 1
        if not seen_any:
            raise unseen or Abort(Outcome.UNREACHABLE, "no observation pose reaches the target")

    def _views(self, target: np.ndarray, side_view: bool) -> list[Callable]:
        cal = self.cell.calibration
        return observation_views(
            self.kin,
            target,
            cal.T_flange_eih,
            cal.T_base_fix[:3, 3],
            side_view=side_view,
            first=self.config.observe,
        )[: self.config.max_views]

    def scanned(self, frame: RGBDFrame, targets: list[np.ndarray]) -> None:
        """A scan saw the tree in ``frame`` and found ``targets`` (in picking order)."""
        self.scan_frame, self.upcoming = frame, list(targets)
        self.forget_tree()  # (fruit may have been put back since the last place)

    def _plan_next_view(self, q_at_bin: np.ndarray) -> None:
        """The first view of the scan's next fruit after this one, from ``q_at_bin``: planned
        while the arm carries this one to the bin (look() takes it if that fruit is next)."""
        self.next_view = None
        if self.target is None:
            return
        at = [i for i, t in enumerate(self.upcoming) if np.allclose(t, self.target)]
        if not at or at[0] + 1 >= len(self.upcoming):
            return
        nxt = self.upcoming[at[0] + 1]
        try:
            self.next_view = (nxt, self._views(nxt, side_view=False)[0](q_at_bin))
        except Exception as e:  # only a head start: look() plans it again, and the others
            log.info("no first view of the next fruit from the bin: %s", e)

    def find_in_view(self, target: np.ndarray, method: str) -> FruitEstimate:
        """The target in the arm camera's view now, fused with the scan's fixed view."""
        if self.scan_frame is None:
            raise RuntimeError("scan() before the first attempt: no fixed-camera view")
        frames = {"fix": self.scan_frame, **self.cell.capture(cameras=("eih",))}
        r, gate = self.config.radius, self.config.target_gate
        seen = perceive(frames, self.detector, radius=r, gate=gate)
        self.seen.view = frames["eih"]  # what the plan avoids is seen in it

        def dist(f: FruitEstimate, cam: str) -> float:
            s = getattr(f, cam)
            return (
                np.inf if s is None else float(np.linalg.norm(rough_centre(s.surface, r) - target))
            )

        near_eih = [f for f in seen.fruits if dist(f, "eih") < gate]
        if not near_eih:
            if any(dist(f, "fix") < gate for f in seen.fruits):
                nearest = min((dist(f, "eih") for f in seen.fruits), default=np.inf)
                raise NotSeen(
                    Outcome.SINGLE_CAMERA,
                    "only the fixed camera sees the target"
                    + (
                        f" (the nearest arm-camera fruit is {nearest * 1e3:.0f} mm off)"
                        if np.isfinite(nearest)
                        else " (the arm camera sees no fruit)"
                    ),
                )
            n = len(seen.detections.get("eih", []))
            raise NotSeen(Outcome.NO_DETECTION, f"no fruit at the target ({n} eye-in-hand boxes)")
        fruit = min(near_eih, key=lambda f: dist(f, "eih"))
        needs = getattr(self.localisers[method], "cameras", ("fix", "eih"))
        if "fix" in needs and fruit.fix is None:
            raise Abort(Outcome.SINGLE_CAMERA, "only the eye-in-hand camera sees the target")
        return fruit

    def plan(self, G: np.ndarray, seen: np.ndarray, size: float | None = None) -> GraspPlan:
        """The plan to pick the fruit at ``G``; ``seen`` is its rough centre from the arm
        camera's surface point (what lies near it is the fruit too, however far off G is);
        ``size``, its largest semi-axis where the localiser fitted one, sets how wide the hand
        goes in (:meth:`HarvestConfig.opening_for`), planned and checked at that width."""
        self.opening = self.config.opening_for(size)
        world = self.set_world(G, seen)
        try:
            plan = plan_pick(
                self.kin,
                self.arm.keepout,
                self.cell.arm.workspace,
                G,
                self.arm.state().q,
                avoid=self.blocked,
                obstacles=self.obstacles,
                radius=self.config.radius,
                prefer=self.view_approach,
                world=world,
                robot=self.arm.checker.robot,
                opening=self.opening,
            )
        except PlanError as e:
            raise Abort(Outcome.UNREACHABLE if e.unreachable else Outcome.REFUSED, str(e)) from e
        self.last_plan = plan
        self.on_event("plan", plan.as_json())
        if plan.fruit_hits and self.may_defer:
            raise Abort(
                Outcome.DEFERRED,
                f"the way in brushes another fruit ({plan.fruit_hits} points): picked after "
                "the others, which may be that fruit",
            )
        return plan

    def set_world(self, G: np.ndarray, seen: np.ndarray) -> WorldModel:
        """What the cameras saw around G becomes ``obstacles`` and, with the zones, the world
        every guarded motion is checked against."""
        self.obstacles = self.seen.obstacles_near(self.kin, G, seen, self.config.radius)
        world = attempt_world(self.obstacles, self.arm.keepout)
        self.arm.checker.set_world(world)
        return world

    def approach(self, plan: GraspPlan) -> None:
        self.preshape()
        state = self.arm.state()
        ws = self.cell.arm.workspace
        if not straight_in(self.kin, ws, plan, state.q, state.T_base_tcp, self.arm.checker):
            self.arm.move_joints(plan.q_pregrasp, dynamics_factor=self.config.transit_factor)
        self.arm.move_linear(plan.T_grasp, dynamics_factor=self._near_tree_factor(plan))
        # the closing hand tolerates a tremor and the last millimetres
        self.arm.wait_settled(
            tolerance_rad=5e-3, timeout=0.5, until=_near(plan.G, self.config.grasp_ready)
        )
        short = np.linalg.norm(self.arm.state().T_base_tcp[:3, 3] - plan.G)
        if short > self.config.approach_tolerance:  # a branch held the hand back
            self.blocked.append(plan.axis)
            raise Abort(Outcome.BLOCKED, f"the hand stopped {short * 1e3:.0f} mm short of G")

    def preshape(self) -> None:
        """Open (or close) the empty hand to the width it goes in at, checked at it from now
        on."""
        if abs(self.gripper.width() - self.opening) > PRESHAPE_TOLERANCE:
            self.gripper.move(self.opening)
        self.arm.checker.hold(None, opening=self.opening)

    def _near_tree_factor(self, plan: GraspPlan) -> float:
        """The dynamics factor of the straight motions in and out: slowed where the hand
        brushes another fruit, which a slow hand pushes aside and a fast one knocks off."""
        if plan.fruit_hits:
            return min(self.config.approach_factor, self.config.brushing_factor)
        return self.config.approach_factor

    def grasp(self, plan: GraspPlan) -> float:
        g = self.gripper.grasp(force=self.config.grasp_force)
        if not g.grasped:
            raise Abort(Outcome.MISSED_GRASP, f"the hand closed to {g.width_m * 1e3:.1f} mm")
        widest = 2 * self.config.radius * self.config.max_width_ratio
        if g.width_m > widest:  # a leaf or twig between finger and fruit: it would slip out
            self.open_hand()
            self.blocked.append(plan.axis)
            raise Abort(
                Outcome.BLOCKED,
                f"the hand closed to {g.width_m * 1e3:.0f} mm, wider than a "
                f"{2e3 * self.config.radius:.0f} mm fruit: something else is between the fingers",
            )
        self.arm.checker.hold(self.config.radius, opening=g.width_m)  # checked from now on
        return g.width_m

    def detach(self, plan: GraspPlan) -> None:
        """Pull straight back and up; if the stem holds (the TCP lags the pull), twist the wrist
        about the approach axis and pull again."""
        for twist_deg in (0.0, TWIST_DEG):
            T = self._pull(plan, twist_deg)
            # caught up with the pull: the stem broke (a stem that holds keeps the TCP behind)
            self.arm.wait_settled(timeout=1.0, until=_near(T[:3, 3], self.config.detach_tolerance))
            lag = np.linalg.norm(self.arm.state().T_base_tcp[:3, 3] - T[:3, 3])
            if self.gripper.width() < HOLDING_MIN_WIDTH:
                raise Abort(Outcome.NOT_DETACHED, "the fruit slipped out of the hand pulling")
            # (a fruit that slips out after the stem broke is on the ground: judged at the bin)
            if lag <= self.config.detach_tolerance:
                return
            log.info("the stem held (TCP %.0f mm behind the pull): twisting", lag * 1e3)
        raise Abort(Outcome.NOT_DETACHED, f"the stem held: the TCP lags {lag * 1e3:.0f} mm")

    def _pull(self, plan: GraspPlan, twist_deg: float) -> np.ndarray:
        """Pull to the plan's detach pose with the wrist twisted ``twist_deg`` about the
        approach axis, either way round: the other where the guard refuses the first before
        anything moves (a wrist near joint 7's limit has room one way only; seen in the
        trial, where the refused twist ended the attempt). The pose pulled to."""
        try:
            return self._pull_to(plan, twist_deg)
        except LimitError as e:
            if not twist_deg:
                raise
            log.info(
                "the pull twisted %+.0f° was refused (%s): twisting the other way", twist_deg, e
            )
            return self._pull_to(plan, -twist_deg)

    def _pull_to(self, plan: GraspPlan, twist_deg: float) -> np.ndarray:
        T = plan.T_detach.copy()
        T[:3, :3] = g.rotvec_to_matrix(np.radians(twist_deg) * plan.axis) @ T[:3, :3]
        self.arm.move_linear(T, dynamics_factor=self._near_tree_factor(plan))
        return T

    def bin_pose(self, yaw_deg: float = 0.0) -> np.ndarray:
        return bin_pose(self.layout, self.config.bin_clearance, yaw_deg)

    def place(self) -> None:
        T_bin, q_hint = quickest_bin_pose(self.kin, self.layout, self.config, self.arm.state().q)
        q_bin = self.arm.move_to_pose(  # (checked by the guard as any pose: workspace, path)
            T_bin, q_hint=q_hint, dynamics_factor=self.config.carry_factor, asynchronous=True
        )
        self._plan_next_view(np.atleast_2d(q_bin)[-1])  # (a detour's last waypoint) meanwhile
        self.arm.finish()  # (a stop meanwhile raises here; a carry that hangs is halted)
        self.mark("carry")
        # out of the fixed camera's view from here: the next look's frame of the tree is
        # taken while the arm settles and lets go (the tree changes no more this attempt)
        frame = self._pool.submit(self.cell.capture, cameras=("fix",))
        # released while still swinging, a fruit can fly past the bin (seen on a loaded machine)
        self.arm.wait_settled(tolerance_rad=self.config.release_settle_rad, timeout=2.0)
        held = self.gripper.width()
        if held < HOLDING_MIN_WIDTH:
            raise Abort(Outcome.DROPPED, "the hand was empty over the bin")
        self.gripper.open(until_width=held + RELEASED)  # the fruit falls; the hand opens on
        self.arm.checker.hold(None)
        self.tree_frame = (frame, self.arm.state().q)

    def _tree_now(self) -> Sightings:
        """The tree as it is now, from the fixed camera, with where the arm is (at the bin or
        parked, out of its view): the frame the last place took, when the arm has not moved
        since (and no scan since: :meth:`forget_tree`), else a fresh one."""
        q, taken, self.tree_frame = self.arm.state().q, self.tree_frame, None
        if taken is not None and np.abs(q - taken[1]).max() < TREE_FRAME_MOVED:
            try:
                return Sightings(taken[0].result(timeout=5.0)["fix"], taken[1])
            except Exception as e:  # (a camera that failed then: capture again)
                log.warning("the fixed camera's frame at the bin failed (%s): again", e)
        return Sightings(self.cell.capture(cameras=("fix",))["fix"], q)

    def forget_tree(self) -> None:
        """The tree may have changed (a scan, fruit put back): the next look captures it."""
        self.tree_frame = None


def _near(p: np.ndarray, within: float):
    """``until`` for :meth:`robot.arm.base.Arm.wait_settled`: the TCP within ``within`` of ``p``."""
    return lambda s: float(np.linalg.norm(s.T_base_tcp[:3, 3] - p)) <= within
