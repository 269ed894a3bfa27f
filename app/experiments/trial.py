"""The paper's harvest trial on the simulated cell: random fruit positions, attempts per
position, success decided by the physics.

Positions are fruit of seeded worlds (the scenario at seed, seed+1, …) as the fixed camera finds
them. For each world, method and attempt, every fruit is put back on its stem
(``reset_fruit``) and the controller picks each position (one whose way in brushes another
fruit after the others, as a harvest job does); an attempt succeeds when the
motion-capture truth says the fruit is off its stem and in the bin. Truth is read only to
score (and to report the localisation error), never by the controller.

Each record also has what the robot touched during the attempt (the rig's contact log, every
physics step, from the fresh scan or the previous record to the end of this one, so a put-off
try's motions count in the attempt that follows) and the other fruit knocked off their stems;
the Markdown and the plot are app/experiments/trial_report.py's.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import statistics
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from app.experiments.trial_report import attempt_contacts, contact_summary
from app.harvest.controller import HarvestController
from app.harvest.layout import CellLayout
from app.harvest.phases import HarvestConfig
from app.harvest.states import Outcome
from localisation.detection.onnx import default_detector
from localisation.registry import load_localisers
from robot.calibration.record import load_calibration
from robot.cell import Cell
from robot.sim.client import Mocap
from robot.sim.process import sim_rig
from robot.sim.scenario import Scenario, load_scenario

log = logging.getLogger(__name__)

PAPER_SUCCESS = {"eye_in_hand": 0.777, "analytical": 0.814, "adaboost": 0.888}
MATCH_GATE = 0.05  # m: a fixed-camera target is this near a true fruit centre to count it
SETTLE_S = 0.6  # s of robot time for a released fruit to land


def _config(config: HarvestConfig | None, scenario: Scenario, observe: str | None) -> HarvestConfig:
    """The given config, or the one for the scenario's variety (its nominal and largest
    radius: :meth:`HarvestConfig.for_variety`)."""
    if config is None:
        config = HarvestConfig.for_variety(scenario.nominal_radius, scenario.largest_radius)
    return config if observe is None else dataclasses.replace(config, observe=observe)


def run_trial(
    *,
    methods: Sequence[str],
    positions: int = 27,
    attempts: int = 3,
    scenario: str | None = None,
    seed: int | None = None,
    models_dir: Path | None = None,
    calibration_dir: Path | None = None,
    host: str | None = None,
    port: int | None = None,
    config: HarvestConfig | None = None,
    observe: str | None = None,
    progress: Callable[[str], None] | None = None,
    checkpoint: Callable[[dict], None] | None = None,
) -> dict:
    """Run the trial; ``checkpoint(result)`` gets the results so far after every attempt (the
    command writes them, so that a crash loses nothing done). ``observe`` overrides the
    config's first view (``approach`` or ``above``)."""
    localisers = load_localisers(methods, models_dir)
    detector = default_detector()
    records: dict[str, list[dict]] = {m: [] for m in methods}
    refusals: Counter = Counter()
    physics: list[dict] = []
    world, found = 0, 0

    base_seed = load_scenario(scenario, seed=seed).seed
    total = len(methods) * positions * attempts
    while found < positions:
        with sim_rig(scenario, seed=base_seed + world, host=host, port=port) as rig:
            mocap = Mocap(rig.channel)
            cal = rig.nominal_calibration()
            if calibration_dir is not None:
                cal = load_calibration(calibration_dir, cal)
            with Cell.simulated(rig, cal) as cell:
                ctl = HarvestController(
                    cell,
                    detector,
                    localisers,
                    CellLayout.from_scenario(rig.scenario),
                    config=_config(config, rig.scenario, observe),
                )
                picks = _positions(ctl.scan(), mocap.fruits())[: positions - found]
                found += len(picks)
                log.info("world %d: %d positions (%d of %d)", world, len(picks), found, positions)
                for method in methods:
                    for k in range(attempts):
                        rig.channel.reset_fruit()
                        ctl.scan()  # a fresh fixed-camera view of the reset tree
                        mocap.contact_log(reset=True)  # each attempt's contacts from here
                        pending, put_off = list(picks), set()
                        while pending:
                            target, fruit_id = pending.pop(0)
                            may_defer = fruit_id not in put_off
                            try:
                                rec = _attempt(ctl, mocap, target, fruit_id, method, k, may_defer)
                            except Exception as e:  # recorded as a failure; the trial goes on
                                log.exception("attempt at fruit %d failed unexpectedly", fruit_id)
                                rec = _failed(fruit_id, method, k, e)
                                with contextlib.suppress(Exception):  # what it touched
                                    log_ = mocap.contact_log(reset=True)
                                    rec["contacts"] = attempt_contacts(log_, fruit_id)
                            if rec is None:  # its way in brushes another fruit: after the others
                                put_off.add(fruit_id)
                                pending.append((target, fruit_id))
                                continue
                            rec.update(world=base_seed + world, deferred=fruit_id in put_off)
                            records[method].append(rec)
                            if checkpoint:
                                partial = summarise(records, positions, attempts, dict(refusals))
                                checkpoint({**partial, "complete": False})
                            if progress:
                                done = sum(len(v) for v in records.values())
                                progress(f"{done}/{total} {method}: {rec['outcome']}")
                refusals.update(r.split(":")[0] for r in ctl.arm.refusals)
            status = rig.channel.status()  # the physics loop's rate over this world's attempts
            physics.append({"world": base_seed + world, "physics_hz": status["physics_hz"]})
            physics[-1]["overruns"] = status["overruns"]
        world += 1
        if world > positions:
            raise RuntimeError(f"only {found} fruit positions found in {world} worlds")
    result = summarise(records, positions, attempts, dict(refusals))
    first_view = observe or (config.observe if config else "approach")
    return {**result, "observe": first_view, "rig_physics": physics, "complete": True}


def _positions(targets: Sequence[np.ndarray], truth: list[dict]) -> list[tuple[np.ndarray, int]]:
    """Fixed-camera targets matched to true fruit (one target per fruit)."""
    out, used = [], set()
    for t in targets:
        d = [(np.linalg.norm(np.array(f["centre"]) - t), f["id"]) for f in truth if f["attached"]]
        dist, fid = min(d, default=(np.inf, None))
        if dist < MATCH_GATE and fid not in used:
            used.add(fid)
            out.append((t, fid))
    return out


def _attempt(
    ctl: HarvestController,
    mocap: Mocap,
    target: np.ndarray,
    fruit_id: int,
    method: str,
    k: int,
    may_defer: bool,
) -> dict | None:
    """The record of one position's attempt, or None when the controller put it off (its
    way in brushes another fruit) to pick the others first."""
    fruits_before = {f["id"]: f for f in mocap.fruits()}
    before = fruits_before[fruit_id]
    planned_s = ctl.arm.planning_s
    tries = ctl.pick(target, method, may_defer=may_defer)
    if tries[-1].outcome is Outcome.DEFERRED:
        return None
    t0 = ctl.arm.state().time_s
    while ctl.arm.state().time_s - t0 < SETTLE_S:
        time.sleep(0.05)
    fruits_after = {f["id"]: f for f in mocap.fruits()}
    contacts = attempt_contacts(mocap.contact_log(reset=True), fruit_id)
    after = fruits_after[fruit_id]
    knocked = [
        i
        for i, f in fruits_after.items()
        if i != fruit_id and fruits_before[i]["attached"] and not f["attached"]
    ]
    success = bool(after["in_bin"] and not after["attached"])
    final = tries[-1]
    errors = [
        float(np.linalg.norm(np.array(a.g) - np.array(before["centre"])) * 1e3)
        for a in tries
        if a.g is not None
    ]
    return {
        "fruit": fruit_id,
        "attempt": k + 1,
        "method": method,
        "success": success,
        "outcome": str(final.outcome),
        "tries": [str(a.outcome) for a in tries],
        "localisation_error_mm": errors,
        # the last G's error by base axis (x, y, z), as the paper's Table reports them
        "error_xyz_mm": next(
            (
                (np.abs(np.subtract(a.g, before["centre"])) * 1e3).round(2).tolist()
                for a in reversed(tries)
                if a.g is not None
            ),
            None,
        ),
        "views": final.extra.get("views"),  # the arm camera's views the attempt took
        "reach_95_mm": final.extra.get("reach_95_mm"),  # its G's 95 % reach, where known
        "cycle_time_s": final.cycle_time_s,
        "wall_time_s": final.wall_time_s,
        "timings_s": final.timings_s,
        "detail": final.detail,
        "knocked_off": knocked,  # other fruit whose stems broke during the attempt
        "contacts": contacts,  # robot–world pairs that touched, with their class
        # the guard's planning of detours round what a straight joint move would touch
        "detour_planning_ms": (ctl.arm.planning_s - planned_s) * 1e3,
    }


def _failed(fruit_id: int, method: str, k: int, e: Exception) -> dict:
    return {
        "fruit": fruit_id,
        "attempt": k + 1,
        "method": method,
        "success": False,
        "outcome": "error",
        "tries": ["error"],
        "localisation_error_mm": [],
        "cycle_time_s": None,
        "wall_time_s": None,
        "timings_s": {},
        "detail": f"{type(e).__name__}: {e}",
        "knocked_off": [],
        "contacts": [],
    }


def summarise(
    records: dict[str, list[dict]], positions: int, attempts: int, refusals: dict[str, int]
) -> dict:
    out = {}
    for method, recs in records.items():
        ok = [r for r in recs if r["success"]]
        cycles = [r["cycle_time_s"] for r in ok if r["cycle_time_s"] is not None]
        walls = [r["wall_time_s"] for r in ok if r["wall_time_s"] is not None]
        errs = [e for r in recs for e in r["localisation_error_mm"]]
        outcomes = Counter(r["outcome"] for r in recs)
        # a controller "picked" that physics did not confirm (e.g. fell beside the bin)
        outcomes["picked_not_in_bin"] = sum(
            1 for r in recs if r["outcome"] == Outcome.PICKED and not r["success"]
        )
        out[method] = {
            "attempts": len(recs),
            "successes": len(ok),
            "success_rate": len(ok) / len(recs) if recs else 0.0,
            "paper_success_rate": PAPER_SUCCESS.get(method),
            "cycle_time_s_median": statistics.median(cycles) if cycles else None,
            "wall_time_s_median": statistics.median(walls) if walls else None,
            "localisation_error_mm_median": statistics.median(errs) if errs else None,
            "outcomes": {k: v for k, v in outcomes.items() if v},
            "knocked_off": sum(len(r["knocked_off"]) for r in recs),
            "deferred": sum(1 for r in recs if r.get("deferred")),  # picked after the others
            "contacts": contact_summary(recs),
            **_per_attempt(recs),
            "records": recs,
        }
    return {
        "positions": positions,
        "attempts_per_position": attempts,
        "refusals": refusals,
        "methods": out,
    }


def _per_attempt(recs: list[dict]) -> dict:
    """Medians over the attempts of what each records: the guard's detour planning (and its
    95th percentile), the views, and the last G's error by axis."""
    plans = sorted(r["detour_planning_ms"] for r in recs if r.get("detour_planning_ms") is not None)
    views = [r["views"] for r in recs if r.get("views") is not None]
    xyz = [r["error_xyz_mm"] for r in recs if r.get("error_xyz_mm") is not None]
    return {
        "detour_planning_ms_median": statistics.median(plans) if plans else None,
        "detour_planning_ms_p95": plans[min(len(plans) - 1, int(0.95 * len(plans)))]
        if plans
        else None,
        "views_mean": statistics.fmean(views) if views else None,
        "error_xyz_mm_median": np.median(xyz, axis=0).round(2).tolist() if xyz else None,
    }
