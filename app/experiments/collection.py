"""Data collection as in the paper (Sec. IV-A): fruit poses, both cameras, and the mocap centre.

For each world (the scenario at seed, seed+1, … when this command starts the rig; the running
world when a rig is already up) the fixed camera finds the fruit; for each fruit the arm takes
the eye-in-hand camera to an observation pose planned from the fixed camera's estimate, both
cameras capture at rest, the perception cycle yields C_fix and C_eih, and the motion-capture
feed labels the sample with the fruit's true centre. Perception never reads the truth: the
viewpoint and the surface points come from the cameras and the calibration; truth only picks
the label.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from app.harvest.layout import CellLayout
from localisation.dataset import DatasetWriter, Sample
from localisation.detection.onnx import Detector, default_detector
from localisation.localisers import AnalyticalRay, Located
from localisation.pipeline import FruitEstimate, perceive
from robot.arm.base import ArmConnectionError, ArmError
from robot.calibration.record import load_calibration
from robot.cell import Calibration, Cell
from robot.kinematics import Q_PARK
from robot.planning.viewpoints import NoViewpoint, Viewpoint, approach_viewpoint, plan_viewpoint
from robot.safety.guarded import GuardedArm
from robot.safety.limits import LimitError
from robot.sim.client import Mocap
from robot.sim.process import SimRig, rig_answers, sim_rig
from robot.sim.scenario import load_scenario

log = logging.getLogger(__name__)

TARGET_GATE = 0.06  # m: the eih observation must be this close to the fruit it was aimed at
TRUTH_GATE = 0.02  # m: the mocap centre must be this close to the estimate to label it
# (a looser gate once labelled a sample whose boxes held a neighbouring fruit)


def collect(
    out_dir: Path,
    *,
    poses: int,
    scenario: str | None = None,
    seed: int | None = None,
    host: str | None = None,
    port: int | None = None,
    detector: Detector | None = None,
    progress: Callable[[int, int], None] | None = None,
    calibration_dir: Path | None = None,
    viewpoint: str = "approach",
) -> Path:
    """Collect ``poses`` samples into ``out_dir`` (see localisation/dataset.py for the format).

    The cameras are placed by the newest calibrations in ``calibration_dir`` (see
    :mod:`robot.calibration.record`), or by the scenario's nominal (uncalibrated) mounting."""
    detector = detector or default_detector()
    writer: DatasetWriter | None = None
    world = 0
    skipped: dict[str, int] = {}
    sc = load_scenario(scenario, seed=seed)
    base_seed = sc.seed
    running = rig_answers(host or sc.robot.host, port or sc.robot.rig_port)
    try:
        while writer is None or writer.count < poses:
            world_seed = base_seed + world
            rig_seed = None if running else world_seed  # a running rig keeps its own world
            with sim_rig(
                scenario if not running else None, seed=rig_seed, host=host, port=port
            ) as rig:
                world_seed = rig.scenario.seed
                calibration = _calibration(rig, calibration_dir)
                if writer is None:
                    meta = _metadata(rig, base_seed, detector, calibration)
                    meta["viewpoint"] = viewpoint
                    writer = DatasetWriter(out_dir, meta)
                if running and world > 0:
                    log.info("a running rig has only one world: revisiting its fruit")
                with Cell.simulated(rig, calibration) as cell:
                    arm = CellLayout.from_scenario(rig.scenario).guard(cell.arm)
                    _collect_world(
                        cell,
                        arm,
                        Mocap(rig.channel),
                        detector,
                        writer,
                        poses,
                        world_seed,
                        skipped,
                        progress,
                        revisit=world,
                        viewpoint=viewpoint,
                        radius=rig.scenario.nominal_radius,
                    )
                    arm.move_joints(Q_PARK)  # left parked, as every command leaves it
            world += 1
            if world > 4 * poses:
                raise RuntimeError(f"gave up after {world} worlds with {writer.count} samples")
    finally:  # what was collected is kept, and marked when the collection did not finish
        if writer is not None:
            writer.metadata.update(skipped=skipped, worlds=world, complete=writer.count >= poses)
            writer.close()
    log.info(
        "collected %d samples in %d worlds into %s (skipped: %s)",
        writer.count,
        world,
        out_dir,
        skipped,
    )
    return Path(out_dir)


def _collect_world(
    cell: Cell,
    arm: GuardedArm,
    mocap: Mocap,
    detector: Detector,
    writer: DatasetWriter,
    poses: int,
    world_seed: int,
    skipped: dict[str, int],
    progress: Callable[[int, int], None] | None,
    revisit: int,
    viewpoint: str,
    radius: float,
) -> None:
    arm.move_joints(Q_PARK)  # out of the fixed camera's view of the tree
    arm.wait_settled()
    fix_frame = cell.capture(cameras=("fix",))[
        "fix"
    ]  # the fixed camera's view, kept for every sample:
    # at an observation pose the arm stands between the fixed camera and the fruit
    seen = perceive({"fix": fix_frame, "eih": None}, detector, radius=radius)
    targets = [f.fix.surface.p_base + radius * f.fix.surface.ray_base for f in seen.fruits if f.fix]
    log.info("world %d: the fixed camera sees %d fruit", world_seed, len(targets))
    elevations = np.roll([40.0, 30.0, 50.0, 20.0, 60.0], -revisit)
    for target in targets:
        if writer.count >= poses:
            return
        try:
            vp = _viewpoint(cell, target, elevations, viewpoint)
            arm.move_joints(vp.q)
            arm.wait_settled()
        except NoViewpoint as e:
            _skip(skipped, "no_viewpoint", e)
            continue
        except LimitError as e:  # the guard refused the view move (nothing was commanded)
            _skip(skipped, "refused", e)
            continue
        except ArmConnectionError as e:  # libfranka's link timed out (a loaded machine)
            _skip(skipped, "arm_lost", e)
            arm.disconnect()
            arm.connect()
            continue
        except ArmError as e:
            _skip(skipped, "motion_failed", e)
            arm.recover()
            continue
        frames = {"fix": fix_frame, "eih": cell.capture(cameras=("eih",))["eih"]}
        seen = perceive(frames, detector, [AnalyticalRay()], radius=radius)
        fruit = _nearest_pair(seen.fruits, target)
        if fruit is None:
            _skip(skipped, "not_seen_by_both", f"no pair within {TARGET_GATE} m of the target")
            continue
        estimate = fruit.estimates["analytical_ray"]
        truth = _label(mocap, estimate)
        if truth is None:
            _skip(skipped, "no_truth", "no mocap fruit near the estimate")
            continue
        obs = dataclasses.replace(fruit.observation, fruit_id=int(truth["id"]))
        sample = Sample(
            observation=obs,
            g_true=np.array(truth["centre"]),
            world_seed=world_seed,
            scores=(fruit.fix.detection.score, fruit.eih.detection.score),
            depths=(fruit.fix.surface.depth, fruit.eih.surface.depth),
            true_radius=float(truth["radius"]),
        )
        i = writer.add(sample)
        err = np.linalg.norm(estimate.g - sample.g_true) * 1e3
        log.info(
            "sample %d/%d: world %d fruit %d, analytical_ray error %.1f mm",
            i + 1,
            poses,
            world_seed,
            truth["id"],
            err,
        )
        if progress:
            progress(writer.count, poses)


def _viewpoint(cell: Cell, target: np.ndarray, elevations: np.ndarray, viewpoint: str) -> Viewpoint:
    """Where the arm camera looks from: as the harvest loop first looks (``approach``: on the
    grasp axis, falling back on a view from above) or from above (``above``)."""
    args = (cell.kinematics, target, cell.calibration.T_flange_eih, cell.arm.state().q)
    if viewpoint == "approach":
        try:
            return approach_viewpoint(*args)
        except NoViewpoint:
            pass
    return plan_viewpoint(*args, elevations=elevations)


def _nearest_pair(fruits: list[FruitEstimate], target: np.ndarray) -> FruitEstimate | None:
    best, best_d = None, TARGET_GATE
    for f in fruits:
        est = f.estimates.get("analytical_ray")
        if f.fix is None or f.eih is None or not isinstance(est, Located):
            continue
        d = float(np.linalg.norm(est.g - target))
        if d < best_d:
            best, best_d = f, d
    return best


def _label(mocap: Mocap, estimate: Located) -> dict | None:
    fruits = mocap.fruits()
    d = [np.linalg.norm(np.array(f["centre"]) - estimate.g) for f in fruits]
    i = int(np.argmin(d))
    return fruits[i] if d[i] < TRUTH_GATE else None


def _skip(skipped: dict[str, int], kind: str, why: object) -> None:
    skipped[kind] = skipped.get(kind, 0) + 1
    log.info("skipped a pose (%s): %s", kind, why)


def _calibration(rig: SimRig, directory: Path | None) -> Calibration:
    nominal = rig.nominal_calibration()
    return nominal if directory is None else load_calibration(directory, nominal)


def _metadata(rig: SimRig, seed: int, detector: Detector, calibration: Calibration) -> dict:
    return {
        "format": "pickpoint localisation data set v1 (see localisation/dataset.py)",
        "units": "metres, base frame",
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "scenario": rig.scenario.name,
        "first_seed": seed,
        "calibration": calibration.source,
        "T_base_fix_calibration": calibration.T_base_fix.tolist(),
        "T_flange_eih_calibration": calibration.T_flange_eih.tolist(),
        "detector": type(detector).__name__,
        "nominal_radius": rig.scenario.nominal_radius,
    }
