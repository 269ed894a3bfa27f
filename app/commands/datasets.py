"""``pickpoint render-dataset`` and ``pickpoint train-detector``: the orange detector's data.

``render-dataset`` writes labelled images from the simulated rig (``robot.sim.images``).
``train-detector`` renders (or reuses) a training set and a held-out set, trains the tiny
detector (``localisation.detection.training``, needs the ``train`` extra), exports it to
``localisation/models/orange_detector.onnx``, scores it on the held-out images
(``localisation.detection.metrics``) and writes ``orange_detector.json`` beside it.
``export-detector`` exports a trained model again at another input size, scores it again and
records how in the same JSON. ``quantize-detector`` writes the 8-bit model the cell runs
(``localisation.detection.training.quantize``), calibrated on the training images, and scores it
beside the float one; ``train-detector`` does this too after each training.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import logging
import os
import platform
import time
from pathlib import Path

log = logging.getLogger(__name__)

DEFAULT_DATA = Path("/tmp/pickpoint-data")
MODELS = Path(__file__).resolve().parents[2] / "localisation" / "models"
FLOAT_MODEL = MODELS / "orange_detector.onnx"  # localisation.detection.onnx's, without importing it
# what quantising can fail with, short of a bug: bad files, a model that is not a float
# detector, onnxruntime's and onnx's refusals
QUANTIZE_ERRORS = (OSError, ValueError, RuntimeError)


def int8_of(model: Path) -> Path:
    """Where the 8-bit version of the float detector ``model`` goes: ``NAME_int8.onnx``."""
    return model.with_name(f"{model.stem}_int8.onnx")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render-dataset",
        help="render labelled detector images from the simulated rig",
        description="Render RGB images of every shipped scenario from both cameras, with YOLO "
        "labels and JSON sidecars (visible fraction, distance), into DIR.",
    )
    p.add_argument("--out", metavar="DIR", required=True, help="output folder")
    p.add_argument("--images", type=int, default=100, help="images per scenario (default 100)")
    p.add_argument("--seed", type=int, default=1, help="world seeds are SEED·1000 + k")
    p.add_argument(
        "--scenario", action="append", metavar="NAME", help="only this scenario (repeatable)"
    )
    p.set_defaults(func=run_render)

    t = sub.add_parser(
        "train-detector",
        help="render data, train, export and evaluate the orange detector (train extra)",
        description="Render (or reuse) a training and a held-out set under --data, train the "
        "tiny detector on the CPU, export it as YOLOv8-layout ONNX and score it on the "
        "held-out set.",
    )
    t.add_argument(
        "--data",
        metavar="DIR",
        type=Path,
        default=DEFAULT_DATA,
        help=f"where the rendered sets go: DIR/train, DIR/heldout (default {DEFAULT_DATA})",
    )
    t.add_argument("--train-images", type=int, default=500, help="per scenario (default 500)")
    t.add_argument("--heldout-images", type=int, default=60, help="per scenario (default 60)")
    t.add_argument("--train-seed", type=int, default=1, help="training worlds (default 1)")
    t.add_argument("--heldout-seed", type=int, default=2, help="held-out worlds (default 2)")
    t.add_argument("--epochs", type=int, default=30, help="default 30")
    t.add_argument("--seed", type=int, default=0, help="training seed")
    t.add_argument(
        "--activation",
        choices=("silu", "relu"),
        default="silu",
        help="the network's activation (default silu, as YOLOv8; relu is faster, less accurate)",
    )
    t.add_argument("--neck", type=int, default=48, help="neck and head channels (default 48)")
    t.add_argument(
        "--out",
        type=Path,
        default=FLOAT_MODEL,
        help="the float ONNX file; its metadata JSON goes beside it, and its 8-bit version "
        "(NAME_int8.onnx) too (default: the shipped model)",
    )
    t.add_argument("--rerender", action="store_true", help="render even if the data exist")
    t.set_defaults(func=run_train)

    e = sub.add_parser(
        "export-detector",
        help="export the orange detector again at another input size (train extra)",
        description="Rebuild the network from an exported ONNX file, export it at --imgsz, "
        "check that it still gives the same boxes' scores at the old size, and score it on the "
        "held-out set when that is there. The JSON beside the model records the export.",
    )
    e.add_argument("--model", type=Path, default=FLOAT_MODEL, help="input")
    e.add_argument("--out", type=Path, help="output ONNX (default: replace --model)")
    e.add_argument(
        "--imgsz", type=int, nargs=2, metavar=("H", "W"), default=None, help="default 256 320"
    )
    e.add_argument(
        "--data", metavar="DIR", type=Path, default=DEFAULT_DATA, help="DIR/heldout scores it"
    )
    e.set_defaults(func=run_export)

    q = sub.add_parser(
        "quantize-detector",
        help="write the 8-bit orange detector the cell runs, from the float one",
        description="Quantise the float detector's weights (int8, per channel) and activations "
        "(uint8, ranges calibrated on DIR/train's images), keeping its output convolutions in "
        "float, and score both models on DIR/heldout when that is there. The JSON beside the "
        "output records how and the scores.",
    )
    q.add_argument("--model", type=Path, default=FLOAT_MODEL, help="the float model")
    q.add_argument("--out", type=Path, default=int8_of(FLOAT_MODEL), help="the 8-bit model")
    q.add_argument(
        "--data",
        metavar="DIR",
        type=Path,
        default=DEFAULT_DATA,
        help=f"DIR/train calibrates, DIR/heldout scores (default {DEFAULT_DATA})",
    )
    q.add_argument("--images", type=int, default=64, help="calibration images (default 64)")
    q.set_defaults(func=run_quantize)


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


def ensure_dataset(path: Path, *, images: int, seed: int, rerender: bool = False) -> dict:
    """The dataset at ``path``, rendered unless one with the same seed and size is there."""
    from robot.sim.images import render_dataset
    from robot.sim.scenario import shipped_scenarios

    meta_file = path / "dataset.json"
    if meta_file.is_file() and not rerender:
        meta = json.loads(meta_file.read_text())
        if (
            meta.get("seed") == seed
            and meta.get("images_per_scenario") == images
            and sorted(meta.get("scenarios", {})) == shipped_scenarios()
        ):
            log.info("reusing %s (%d images)", path, meta["images"])
            return meta
    log.info("rendering %d images per scenario, seed %d, into %s", images, seed, path)
    return render_dataset(path, images_per_scenario=images, seed=seed)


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
    detector = _onnx_detector(out)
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
            "float": evaluate_detector(_onnx_detector(model), heldout),
            "int8": evaluate_detector(_onnx_detector(out), heldout),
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
        result = evaluate_detector(_onnx_detector(out), heldout)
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


def _onnx_detector(path: Path):
    """The project's OnnxDetector as deployed (NMS IoU 0.45) at a low score threshold (for AP)."""
    from localisation.detection.onnx import OnnxDetector

    return OnnxDetector(path, score_threshold=0.001, threads=1)
