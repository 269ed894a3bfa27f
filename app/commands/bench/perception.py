"""``pickpoint bench perception``: one perception cycle of the service, with the frames in hand.

The frames are captured once from the simulated rig and replayed, the rig stopped (its
rendering would share the machine's cores with what is measured):

- ``home``: both cameras with the arm at home, where the arm camera sees little;
- ``views``: the arm camera at the harvest loop's observation pose of each of the first
  fruits the fixed camera sees (through the guarded arm), where it sees one to three fruit
  from 0.25–0.4 m and the sphere fits have their largest clouds.

Each cycle runs :func:`localisation.pipeline.perceive` with every geometric method (the service's
default), the two cameras in turn and side by side (as the service's loop runs them on a
multi-core machine), interleaved so that both see the same machine. Reported: the median and
each stage's median and share of it.

With ``--baseline REV`` (default :data:`BASELINE_REV`, main before issue 21; ``none``:
this code alone) the old revision's cycle runs beside this one on the same frames, both in
child processes, interleaved cycle by cycle (:mod:`.perception_side`); ``--plot OUT.png``
draws both against the target (:data:`TARGET_MS`).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import statistics
import time
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import numpy as np

from app.commands.bench.machine import machine
from app.commands.bench.perception_side import MODES, STAGES, compare, summary
from app.commands.bench.served import worktree

if TYPE_CHECKING:
    from robot.sim.process import SimRig

log = logging.getLogger(__name__)

BASELINE_REV = "41964cc"  # main before issue 21's work on the cycle (none of it changed the cycle)
TARGET_MS = 8.0  # one cycle at the observation poses, median, side by side


def bench_perception(args: argparse.Namespace) -> dict:
    from robot.sim.process import sim_rig

    host, port = args.host or "127.0.0.88", args.port or 1388
    with sim_rig(args.scenario, host=host, port=port) as rig:
        frames = capture_frames(rig, views=3)
    baseline = args.baseline or BASELINE_REV
    baseline = None if baseline.lower() == "none" else baseline
    with contextlib.ExitStack() as stack:
        tree, commit = stack.enter_context(worktree(baseline)) if baseline else (None, None)
        result = {
            "benchmark": "perception",
            "machine": machine(),
            "baseline": {"rev": baseline, "commit": commit},
            "methods": _methods(),
            **compare(frames, min(args.n, 300), tree),
        }
    if args.plot:
        plot(result, args.plot)
    return result


def _methods() -> list[str]:
    from localisation.localisers import GEOMETRIC

    return list(GEOMETRIC)


def capture_frames(rig: SimRig, *, views: int = 3) -> dict[str, list[dict]]:
    """``{"home": [frames], "views": [frames, ...]}`` from a running rig (see the module)."""
    from app.harvest.layout import CellLayout
    from app.harvest.planning import NoViewpoint, observation_viewpoint
    from localisation.detection.onnx import default_detector
    from localisation.pipeline import perceive
    from robot.cell import Cell
    from robot.kinematics import Q_HOME

    detector = default_detector()
    with Cell.simulated(rig) as cell:
        home = cell.capture(fresh=True)
        arm = CellLayout.from_scenario(rig.scenario).guard(cell.arm)
        seen = []
        for fruit in perceive({"fix": home["fix"], "eih": None}, detector).fruits[:views]:
            s = fruit.fix.surface
            centre = s.p_base + rig.scenario.nominal_radius * s.ray_base
            try:
                vp = observation_viewpoint(
                    cell.kinematics, centre, cell.calibration.T_flange_eih, cell.arm.state().q
                )
            except NoViewpoint as e:
                log.info("no view of the fruit at %s: %s", centre.round(3).tolist(), e)
                continue
            arm.move_joints(vp.q)
            cell.arm.wait_settled()
            seen.append(cell.capture(fresh=True))
        arm.move_joints(Q_HOME)
    if not seen:
        raise RuntimeError("the arm camera could not be brought to any fruit")
    return {"home": [home], "views": seen}


def perception_cycle(frames: dict[str, list[dict]], cycles: int) -> dict:
    """Per frame set, the cycle's median ms in turn and side by side, and the stages'."""
    from localisation.detection.onnx import default_detector
    from localisation.localisers import GEOMETRIC
    from localisation.pipeline import perceive

    detector = default_detector()
    localisers = [cls() for cls in GEOMETRIC.values()]
    out: dict = {"methods": list(GEOMETRIC), "cycles": cycles}
    with ThreadPoolExecutor(1) as executor:
        modes = {"in_turn": None, "side_by_side": executor}
        for name, sets in frames.items():
            totals: dict[str, list[float]] = {m: [] for m in modes}
            stages: dict[str, dict[str, list[float]]] = {m: {k: [] for k in STAGES} for m in modes}
            fruits = []
            for e in modes.values():
                perceive(sets[0], detector, localisers, executor=e)  # warm up
            for i in range(cycles):
                for mode, e in modes.items():
                    t0 = time.perf_counter()
                    result = perceive(sets[i % len(sets)], detector, localisers, executor=e)
                    totals[mode].append((time.perf_counter() - t0) * 1e3)
                    for stage, keys in STAGES.items():
                        stages[mode][stage].append(sum(result.timings_ms[k] for k in keys))
                fruits.append(sum(bool(f.fix and f.eih) for f in result.fruits))
            in_turn, side = (statistics.median(totals[m]) for m in modes)
            out[name] = {
                "frame_sets": len(sets),
                "fruits_seen_by_both_median": statistics.median(fruits),
                **{mode: summary(totals[mode], stages[mode]) for mode in modes},
                "side_by_side_over_in_turn": round(side / in_turn, 3),
            }
            log.info("perception cycle, %s: %s", name, out[name])
    return out


def plot(result: dict, path: str) -> None:
    """Median ms of a cycle per frame set and mode, old beside new, the target marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sets = [k for k in ("home", "views") if k in result]
    sides = [s for s in ("old", "new") if s in result[sets[0]]]
    labels = [f"{name}\n{mode.replace('_', ' ')}" for name in sets for mode in MODES]
    x = np.arange(len(labels))
    fig, ax = plt.subplots(figsize=(7, 3.8))
    for k, side in enumerate(sides):
        values = [result[name][side][mode]["median_ms"] for name in sets for mode in MODES]
        rev = result["baseline"]["rev"] if side == "old" else "this code"
        off = (k - (len(sides) - 1) / 2) * 0.38
        bars = ax.bar(x + off, values, 0.38, label=f"{side} ({rev})")
        ax.bar_label(bars, fmt="{:.1f}", fontsize=7)
    ax.axhline(TARGET_MS, color="k", ls="--", lw=0.8, label=f"target {TARGET_MS:g} ms (views)")
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_ylabel("one perception cycle, median ms")
    ax.legend(fontsize=7)
    ax.set_title(
        f"pickpoint bench perception: {result['cycles']} cycles each, interleaved, on "
        f"{result['machine']}",
        fontsize=8,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
