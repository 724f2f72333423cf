"""IoU, PASCAL matching, eq. 8 and the table, on hand-computed cases."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from xrayjax.evaluation import (
    box_overlaps,
    evaluate,
    format_table,
    iou,
    iou_matrix,
    match_detections,
    precision_recall_f1,
)


def test_iou_hand_computed():
    # [0,2]x[0,2] and [1,3]x[1,3]: intersection 1, union 4 + 4 - 1 = 7.
    assert float(iou(jnp.array([0.0, 0, 2, 2]), jnp.array([1.0, 1, 3, 3]))) == pytest.approx(1 / 7)
    # Contained: [0,4]x[0,4] and [1,3]x[1,3]: 4 / 16.
    assert float(iou(np.array([0, 0, 4, 4]), np.array([1, 1, 3, 3]))) == pytest.approx(0.25)
    # Disjoint and touching boxes have no overlap; identical boxes have IoU 1.
    assert float(iou(jnp.array([0.0, 0, 1, 1]), jnp.array([1.0, 0, 2, 1]))) == 0.0
    assert float(iou(jnp.array([0.0, 0, 1, 1]), jnp.array([5.0, 5, 6, 6]))) == 0.0
    assert float(iou(jnp.array([2.0, 3, 7, 9]), jnp.array([2.0, 3, 7, 9]))) == pytest.approx(1.0)
    # Degenerate (zero-area) boxes: 0, not NaN.
    assert float(iou(jnp.zeros(4), jnp.zeros(4))) == 0.0


def test_iou_jit_and_symmetric():
    a = jnp.array([0.0, 0.0, 3.0, 2.0])
    b = jnp.array([1.0, -1.0, 4.0, 1.5])
    # intersection [1,3]x[0,1.5] = 3; areas 6 and 7.5
    assert float(jax.jit(iou)(a, b)) == pytest.approx(3 / (6 + 7.5 - 3))
    assert float(iou(b, a)) == pytest.approx(float(iou(a, b)))


def test_iou_matrix_against_loop_and_empty():
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 50, (5, 2))
    a = np.concatenate([xy, xy + rng.uniform(1, 30, (5, 2))], axis=1)
    xy = rng.uniform(0, 50, (3, 2))
    b = np.concatenate([xy, xy + rng.uniform(1, 30, (3, 2))], axis=1)
    table = np.asarray(iou_matrix(a, b))
    assert table.shape == (5, 3)
    for i in range(5):
        for j in range(3):
            # independent shapely-free computation with plain Python floats
            w = max(0.0, min(a[i, 2], b[j, 2]) - max(a[i, 0], b[j, 0]))
            h = max(0.0, min(a[i, 3], b[j, 3]) - max(a[i, 1], b[j, 1]))
            area = lambda r: (r[2] - r[0]) * (r[3] - r[1])
            assert table[i, j] == pytest.approx(w * h / (area(a[i]) + area(b[j]) - w * h))
    assert iou_matrix(np.zeros((0, 4)), b).shape == (0, 3)
    assert iou_matrix(a, np.zeros((0, 4))).shape == (5, 0)


def test_box_overlaps_equal_iou_matrix_and_give_the_covered_shares():
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 20, (40, 2))
    a = np.concatenate([xy, xy + np.maximum(rng.uniform(-2, 15, (40, 2)), 0)], axis=1)
    a[::5] = a[1]  # identical boxes; the clipped sizes above give some empty ones
    xy = rng.uniform(0, 20, (30, 2))
    b = np.concatenate([xy, xy + np.maximum(rng.uniform(-2, 15, (30, 2)), 0)], axis=1)
    assert np.any(a[:, 2] == a[:, 0]) and np.any(b[:, 3] == b[:, 1])
    out = box_overlaps(a, b)
    assert out.iou.shape == out.covered_a.shape == out.covered_b.shape == (40, 30)
    np.testing.assert_array_equal(out.iou, np.asarray(iou_matrix(a, b)))  # float64 here
    np.testing.assert_array_equal(box_overlaps(b, a).covered_a, out.covered_b.T)
    # [0,4]x[0,4] holds [1,3]x[1,3]: all of the small box is inside, a quarter of the large
    small, large = np.array([[1.0, 1, 3, 3]]), np.array([[0.0, 0, 4, 4], [3.0, 3, 3, 5]])
    got = box_overlaps(small, large)
    np.testing.assert_array_equal(got.iou, [[0.25, 0.0]])
    np.testing.assert_array_equal(got.covered_a, [[1.0, 0.0]])
    np.testing.assert_array_equal(got.covered_b, [[0.25, 0.0]])  # an empty box: 0, not NaN
    # the boxes' own precision, float64 for integers; empty tables
    assert box_overlaps(a.astype(np.float32), b.astype(np.float32)).iou.dtype == np.float32
    assert box_overlaps(np.array([[0, 0, 2, 2]]), np.array([[1, 1, 3, 3]])).iou.dtype == np.float64
    assert box_overlaps(np.zeros((0, 4)), b).iou.shape == (0, 30)
    with pytest.raises((ValueError, TypeError), match="boxes_b"):  # TypeError: jaxtyping
        box_overlaps(a, b[:, :3])


def test_match_greedy_by_score_pascal_rule():
    gt = np.array([[0.0, 0, 10, 10], [20, 0, 30, 10]])
    boxes = np.array(
        [
            [0.0, 0, 10, 10],  # exact on gt 0, low score
            [1.0, 0, 11, 10],  # IoU 9/11 with gt 0, highest score: takes gt 0
            [20.0, 0, 30, 10],  # exact on gt 1
            [50.0, 50, 60, 60],  # nowhere
        ]
    )
    scores = np.array([0.5, 0.9, 0.7, 0.8])
    m = match_detections(boxes, scores, gt, 0.5)
    np.testing.assert_array_equal(m.is_true, [False, True, True, False])
    np.testing.assert_array_equal(m.gt_index, [-1, 0, 1, -1])
    np.testing.assert_allclose(m.overlap, [1.0, 9 / 11, 1.0, 0.0])
    assert (m.true_positives, m.false_positives) == (2, 2)


def test_match_strict_threshold_and_taken_box():
    gt = np.array([[0.0, 0, 10, 10]])
    # IoU exactly 0.5 ([0,10]x[0,10] vs [0,10]x[0,5]... = 50/100) is not > 0.5.
    m = match_detections(np.array([[0.0, 0, 10, 5]]), np.array([1.0]), gt, 0.5)
    assert not m.is_true[0]
    m = match_detections(np.array([[0.0, 0, 10, 5]]), np.array([1.0]), gt, 0.4)
    assert m.is_true[0]
    # PASCAL: the detection's best box is taken, so it is a false alarm even though it
    # overlaps another object above theta.
    gt2 = np.array([[0.0, 0, 10, 10], [2.0, 0, 12, 10]])
    boxes = np.array([[0.0, 0, 10, 10], [0.5, 0, 10.5, 10]])
    m = match_detections(boxes, np.array([2.0, 1.0]), gt2, 0.3)
    np.testing.assert_array_equal(m.is_true, [True, False])


def test_match_empty_cases():
    m = match_detections(np.zeros((0, 4)), np.zeros(0), np.array([[0.0, 0, 1, 1]]), 0.5)
    assert m.is_true.shape == (0,) and m.true_positives == 0
    m = match_detections(np.array([[0.0, 0, 1, 1]]), np.array([1.0]), np.zeros((0, 4)), 0.5)
    np.testing.assert_array_equal(m.is_true, [False])
    assert m.false_positives == 1
    m = match_detections([], [], [], 0.5)
    assert m.is_true.shape == (0,)


def test_match_errors():
    with pytest.raises(ValueError, match="scores"):
        match_detections(np.zeros((2, 4)), [1.0], np.zeros((1, 4)), 0.5)
    with pytest.raises(ValueError, match="theta"):
        match_detections(np.zeros((1, 4)), [1.0], np.zeros((1, 4)), 1.5)
    with pytest.raises(ValueError, match="boxes: expected finite boxes"):
        match_detections(np.array([[0.0, 0, np.nan, 1]]), [1.0], np.zeros((1, 4)), 0.5)


def test_precision_recall_f1_eq8():
    r = precision_recall_f1(3, 1, 6)
    assert r.precision == pytest.approx(0.75)
    assert r.recall == pytest.approx(0.5)
    assert r.f1 == pytest.approx(2 * 0.75 * 0.5 / 1.25)
    # Nothing detected, objects present: Pr = 1 (no false alarm), Re = 0, F1 = 0.
    r = precision_recall_f1(0, 0, 4)
    assert (r.precision, r.recall, r.f1) == (1.0, 0.0, 0.0)
    # Only false alarms on images without objects.
    r = precision_recall_f1(0, 2, 0)
    assert (r.precision, r.recall, r.f1) == (0.0, 1.0, 0.0)
    # Nothing to find and nothing found: perfect.
    r = precision_recall_f1(0, 0, 0)
    assert (r.precision, r.recall, r.f1) == (1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="cannot exceed"):
        precision_recall_f1(3, 0, 2)
    with pytest.raises(ValueError, match="non-negative"):
        precision_recall_f1(-1, 0, 2)


class _Det:
    def __init__(self, boxes, scores):
        self.boxes = np.asarray(boxes, dtype=float).reshape(-1, 4)
        self.scores = np.asarray(scores, dtype=float)


def test_evaluate_pooled_over_images_and_table():
    gt = [
        np.array([[0.0, 0, 10, 10]]),
        np.array([[0.0, 0, 10, 10], [20, 20, 30, 30]]),
        np.zeros((0, 4)),
    ]
    dets = [
        _Det([[0.0, 0, 10, 6]], [1.0]),  # IoU 0.6: true at 0.3, 0.4, 0.5
        ([[0.0, 0, 10, 4.5], [20, 20, 30, 30]], [1.0, 0.5]),  # IoU 0.45 and 1.0
        ([[0.0, 0, 5, 5]], [0.3]),  # false alarm on an empty image
    ]
    table = evaluate(dets, gt)
    assert table.n_objects == 3 and table.n_images == 3
    np.testing.assert_array_equal(table.true_positives, [3, 3, 2])
    np.testing.assert_array_equal(table.false_positives, [1, 1, 2])
    np.testing.assert_allclose(table.precision, [0.75, 0.75, 0.5])
    np.testing.assert_allclose(table.recall, [1.0, 1.0, 2 / 3])
    assert table[0.5].f1 == pytest.approx(2 * 0.5 * (2 / 3) / (0.5 + 2 / 3))
    md = format_table({"AISM": table})
    lines = md.strip().splitlines()
    assert lines[0].startswith("| method | Pr (a_o>0.3) | Re (a_o>0.3) | F1 (a_o>0.3) |")
    assert lines[2].startswith(
        "| AISM | 75.0 | 100.0 | 85.7 | 75.0 | 100.0 | 85.7 | 50.0 | 66.7 | 57.1 |"
    )
    csv = format_table({"AISM": table}, fmt="csv", percent=False)
    assert csv.splitlines()[1].startswith("AISM,0.750,1.000,0.857")
    assert table.as_dict()["n_objects"] == 3
    with pytest.raises(KeyError):
        table[0.7]


def test_evaluate_empty_and_errors():
    table = evaluate([], [])
    assert table.n_objects == 0
    np.testing.assert_array_equal(table.f1, [1.0, 1.0, 1.0])
    table = evaluate([(np.zeros((0, 4)), np.zeros(0))], [np.array([[0.0, 0, 1, 1]])])
    np.testing.assert_array_equal(table.recall, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="gt_per_image"):
        evaluate([([], [])], [])
    with pytest.raises(ValueError, match="thetas"):
        evaluate([], [], thetas=())
