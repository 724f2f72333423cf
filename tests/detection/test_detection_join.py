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
    boxes, scores, source, support = join_detections(
        FIRST, [5.0, 4.0], SECOND, [9.0, 8.0, 7.0, 6.0, 0.5]
    )
    np.testing.assert_array_equal(boxes, np.concatenate([FIRST, SECOND[[1, 4]]]))
    np.testing.assert_array_equal(scores, [5.0, 4.0, 8.0, 0.5])  # each detector's own
    np.testing.assert_array_equal(source, [0, 0, 1, 1])
    assert support is None


def test_join_merge_iou_decides_the_touching_box():
    # IoU 1 / 540 = 0.00185: covered below that merge_iou, kept above it.
    _, _, source, _ = join_detections(FIRST, [1.0, 1.0], SECOND[4:], [1.0], merge_iou=0.0018)
    np.testing.assert_array_equal(source, [0, 0])
    _, _, source, _ = join_detections(FIRST, [1.0, 1.0], SECOND[4:], [1.0], merge_iou=0.0019)
    np.testing.assert_array_equal(source, [0, 0, 1])


def test_join_with_an_empty_side():
    boxes, scores, source, support = join_detections(np.zeros((0, 4)), [], SECOND, np.arange(5.0))
    np.testing.assert_array_equal(boxes, SECOND)
    np.testing.assert_array_equal(source, np.ones(5))
    boxes, scores, source, support = join_detections(FIRST, [2.0, 1.0], np.zeros((0, 4)), [])
    np.testing.assert_array_equal(boxes, FIRST)
    np.testing.assert_array_equal(source, [0, 0])
    boxes, scores, source, support = join_detections(np.zeros((0, 4)), [], np.zeros((0, 4)), [])
    assert boxes.shape == (0, 4) and scores.shape == (0,) and source.shape == (0,)


def test_join_fuses_the_covered_boxes_weighted_by_support():
    # FIRST[0] covers SECOND[0] and SECOND[2], FIRST[1] covers SECOND[3]; SECOND[1] and
    # SECOND[4] are new.
    p1, p2 = np.array([4.0, 2.0]), np.array([6.0, 3.0, 2.0, 1.0, 5.0])
    joined = join_detections(FIRST, [5.0, 4.0], SECOND, np.ones(5), 0.05, p1, p2)
    first = (4 * FIRST[0] + 6 * SECOND[0] + 2 * SECOND[2]) / 12
    second = (2 * FIRST[1] + 1 * SECOND[3]) / 3
    np.testing.assert_allclose(joined.boxes, [first, second, SECOND[1], SECOND[4]])
    np.testing.assert_array_equal(joined.support, [12, 3, 3, 5])
    np.testing.assert_array_equal(joined.scores, [5.0, 4.0, 1.0, 1.0])
    np.testing.assert_array_equal(joined.source, [0, 0, 1, 1])
    # Which boxes are kept does not depend on fusing.
    plain = join_detections(FIRST, [5.0, 4.0], SECOND, np.ones(5))
    np.testing.assert_array_equal(plain.source, joined.source)


def test_join_gives_a_covered_box_to_the_first_box_it_overlaps_most():
    first = np.array([[0.0, 0.0, 10.0, 10.0], [8.0, 0.0, 18.0, 10.0]])
    second = np.array([[7.0, 0.0, 17.0, 10.0]])  # IoU 3/17 with the first, 9/11 with the second
    joined = join_detections(first, [2.0, 1.0], second, [1.0], 0.05, [1.0, 1.0], [1.0])
    np.testing.assert_allclose(joined.boxes, [first[0], (first[1] + second[0]) / 2])
    np.testing.assert_array_equal(joined.support, [1, 2])


def test_join_chains_to_the_support_weighted_mean():
    a, b, c = (np.array([[x, 0.0, x + 10.0, 10.0]]) for x in (0.0, 1.0, 2.0))
    ab = join_detections(a, [1.0], b, [1.0], 0.05, [1.0], [2.0])
    abc = join_detections(ab.boxes, ab.scores, c, [1.0], 0.05, ab.support, [3.0])
    np.testing.assert_allclose(abc.boxes, (a + 2 * b + 3 * c) / 6)
    np.testing.assert_array_equal(abc.support, [6])


def test_join_rejects_bad_input():
    with pytest.raises(ValueError, match="first_boxes, first_scores: expected"):
        join_detections(FIRST, [1.0], SECOND, np.ones(5))
    with pytest.raises(ValueError, match="second_boxes, second_scores: expected"):
        join_detections(FIRST, [1.0, 1.0], SECOND, np.ones(4))
    with pytest.raises(ValueError, match="merge_iou: expected a value in"):
        join_detections(FIRST, [1.0, 1.0], SECOND, np.ones(5), merge_iou=1.5)
    with pytest.raises(ValueError, match="first_support, second_support: expected both"):
        join_detections(FIRST, [1.0, 1.0], SECOND, np.ones(5), first_support=[1, 1])
    with pytest.raises(ValueError, match=r"second_support: expected \(5,\) non-negative"):
        join_detections(FIRST, [1.0, 1.0], SECOND, np.ones(5), 0.05, [1, 1], [1, 1])
    with pytest.raises(ValueError, match=r"first_support: expected \(2,\) non-negative"):
        join_detections(FIRST, [1.0, 1.0], SECOND, np.ones(5), 0.05, [1, -1], np.ones(5))
