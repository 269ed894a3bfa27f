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
from pathlib import Path

from app.commands.detector.common import DEFAULT_DATA, FLOAT_MODEL, int8_of
from app.commands.detector.export import run_export
from app.commands.detector.quantize import run_quantize
from app.commands.detector.train import run_render, run_train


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
