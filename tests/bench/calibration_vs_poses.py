"""How hand-eye accuracy depends on the number of poses, on the simulated cell.

    MUJOCO_GL=egl python tests/bench/calibration_vs_poses.py --poses 4,6,10,20,40 --repeats 2 \
        --out results/calibration

For each N and repeat (a different seed, so different views) it runs the eye-in-hand routine
and compares every method with the simulator's true mounting; then one fixed-camera run with
the default placements. Writes ``calibration_vs_poses.json`` and ``.png`` in ``--out``.
Not collected by pytest (it takes minutes).
"""

from __future__ import annotations

import argparse
import json
import logging
import statistics
import time
from pathlib import Path

from app.commands.bench.machine import machine
from app.experiments.calibration import run_eye_in_hand, run_fixed
from robot.arm.base import ArmError
from robot.calibration.handeye import CalibrationError
from robot.sim.process import sim_rig

log = logging.getLogger("calibration_vs_poses")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--poses", default="4,6,10,20,40")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--out", type=Path, default=Path("results/calibration"))
    ap.add_argument("--host", default="127.0.0.93")
    ap.add_argument("--port", type=int, default=1393)
    ap.add_argument("--replot", action="store_true", help="only redraw the plot from --out's JSON")
    args = ap.parse_args()
    if args.replot:
        runs = json.loads((args.out / "calibration_vs_poses.json").read_text())["runs"]
        _plot(runs, args.out / "calibration_vs_poses.png")
        return
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    for noisy in ("franky_sim", "trimesh", "robot.arm", "robot.gripper", "robot.cell"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    args.out.mkdir(parents=True, exist_ok=True)
    runs = []
    with sim_rig(args.scenario, host=args.host, port=args.port) as rig:
        best_record = None
        for n in [int(x) for x in args.poses.split(",")]:
            for rep in range(args.repeats):
                t0 = time.monotonic()
                try:
                    record, truth = run_eye_in_hand(rig, poses=n, seed=100 * rep + n)
                except (CalibrationError, ArmError) as e:
                    log.warning("N=%d repeat %d failed: %s", n, rep, e)
                    runs.append({"poses": n, "repeat": rep, "error": str(e)})
                    continue
                runs.append(
                    {
                        "poses": n,
                        "repeat": rep,
                        "used": len(record.poses),
                        "best": record.method,
                        "seconds": time.monotonic() - t0,
                        "truth_error": truth.as_dict(),
                        "methods": {
                            k: v["truth_error"] for k, v in record.details["methods"].items()
                        },
                    }
                )
                log.info(
                    "N=%d rep %d: %s %.4f° %.3f mm (%.0f s)",
                    n,
                    rep,
                    record.method,
                    truth.rotation_deg,
                    truth.translation_mm,
                    runs[-1]["seconds"],
                )
                if n == 20 and rep == 0:
                    best_record = record
        fixed = None
        if best_record is not None:
            t0 = time.monotonic()
            frec, ftruth = run_fixed(rig, best_record)
            fixed = {
                "truth_error": ftruth.as_dict(),
                "residuals": frec.residuals,
                "seconds": time.monotonic() - t0,
            }
            log.info("fixed: %.4f° %.3f mm", ftruth.rotation_deg, ftruth.translation_mm)
    summary = {}
    for n in sorted({r["poses"] for r in runs if "truth_error" in r}):
        ok = [r for r in runs if r["poses"] == n and "truth_error" in r]
        summary[n] = {
            "rotation_deg_median": statistics.median(r["truth_error"]["rotation_deg"] for r in ok),
            "translation_mm_median": statistics.median(
                r["truth_error"]["translation_mm"] for r in ok
            ),
            "seconds_median": statistics.median(r["seconds"] for r in ok),
        }
    result = {
        "machine": machine(),
        "scenario": args.scenario,
        "runs": runs,
        "summary": summary,
        "fixed": fixed,
    }
    (args.out / "calibration_vs_poses.json").write_text(json.dumps(result, indent=1))
    _plot(runs, args.out / "calibration_vs_poses.png")
    print(json.dumps({"summary": summary, "fixed": fixed}, indent=1))


def _plot(runs: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in runs if "methods" in r]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    for name in ("tsai", "park", "horaud", "andreff", "daniilidis"):
        ns = [r["poses"] for r in ok]
        a1.scatter(ns, [r["methods"][name]["rotation_deg"] for r in ok], label=name, s=14)
        a2.scatter(ns, [r["methods"][name]["translation_mm"] for r in ok], label=name, s=14)
    for ax, target, unit in ((a1, 0.1, "rotation error (°)"), (a2, 1.0, "translation error (mm)")):
        ax.axhline(target, color="k", ls="--", lw=0.8, label="issue target")
        ax.set_xscale("log")
        ns = sorted({r["poses"] for r in ok})
        ax.set_xticks(ns, [str(n) for n in ns])
        ax.minorticks_off()
        ax.set_xlabel("poses (N)")
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    a1.legend(fontsize=8)
    fig.suptitle("Eye-in-hand calibration error against the simulator's truth")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
