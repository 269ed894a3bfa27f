"""``pickpoint render-dataset`` and ``pickpoint train-detector``: labelled images from the
simulated rig, and the detector trained, exported, scored and quantised."""

from __future__ import annotations

import argparse
import datetime as dt
import json
import logging
import os
import platform
import time

from app.commands.detector.common import (
    QUANTIZE_ERRORS,
    ensure_dataset,
    int8_of,
    onnx_detector,
)
from app.commands.detector.quantize import quantize_and_score

log = logging.getLogger(__name__)


def run_render(args: argparse.Namespace) -> int:
    from robot.sim.images import render_dataset

    meta = render_dataset(
        args.out, images_per_scenario=args.images, seed=args.seed, scenarios=args.scenario
    )
    print(
        f"pickpoint render-dataset: {meta['images']} images, {meta['boxes']} boxes in "
        f"{args.out} ({meta['render_seconds']:.0f} s)"
    )
    return 0


def run_train(args: argparse.Namespace) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch
    except ImportError:
        print("pickpoint train-detector: needs torch (the train extra: make train-install)")
        return 2
    from localisation.detection.metrics import evaluate_detector
    from localisation.detection.training.config import TrainConfig
    from localisation.detection.training.data import load_samples
    from localisation.detection.training.export import EXPORT_HW, export_onnx
    from localisation.detection.training.train import train as train_detector

    t0 = time.perf_counter()
    train_dir, heldout_dir = args.data / "train", args.data / "heldout"
    train_meta = ensure_dataset(
        train_dir, images=args.train_images, seed=args.train_seed, rerender=args.rerender
    )
    heldout_meta = ensure_dataset(
        heldout_dir, images=args.heldout_images, seed=args.heldout_seed, rerender=args.rerender
    )
    # Validation during training: the last world of each scenario, held out of training.
    val_worlds = {max(c["worlds"]) for c in train_meta["scenarios"].values()}
    samples = load_samples(train_dir)
    world_of = {s.name: int(s.name.split("_s")[-1].split("_")[0]) for s in samples}
    fit = [s for s in samples if world_of[s.name] not in val_worlds]
    val = [s for s in samples if world_of[s.name] in val_worlds]
    config = TrainConfig(
        epochs=args.epochs, seed=args.seed, activation=args.activation, neck=args.neck
    )
    metrics_path = args.data / "train_metrics.json"
    model, history = train_detector(fit, val, config, metrics_path=metrics_path)
    out = export_onnx(
        model,
        args.out,
        metadata={"date": dt.date.today().isoformat(), "train_seed": args.train_seed},
    )
    detector = onnx_detector(out)
    log.info("evaluating on the held-out set %s", heldout_dir)
    result = evaluate_detector(detector, heldout_dir)
    summary = {
        "model": out.name,
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "command": "pickpoint train-detector "
        f"--train-images {args.train_images} --heldout-images {args.heldout_images} "
        f"--train-seed {args.train_seed} --heldout-seed {args.heldout_seed} "
        f"--epochs {args.epochs} --seed {args.seed} --activation {args.activation} "
        f"--neck {args.neck}",
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "torch": torch.__version__,
        "parameters": history["parameters"],
        "onnx_bytes": out.stat().st_size,
        "input": [1, 3, *EXPORT_HW],
        "train_data": {
            "seed": args.train_seed,
            "images": len(fit),
            "val_images": len(val),
            "val_worlds": sorted(val_worlds),
            "per_scenario": args.train_images,
            "boxes": train_meta["boxes"],
        },
        "heldout_data": {
            "seed": args.heldout_seed,
            "images": heldout_meta["images"],
            "per_scenario": args.heldout_images,
            "boxes": heldout_meta["boxes"],
        },
        "epochs": args.epochs,
        "train_seconds": history["train_seconds"],
        "total_seconds": round(time.perf_counter() - t0, 1),
        "final_epoch": history["epochs"][-1],
        "config": history["config"],
        "heldout": result,
    }
    json_path = out.with_suffix(".json")
    json_path.write_text(json.dumps(summary, indent=2, default=float) + "\n")
    print(
        f"pickpoint train-detector: {out} ({out.stat().st_size / 1e6:.2f} MB), held-out AP50 "
        f"{result['ap50']:.4f}, recall (≥ half visible) {result['recall_visible']:.4f}, "
        f"{result['median_inference_ms']:.1f} ms/frame; metadata in {json_path}"
    )
    for name, r in result["per_scenario"].items():
        print(f"  {name:12s} AP50 {r['ap50']:.4f}  recall {r['recall_visible']:.4f}")
    try:
        return quantize_and_score(out, int8_of(out), train_dir, heldout_dir, summary["command"])
    except QUANTIZE_ERRORS as e:
        print(f"pickpoint train-detector: {out} is trained, but quantising it failed: {e}")
        return 1
