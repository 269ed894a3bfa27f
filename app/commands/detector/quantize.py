"""``pickpoint quantize-detector``: the 8-bit model the cell runs, calibrated on the training
images, scored beside the float one."""

from __future__ import annotations

import argparse
import datetime as dt
import json
import logging
import os
import platform
from pathlib import Path

from app.commands.detector.common import (
    QUANTIZE_ERRORS,
    onnx_detector,
)

log = logging.getLogger(__name__)


def run_quantize(args: argparse.Namespace) -> int:
    if args.images < 1:
        print(f"pickpoint quantize-detector: --images must be ≥ 1, got {args.images}")
        return 2
    train = args.data / "train"
    try:
        return quantize_and_score(
            args.model,
            args.out,
            train,
            args.data / "heldout",
            f"pickpoint quantize-detector --images {args.images}",
            images=args.images,
        )
    except QUANTIZE_ERRORS as e:
        print(f"pickpoint quantize-detector: {e}")
        return 2


def quantize_and_score(
    model: Path, out: Path, train: Path, heldout: Path, command: str, *, images: int = 64
) -> int:
    """Quantise ``model`` to ``out`` with ``train``'s images, score both on ``heldout`` when it
    is there, and write ``out``'s JSON; the exit status."""
    from localisation.detection.metrics import evaluate_detector
    from localisation.detection.training.quantize import quantize_detector
    from localisation.files import write_atomic

    calibration = sorted((train / "images").glob("*.png"))
    if not calibration:
        raise FileNotFoundError(f"no calibration images: {train}/images/*.png (render-dataset)")
    how = quantize_detector(model, out, calibration, max_images=images)
    json_path = out.with_suffix(".json")
    summary = {
        "model": out.name,
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "command": command,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "onnx_bytes": out.stat().st_size,
        "quantisation": how,
    }
    # the new model's JSON at once, so that it never describes the model this one replaced
    write_atomic(json_path, json.dumps(summary, indent=2, default=float) + "\n")
    if heldout.is_dir():
        # both in this run, so that their inference times are the same machine's
        scores = {
            "float": evaluate_detector(onnx_detector(model), heldout),
            "int8": evaluate_detector(onnx_detector(out), heldout),
        }
        summary["heldout"] = scores["int8"]
        summary["heldout_float"] = scores["float"]
        for name, r in scores.items():
            print(
                f"  {name:5s} AP50 {r['ap50']:.4f}  recall {r['recall_visible']:.4f}  box centre "
                f"error median {r['centre_error_px']['median']:.2f} px  "
                f"{r['median_inference_ms']:.1f} ms/frame"
            )
        write_atomic(json_path, json.dumps(summary, indent=2, default=float) + "\n")
    print(f"pickpoint quantize-detector: {out} ({summary['onnx_bytes'] / 1e6:.2f} MB)")
    return 0
