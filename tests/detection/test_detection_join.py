"""`join_detections`: the detections of two detectors on one image, on hand-made boxes."""

import numpy as np
import pytest

from xrayjax.detection import join_detections

FIRST = np.array([[0.0, 0.0, 10.0, 10.0], [100.0, 0.0, 120.0, 40.0]])
SECOND = np.array(
    [
        [1.0, 1.0, 11.0, 11.0],  # IoU 81 / 119 = 0.68 with FIRST[0]: covered
        [50.0, 50.0, 60.0, 60.0],  # far from both: kept
        [-5.0, -5.0, 30.0, 30.0],  # holds all of FIRST[0] (IoU 100 / 1225): covered
        [102.0, 2.0, 104.0, 4.0],  # lies inside FIRST[1] (IoU 4 / 800): covered
        [9.0, 9.0, 30.0, 30.0],  # touches FIRST[0]: IoU 1 / 540, 1/441 and 1/100 inside
    ]
)


def test_join_keeps_the_first_and_the_uncovered_second():
    boxes, scores, source = join_detections(FIRST, [5.0, 4.0], SECOND, [9.0, 8.0, 7.0, 6.0, 0.5])
    np.testing.assert_array_equal(boxes, np.concatenate([FIRST, SECOND[[1, 4]]]))
    np.testing.assert_array_equal(scores, [5.0, 4.0, 8.0, 0.5])  # each detector's own
    np.testing.assert_array_equal(source, [0, 0, 1, 1])


def test_join_merge_iou_decides_the_touching_box():
    # IoU 1 / 540 = 0.00185: covered below that merge_iou, kept above it.
    _, _, source = join_detections(FIRST, [1.0, 1.0], SECOND[4:], [1.0], merge_iou=0.0018)
    np.testing.assert_array_equal(source, [0, 0])
    _, _, source = join_detections(FIRST, [1.0, 1.0], SECOND[4:], [1.0], merge_iou=0.0019)
    np.testing.assert_array_equal(source, [0, 0, 1])


def test_join_with_an_empty_side():
    boxes, scores, source = join_detections(np.zeros((0, 4)), [], SECOND, np.arange(5.0))
    np.testing.assert_array_equal(boxes, SECOND)
    np.testing.assert_array_equal(source, np.ones(5))
    boxes, scores, source = join_detections(FIRST, [2.0, 1.0], np.zeros((0, 4)), [])
    np.testing.assert_array_equal(boxes, FIRST)
    np.testing.assert_array_equal(source, [0, 0])
    boxes, scores, source = join_detections(np.zeros((0, 4)), [], np.zeros((0, 4)), [])
    assert boxes.shape == (0, 4) and scores.shape == (0,) and source.shape == (0,)


def test_join_rejects_bad_input():
    with pytest.raises(ValueError, match="first_boxes, first_scores: expected"):
        join_detections(FIRST, [1.0], SECOND, np.ones(5))
    with pytest.raises(ValueError, match="second_boxes, second_scores: expected"):
        join_detections(FIRST, [1.0, 1.0], SECOND, np.ones(4))
    with pytest.raises(ValueError, match="merge_iou: expected a value in"):
        join_detections(FIRST, [1.0, 1.0], SECOND, np.ones(5), merge_iou=1.5)
