"""``pickpoint results``: regenerate the README's results, every figure from its commands.

Each step runs the ``pickpoint`` commands behind one figure (:mod:`.steps`), one after another
in processes of their own, skipping a command whose output is already there, then draws the
figure into ``docs/results/`` (:mod:`.figures`). Every command is printed before it runs, and its
wall time is appended to ``results/runs.jsonl``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime as dt
import fcntl
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from app.commands.arg_types import comma_separated
from app.commands.results.figures import FIGURES
from app.commands.results.steps import STEPS, Plan, Run

_ints = comma_separated(int, "integers")


def register(sub: argparse._SubParsersAction) -> None:
    d = Plan()
    p = sub.add_parser(
        "results",
        help="regenerate the README's results: the runs behind each figure, then its plot",
        description="Runs the commands behind each figure (skipping those whose output is "
        "there: delete it to run again), then draws the figure into --docs. Steps: "
        f"{', '.join(STEPS)} (default: all, in that order). The first seed of --seeds is the "
        "one the project tuned on, the others unseen.",
    )
    p.add_argument("steps", nargs="*", metavar="STEP", help="which figures (default: all)")
    p.add_argument("--seeds", type=_ints, default=d.seeds, help="default 0,9001")
    p.add_argument("--detector-seeds", type=_ints, default=d.detector_seeds, help="default 2,9001")
    p.add_argument(
        "--reexpress",
        type=_ints,
        default=d.reexpress,
        metavar="SEEDS",
        help="for these seeds the nominal table scores the calibrated collection re-expressed "
        "with the nominal mounting (evaluate --as-calibrated nominal: the same images) instead "
        "of a collection of its own (default: none)",
    )
    p.add_argument("--poses", type=int, default=d.poses, help="Table I samples (default 48)")
    p.add_argument("--scenario-poses", type=int, default=d.scenario_poses, help="default 48")
    p.add_argument("--positions", type=int, default=d.positions, help="trial (default 27)")
    p.add_argument("--attempts", type=int, default=d.attempts, help="trial (default 3)")
    p.add_argument("--detector-images", type=int, default=d.detector_images, help="default 60")
    p.add_argument("--host", default=d.host, help=f"the rigs' loopback address ({d.host})")
    p.add_argument("--data", type=Path, default=d.data)
    p.add_argument("--results", type=Path, default=d.results, help="raw outputs")
    p.add_argument("--docs", type=Path, default=d.docs, help="the figures")
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    p.add_argument("--figures-only", action="store_true", help="only draw what is there")
    p.add_argument(
        "--lock",
        type=Path,
        metavar="FILE",
        help="hold an exclusive lock on FILE (flock(1)'s kind) while each command is checked "
        "for being done and runs: on a machine whose heavy jobs take turns, and for two runs "
        "in one folder",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    plan = Plan(
        **{
            f.name: getattr(args, f.name)
            for f in dataclasses.fields(Plan)
            if hasattr(args, f.name) and f.name != "record"
        }
    )
    unknown = [s for s in args.steps if s not in STEPS]
    if unknown:
        print(f"pickpoint results: unknown step {unknown[0]!r}; steps: {', '.join(STEPS)}")
        return 2
    failed = []
    for name in args.steps or list(STEPS):
        if not args.figures_only:
            for r in STEPS[name](plan):
                # whether it is done is asked with the lock held: another run of this command
                # in the same folder may be making the output (or the folder) right now
                with _locked(None if args.dry_run else args.lock):
                    if r.done():
                        print(f"results: done already ({r.output}): {r.line()}", flush=True)
                        continue
                    print(f"$ {r.line()}", flush=True)
                    if args.dry_run:
                        continue
                    if r.folder is not None and r.folder.exists():
                        aside = r.folder.with_name(f"{r.folder.name}.unfinished-{int(time.time())}")
                        r.folder.rename(aside)
                        print(
                            f"results: an unfinished run's {r.folder} moved to {aside}", flush=True
                        )
                    ok = _execute(r, plan)
                if not ok:
                    failed.append(r.line())
                    break  # this figure's later runs need this one
        if not args.dry_run:
            png = FIGURES[name](plan)
            print(f"results: {name}: {png or 'nothing to draw yet'}", flush=True)
    for line in failed:
        print(f"results: failed: {line}")
    return 1 if failed else 0


def _execute(r: Run, plan: Plan) -> bool:
    plan.results.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    t0 = time.monotonic()
    rc = subprocess.call([sys.executable, "-m", "app.cli", *r.argv], env=env)
    seconds = round(time.monotonic() - t0, 1)
    entry = {
        "command": r.line(),
        "rc": rc,
        "seconds": seconds,
        "finished": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }
    with open(plan.results / "runs.jsonl", "a") as f:
        f.write(json.dumps(entry) + "\n")
    print(f"results: {'ok' if rc == 0 else f'exit {rc}'} in {seconds:.0f} s", flush=True)
    return rc == 0 and r.done()


@contextlib.contextmanager
def _locked(path: Path | None):
    if path is None:
        yield
        return
    with open(path, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
