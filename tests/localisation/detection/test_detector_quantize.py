"""The 8-bit detector: quantised from the float one on rendered images, it finds the same fruit."""

import json

import cv2
import numpy as np
import onnx
import pytest

from app.cli import main
from localisation.detection.metrics import evaluate_detector, iou_matrix
from localisation.detection.onnx import DEFAULT_MODEL, FLOAT_MODEL, OnnxDetector
from localisation.detection.training.quantize import output_convolutions, quantize_detector
from robot.sim.images import render_dataset


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A tiny rendered data set: DIR/train calibrates, DIR/heldout is scored."""
    root = tmp_path_factory.mktemp("detector-data")
    for part, seed in (("train", 5), ("heldout", 6)):
        render_dataset(
            root / part, images_per_scenario=6, seed=seed, scenarios=["default"], progress=False
        )
    return root


def images(root):
    return sorted((root / "images").glob("*.png"))


def rgb(path):
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


def assert_same_fruit(a: OnnxDetector, b: OnnxDetector, paths, min_iou=0.85):
    """Every confident box of ``a`` has one of ``b`` on it and the other way round."""
    found = 0
    for p in paths:
        image = rgb(p)
        boxes = [
            np.array([d.bbox_xyxy for d in det.detect(image) if d.score > 0.5]) for det in (a, b)
        ]
        if not len(boxes[0]) and not len(boxes[1]):
            continue
        assert len(boxes[0]) and len(boxes[1]), f"{p.name}: {boxes}"
        ious = iou_matrix(*boxes)
        assert ious.max(axis=1).min() >= min_iou and ious.max(axis=0).min() >= min_iou, p.name
        found += len(boxes[0])
    assert found >= 5  # the check saw fruit


def test_output_convolutions_are_the_heads():
    heads = sorted(output_convolutions(onnx.load(str(FLOAT_MODEL))))
    assert heads == [f"/{k}.{i}/Conv" for k in ("box", "cls") for i in range(3)]


def test_quantised_model_keeps_the_heads_in_float_and_finds_the_same_fruit(rendered, tmp_path):
    out = tmp_path / "int8.onnx"
    how = quantize_detector(FLOAT_MODEL, out, images(rendered / "train"), max_images=6)
    assert how["calibration_images"] == 6 and len(how["float_nodes"]) == 6
    proto = onnx.load(str(out))
    weights = {i.name: i.data_type for i in proto.graph.initializer}
    convs = {n.name: n.input[1] for n in proto.graph.node if n.op_type == "Conv"}
    for name, w in convs.items():
        # the heads take float weights; the body's reach them through DequantizeLinear
        assert (weights.get(w) == onnx.TensorProto.FLOAT) == (name in how["float_nodes"]), name
    dequantised = {
        n.output[0]: n.input[0] for n in proto.graph.node if n.op_type == "DequantizeLinear"
    }
    for name, w in convs.items():
        if name not in how["float_nodes"]:
            assert weights[dequantised[w]] == onnx.TensorProto.INT8, name
    meta = {p.key: p.value for p in proto.metadata_props}
    assert meta["names"] == "{0: 'orange'}" and "int8" in meta["quantisation"]
    assert_same_fruit(OnnxDetector(FLOAT_MODEL), OnnxDetector(out), images(rendered / "heldout"))


def test_shipped_int8_model_finds_what_the_float_one_finds(rendered):
    float_det, int8_det = OnnxDetector(FLOAT_MODEL), OnnxDetector(DEFAULT_MODEL)
    assert int8_det.class_names == float_det.class_names == {0: "orange"}
    assert int8_det.input_hw == float_det.input_hw
    assert_same_fruit(float_det, int8_det, images(rendered / "heldout"))
    scores = [
        evaluate_detector(
            OnnxDetector(m, score_threshold=0.001), rendered / "heldout", progress=False
        )
        for m in (FLOAT_MODEL, DEFAULT_MODEL)
    ]
    assert scores[1]["ap50"] >= scores[0]["ap50"] - 0.03
    assert scores[1]["recall_visible"] >= scores[0]["recall_visible"] - 0.03
    assert scores[1]["centre_error_px"]["median"] <= scores[0]["centre_error_px"]["median"] + 0.5


def test_cli_quantises_scores_both_and_refuses_bad_input(rendered, tmp_path, capsys):
    out = tmp_path / "q.onnx"
    argv = ["quantize-detector", "--data", str(rendered), "--out", str(out), "--images", "4"]
    assert main(argv) == 0
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["quantisation"]["calibration_images"] == 4
    assert set(summary) >= {"heldout", "heldout_float", "onnx_bytes"}
    assert "int8  AP50" in capsys.readouterr().out
    empty = tmp_path / "empty"
    (empty / "train").mkdir(parents=True)
    argv = ["quantize-detector", "--data", str(empty), "--out", str(tmp_path / "x.onnx")]
    assert main(argv) == 2
    assert "no calibration images" in capsys.readouterr().out
    assert not (tmp_path / "x.onnx").exists()
    base = ["quantize-detector", "--data", str(rendered)]
    assert main([*base, "--out", str(tmp_path / "x.onnx"), "--images", "0"]) == 2
    assert "--images must be ≥ 1" in capsys.readouterr().out
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a model")
    assert main([*base, "--model", str(junk), "--out", str(tmp_path / "y.onnx")]) == 2
    assert str(junk) in capsys.readouterr().out
    # the 8-bit model is not quantised again, and the float one is never overwritten
    assert main([*base, "--model", str(DEFAULT_MODEL), "--out", str(tmp_path / "y.onnx")]) == 2
    assert "not a float model" in capsys.readouterr().out
    assert main([*base, "--model", str(out), "--out", str(out)]) == 2
    assert "the float model itself" in capsys.readouterr().out
    assert not (tmp_path / "x.onnx").exists() and not (tmp_path / "y.onnx").exists()


def test_the_commands_default_models_are_the_ones_the_cell_loads():
    from app.commands.detector import common as datasets

    assert datasets.FLOAT_MODEL == FLOAT_MODEL
    assert datasets.int8_of(datasets.FLOAT_MODEL) == DEFAULT_MODEL
