"""``pickpoint export-detector``: a trained model exported again at another input size, scored
again, and recorded in the same JSON."""

from __future__ import annotations

import argparse
import datetime as dt
import json
import logging

from app.commands.detector.common import (
    int8_of,
    onnx_detector,
)

log = logging.getLogger(__name__)


def run_export(args: argparse.Namespace) -> int:
    try:
        import torch
    except ImportError:
        print("pickpoint export-detector: needs torch (the train extra: make train-install)")
        return 2
    import numpy as np
    import onnxruntime as ort

    from localisation.detection.metrics import evaluate_detector
    from localisation.detection.training.export import EXPORT_HW, export_onnx, from_onnx
    from localisation.files import write_atomic

    imgsz = tuple(args.imgsz) if args.imgsz else EXPORT_HW
    out = args.out or args.model
    before = ort.InferenceSession(str(args.model), providers=["CPUExecutionProvider"])
    old_hw = tuple(before.get_inputs()[0].shape[2:])
    model = from_onnx(args.model)
    x = np.random.default_rng(0).random((1, 3, *old_hw), dtype=np.float32)
    with torch.no_grad():
        model.export = True
        rebuilt = model(torch.from_numpy(x)).numpy()
    (expected,) = before.run(None, {"images": x})
    if not np.allclose(rebuilt, expected, atol=1e-3):
        print(
            f"pickpoint export-detector: the rebuilt network differs from {args.model} by "
            f"{np.abs(rebuilt - expected).max():.3g}; not exported"
        )
        return 1
    export_onnx(model, out, imgsz=imgsz, metadata={"date": dt.date.today().isoformat()})
    summary_path = args.model.with_suffix(".json")
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    summary.update(model=out.name, onnx_bytes=out.stat().st_size, input=[1, 3, *imgsz])
    summary.setdefault("exports", []).append(
        {
            "date": dt.datetime.now().isoformat(timespec="seconds"),
            "command": f"pickpoint export-detector --imgsz {imgsz[0]} {imgsz[1]}",
            "from_input": [1, 3, *old_hw],
        }
    )
    heldout = args.data / "heldout"
    if heldout.is_dir():
        result = evaluate_detector(onnx_detector(out), heldout)
        summary["exports"][-1]["heldout_before"] = {
            k: summary.get("heldout", {}).get(k) for k in ("ap50", "median_inference_ms")
        }
        summary["heldout"] = result
        print(
            f"pickpoint export-detector: {out} at {imgsz[0]}×{imgsz[1]}, held-out AP50 "
            f"{result['ap50']:.4f}, {result['median_inference_ms']:.1f} ms/frame"
        )
    else:
        summary.pop("heldout", None)
        print(f"pickpoint export-detector: {out} at {imgsz[0]}×{imgsz[1]}; no {heldout} to score")
    write_atomic(out.with_suffix(".json"), json.dumps(summary, indent=2, default=float) + "\n")
    print(
        f"  the cell runs its 8-bit version: quantise it again with "
        f"pickpoint quantize-detector --model {out} --out {int8_of(out)}"
    )
    return 0
