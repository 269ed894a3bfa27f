"""Labelled rig images: a tiny dataset of the default scenario, checked against its masks."""

import json

import cv2
import numpy as np
import pytest

from robot.sim.images import MIN_LABEL_PIXELS, render_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("images")
    meta = render_dataset(
        out, images_per_scenario=4, seed=7, scenarios=["default"], progress=False, masks=True
    )
    return out, meta


def test_metadata_counts_every_image(dataset):
    out, meta = dataset
    assert meta["images"] == 4 and meta["scenarios"]["default"]["images"] == 4
    c = meta["scenarios"]["default"]
    assert c["fixed"] + c["eih"] == 4 and c["fixed"] >= 1 and c["eih"] >= 1
    assert json.loads((out / "dataset.json").read_text())["seed"] == 7
    assert len(list((out / "images").glob("*.png"))) == 4


def test_pngs_decode_as_the_camera_image(dataset):
    out, _ = dataset
    for png in (out / "images").glob("*.png"):
        img = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
        assert img is not None and img.shape == (480, 640, 3) and img.dtype == np.uint8
        assert img.std() > 5, f"{png.name} is flat"


def test_boxes_match_instance_masks_and_yolo_labels(dataset):
    out, _ = dataset
    seen = 0
    for sidecar in sorted((out / "labels").glob("*.json")):
        meta = json.loads(sidecar.read_text())
        w, h = meta["width"], meta["height"]
        mask = cv2.imread(str(out / "masks" / f"{sidecar.stem}.png"), cv2.IMREAD_UNCHANGED)
        instances = mask.astype(np.int32) - 1
        yolo = []
        for label in meta["labels"]:
            ys, xs = np.nonzero(instances == label["id"])
            assert xs.size == label["visible_pixels"] > 0
            assert label["bbox_xyxy"] == [xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]
            assert 0.0 < label["visible_fraction"] <= 1.0 and label["distance_m"] > 0.1
            assert label["in_yolo"] == (label["visible_pixels"] >= MIN_LABEL_PIXELS)
            if label["in_yolo"]:
                yolo.append(label["bbox_xyxy"])
            seen += 1
        lines = (out / "labels" / f"{sidecar.stem}.txt").read_text().split("\n")[:-1]
        assert len(lines) == len(yolo)
        for line, (x0, y0, x1, y1) in zip(lines, yolo, strict=True):
            cls, cx, cy, bw, bh = line.split()
            cx, cy, bw, bh = float(cx), float(cy), float(bw), float(bh)
            assert cls == "0"
            assert cx - bw / 2 >= -1e-6 and cx + bw / 2 <= 1 + 1e-6
            assert cy - bh / 2 >= -1e-6 and cy + bh / 2 <= 1 + 1e-6
            assert np.allclose([cx * w, cy * h], [(x0 + x1) / 2, (y0 + y1) / 2], atol=1e-3)
            assert np.allclose([bw * w, bh * h], [x1 - x0, y1 - y0], atol=1e-3)
    assert seen >= 4, "the views should see some fruit"


def test_eye_in_hand_views_look_at_fruit_from_close(dataset):
    out, _ = dataset
    for sidecar in (out / "labels").glob("*_eih.json"):
        meta = json.loads(sidecar.read_text())
        assert meta["labels"], f"{sidecar.stem} sees no fruit"
        nearest = min(lb["distance_m"] for lb in meta["labels"])
        assert nearest < 0.85, f"{sidecar.stem}: nearest fruit {nearest:.2f} m"
