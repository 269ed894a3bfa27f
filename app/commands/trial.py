"""``pickpoint trial``: the paper's harvest trial on the simulated cell."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from app.commands.recording_args import add_record_arg, recording
from app.commands.sim import add_calibration_arg, add_rig_args, add_scenario_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "trial",
        help="the harvest trial: fruit positions × attempts per method, success by physics",
        description="For each method, every position is attempted --attempts times (the fruit "
        "put back on its stem between attempts); success means detached and in the bin, as the "
        "simulator's truth says. Starts its own rigs (one world per seed).",
    )
    add_scenario_args(p)
    p.add_argument("--positions", type=int, default=27, help="fruit positions (paper: 27)")
    p.add_argument("--attempts", type=int, default=3, help="attempts per position (paper: 3)")
    p.add_argument(
        "--methods",
        default="eye_in_hand,analytical,adaboost,sphere_fit",
        help="comma-separated localisation methods",
    )
    p.add_argument("--models", type=Path, help="trained learners (default: the shipped ones)")
    p.add_argument(
        "--observe",
        choices=["approach", "above"],
        default="approach",
        help="the arm camera's first view: on the grasp axis (default) or from above at "
        "20-60°, the paper's kind of view (for its eye_in_hand baseline)",
    )
    add_calibration_arg(p)
    p.add_argument("--json", type=Path, required=True, metavar="OUT", help="results (JSON)")
    p.add_argument("--report", type=Path, metavar="OUT.md", help="also a Markdown table")
    add_rig_args(p)
    add_record_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.experiments.trial import run_trial
    from app.experiments.trial_report import plot, report_markdown
    from localisation.files import write_atomic
    from localisation.registry import NotTrained, UnknownMethod
    from robot.sim.scenario import ScenarioError

    if args.positions < 1 or args.attempts < 1:
        print("pickpoint trial: --positions and --attempts must be at least 1")
        return 2

    with recording(args, "trial") as rec:

        def progress(msg: str) -> None:
            print(f"trial: {msg}", flush=True)
            rec.text(f"trial: {msg}")

        try:
            result = run_trial(
                methods=[m for m in args.methods.split(",") if m],
                positions=args.positions,
                attempts=args.attempts,
                scenario=args.scenario,
                seed=args.seed,
                models_dir=args.models,
                calibration_dir=args.calibration,
                host=args.host,
                port=args.port,
                observe=args.observe,
                progress=progress,
                checkpoint=lambda partial: write_atomic(args.json, json.dumps(partial, indent=1)),
            )
        except (UnknownMethod, NotTrained, ScenarioError) as e:
            print(f"pickpoint trial: {e}")
            return 2
    from app.commands.bench.machine import machine

    result["machine"] = machine()
    write_atomic(args.json, json.dumps(result, indent=1))
    png = args.json.with_suffix(".png")
    plot(result, png)
    table = report_markdown(result)
    if args.report:
        write_atomic(args.report, table + f"\n![success per method]({png.name})\n")
    print(table)
    print(f"trial: results in {args.json}, plot in {png}")
    return 0
