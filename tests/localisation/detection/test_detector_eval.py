"""AP50 and recall on hand-made cases."""

import math

import numpy as np
import pytest

from localisation.detection.metrics import average_precision, centre_errors, iou_matrix, recall_at
from localisation.types import Detection

A = (10.0, 10.0, 50.0, 50.0)
B = (100.0, 100.0, 140.0, 160.0)
C = (200.0, 20.0, 230.0, 50.0)


def shifted(box, dx):
    return (box[0] + dx, box[1], box[2] + dx, box[3])


def test_iou_matrix():
    ious = iou_matrix(np.array([A, shifted(A, 20)]), np.array([A, B]))
    assert ious[0, 0] == pytest.approx(1.0)
    assert ious[1, 0] == pytest.approx(800 / 2400)  # 20×40 overlap of two 40×40 boxes
    assert ious[0, 1] == 0.0 and ious[1, 1] == 0.0


def test_perfect_detections_give_ap_1():
    gt = [np.array([A, B]), np.array([C])]
    dets = [[(A, 0.9), (B, 0.8)], [(C, 0.7)]]
    assert average_precision(dets, gt) == pytest.approx(1.0)


def test_detection_objects_are_accepted():
    gt = [np.array([A])]
    dets = [[Detection(A, 0.9, 0, "orange")]]
    assert average_precision(dets, gt) == pytest.approx(1.0)


def test_a_missed_box_caps_recall():
    gt = [np.array([A, B]), np.array([C])]
    dets = [[(A, 0.9), (B, 0.8)], []]
    # precision 1 up to recall 2/3, nothing after
    assert average_precision(dets, gt) == pytest.approx(2 / 3)


def test_false_positive_below_every_hit_costs_nothing():
    gt = [np.array([A, B])]
    dets = [[(A, 0.9), (B, 0.8), (C, 0.1)]]
    assert average_precision(dets, gt) == pytest.approx(1.0)


def test_false_positive_above_the_hits_lowers_ap():
    gt = [np.array([A, B])]
    dets = [[(C, 0.95), (A, 0.9), (B, 0.8)]]
    # ranks: FP, TP (P=1/2, R=1/2), TP (P=2/3, R=1) → envelope 2/3 everywhere
    assert average_precision(dets, gt) == pytest.approx(2 / 3)


def test_duplicate_detection_is_a_false_positive():
    gt = [np.array([A, B])]
    dets = [[(A, 0.9), (shifted(A, 2), 0.85), (B, 0.8)]]
    # TP (R=1/2, P=1), FP, TP (R=1, P=2/3): 1/2·1 + 1/2·2/3
    assert average_precision(dets, gt) == pytest.approx(0.5 + 1 / 3)


def test_iou_threshold_decides_a_hit():
    gt = [np.array([A])]
    loose = [[(shifted(A, 20), 0.9)]]  # IoU 1/3
    assert average_precision(loose, gt, iou=0.5) == 0.0
    assert average_precision(loose, gt, iou=0.3) == pytest.approx(1.0)


def test_ignored_boxes_are_neither_hits_nor_false_positives():
    gt = [np.array([A, B])]
    ignore = [np.array([False, True])]
    assert average_precision([[(A, 0.9), (B, 0.95)]], gt, ignore=ignore) == pytest.approx(1.0)
    assert average_precision([[(A, 0.9)]], gt, ignore=ignore) == pytest.approx(1.0)


def test_no_positives_is_nan_and_mismatched_lengths_raise():
    assert math.isnan(average_precision([[(A, 0.5)]], [np.zeros((0, 4))]))
    with pytest.raises(ValueError, match="images"):
        average_precision([[], []], [np.array([A])])


def test_recall_counts_only_well_visible_fruit_at_the_operating_point():
    gt = [np.array([A, B, C])]
    vf = [np.array([0.9, 0.6, 0.2])]
    dets = [[(A, 0.9), (B, 0.1), (C, 0.8)]]
    # A found, B below the threshold, C too hidden to count
    assert recall_at(dets, gt, vf, score_threshold=0.25) == pytest.approx(0.5)
    assert recall_at(dets, gt, vf, score_threshold=0.05) == pytest.approx(1.0)
    assert recall_at(dets, gt, vf, min_visible_fraction=0.1) == pytest.approx(2 / 3)


def test_centre_errors_of_found_well_visible_boxes():
    gt = [np.array([A, B, C])]
    vf = [np.array([0.9, 0.9, 0.2])]
    # A found 3 px right and 4 px down, B only below the operating point, C too hidden
    dets = [[((13.0, 14.0, 53.0, 54.0), 0.9), (B, 0.1), (C, 0.8)]]
    assert centre_errors(dets, gt, vf).tolist() == pytest.approx([5.0])
    assert sorted(centre_errors(dets, gt, vf, score_threshold=0.05)) == pytest.approx([0, 5])
    # a box shifted by its own width overlaps nothing: no error, not a huge one
    assert len(centre_errors([[(shifted(A, 40), 0.9)]], [np.array([A])], [np.array([1.0])])) == 0


def test_a_box_two_fruit_overlap_is_one_fruits_centre_error():
    # two true boxes 4 px apart and one detection on the first: one match, one error
    gt = [np.array([A, shifted(A, 4)])]
    errors = centre_errors([[(A, 0.9)]], gt, [np.array([1.0, 1.0])])
    assert errors.tolist() == [0.0]
