"""``pickpoint train``: fit learners on a collected data set and save them for serving."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="fit learners on a data set (all of it) and save them (skops + ONNX)",
        description="The harvest loop and the service load trained learners from a folder; "
        "the shipped ones are in localisation/models/learners/.",
    )
    p.add_argument("--data", type=Path, required=True, help="a folder written by pickpoint collect")
    p.add_argument("--methods", default="adaboost,lr,gb,learned_full", help="comma-separated")
    p.add_argument("--out", type=Path, required=True, help="models folder (one subfolder each)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from localisation.dataset import load_dataset
    from localisation.learners import LEARNERS, LearnedLocaliser
    from localisation.onnx.serving import save_learner

    methods = [m for m in args.methods.split(",") if m]
    unknown = [m for m in methods if m not in LEARNERS]
    if unknown or not methods:
        print(f"pickpoint train: unknown learner(s) {unknown}; learners: {', '.join(LEARNERS)}")
        return 2
    try:
        obs, g, meta = load_dataset(args.data)
    except (FileNotFoundError, ValueError) as e:
        print(f"pickpoint train: {e}")
        return 2
    extra = {
        "data": str(args.data),
        "calibration": meta.get("calibration"),
        "scenario": meta.get("scenario"),
    }
    for i, name in enumerate(methods, 1):
        try:
            learner = LearnedLocaliser(name, seed=args.seed).fit(obs, g)
        except ValueError as e:
            print(f"pickpoint train: {name}: {e}")
            return 2
        folder = save_learner(learner, args.out, extra)
        print(f"train: {i}/{len(methods)} {name} on {len(obs)} samples → {folder}", flush=True)
    return 0
