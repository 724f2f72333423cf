"""Bad boxes and scores in scoring: NaN / inf, inverted boxes (x2 < x1 or y2 < y1) and
corner arrays of the wrong shape are errors naming the argument, not misses or zeros; good
input gives the values of brute-force computations."""

import equinox as eqx
import jax
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from xrayjax.evaluation import box_overlaps, evaluate, iou, iou_matrix, match_detections

prop = settings(max_examples=10, deadline=None)
# Under `jax.jit` an `equinox.error_if` error surfaces as XLA's run-time error, whose Python
# type (a RuntimeError or a ValueError) varies with the computation; the message is equinox's.
JIT_ERRORS = (RuntimeError, ValueError)

GOOD = np.array([10.0, 20.0, 30.0, 50.0])
BAD_BOXES = [
    pytest.param([np.nan, 20.0, 30.0, 50.0], "must be finite", "finite", id="nan"),
    pytest.param([10.0, 20.0, np.inf, 50.0], "must be finite", "finite", id="inf"),
    pytest.param([30.0, 20.0, 10.0, 50.0], "must have x1 <= x2", "x1 <= x2", id="x2<x1"),
    pytest.param(
        [10.0, 50.0, 30.0, 20.0], "must have x1 <= x2 and y1 <= y2", "y1 <= y2", id="y2<y1"
    ),
]


# --- iou and iou_matrix (JAX): equinox.error_if, eager and jitted --------------------------


@pytest.mark.parametrize("bad, message, _", BAD_BOXES)
def test_iou_of_a_bad_box_is_an_error(bad, message, _):
    bad = np.array(bad)
    for fn, error in (
        (iou, eqx.EquinoxRuntimeError),
        (eqx.filter_jit(iou), eqx.EquinoxRuntimeError),
        (jax.jit(iou), JIT_ERRORS),
    ):
        with pytest.raises(error, match=f"box_a {message}"):
            fn(bad, GOOD)
        with pytest.raises(error, match=f"box_b {message}"):
            fn(GOOD, bad)
    many = jax.jit(jax.vmap(iou, in_axes=(0, None)))
    with pytest.raises(JIT_ERRORS, match=f"box_a {message}"):
        many(np.stack([GOOD, bad, GOOD]), GOOD)


@pytest.mark.parametrize("bad, message, _", BAD_BOXES)
def test_iou_matrix_of_a_bad_box_is_an_error(bad, message, _):
    table = np.stack([GOOD, GOOD + 5, np.array(bad)])
    for fn, error in ((iou_matrix, eqx.EquinoxRuntimeError), (jax.jit(iou_matrix), JIT_ERRORS)):
        with pytest.raises(error, match=f"boxes_a {message}"):
            fn(table, GOOD[None])
        with pytest.raises(error, match=f"boxes_b {message}"):
            fn(GOOD[None], table)


def test_iou_needs_one_box_of_shape_4():
    """A (2, 2) corner array is not a box: no silent reshape."""
    corners = np.array([[10.0, 20.0], [30.0, 50.0]])
    with pytest.raises((ValueError, TypeError), match="box_a"):  # TypeError: jaxtyping
        iou(corners, GOOD)
    with pytest.raises((ValueError, TypeError), match="boxes_b"):
        iou_matrix(GOOD[None], corners)


# --- host code: box_overlaps, match_detections, evaluate (ValueError) ----------------------


@pytest.mark.parametrize("bad, _, expected", BAD_BOXES)
def test_box_overlaps_of_a_bad_box_names_the_argument_and_row(bad, _, expected):
    table = np.stack([GOOD, GOOD + 5, np.array(bad)])
    with pytest.raises(ValueError, match=rf"boxes_a: expected .*{expected}.*row 2"):
        box_overlaps(table, GOOD[None])
    with pytest.raises(ValueError, match=rf"boxes_b: expected .*{expected}.*row 2"):
        box_overlaps(GOOD[None], table)


@pytest.mark.parametrize("bad, _, expected", BAD_BOXES)
def test_match_detections_of_a_bad_box_is_an_error(bad, _, expected):
    boxes = np.stack([GOOD, np.array(bad)])
    with pytest.raises(ValueError, match=rf"boxes: expected .*{expected}.*row 1"):
        match_detections(boxes, [0.9, 0.8], GOOD[None], 0.5)
    with pytest.raises(ValueError, match=rf"gt_boxes: expected .*{expected}.*row 1"):
        match_detections(GOOD[None], [0.9], boxes, 0.5)


@pytest.mark.parametrize("score", [np.nan, np.inf, -np.inf])
def test_non_finite_scores_are_errors(score):
    with pytest.raises(ValueError, match="scores: expected finite scores, entry 1"):
        match_detections(np.stack([GOOD, GOOD + 1]), [0.9, score], GOOD[None], 0.5)
    dets = [(GOOD[None], [0.5]), (np.stack([GOOD, GOOD + 1]), [0.9, score])]
    with pytest.raises(ValueError, match=r"detections_per_image\[1\] scores: expected finite"):
        evaluate(dets, [GOOD[None], GOOD[None]])


def test_evaluate_inverted_ground_truth_is_an_error_not_a_miss():
    """The reported case: a correct detection against a ground-truth box written with
    x2 < x1 was scored as a miss."""
    inverted = np.array([[30.0, 20.0, 10.0, 50.0]])
    with pytest.raises(ValueError, match=r"gt_per_image\[0\]: expected boxes .*x1 <= x2.*row 0"):
        evaluate([(GOOD[None], [0.9])], [inverted])
    with pytest.raises(ValueError, match=r"detections_per_image\[0\] boxes: .*x1 <= x2"):
        evaluate([(inverted, [0.9])], [GOOD[None]])
    # the same box in the right order is a hit
    assert evaluate([(GOOD[None], [0.9])], [inverted[:, [2, 1, 0, 3]]])[0.5].true_positives == 1


@pytest.mark.parametrize(
    "shape_bad",
    [
        pytest.param(np.array([[10.0, 20.0], [30.0, 50.0]]), id="2x2-corners"),
        pytest.param(np.arange(8.0).reshape(4, 2), id="4x2"),
        pytest.param(np.arange(12.0).reshape(2, 6), id="2x6"),
        pytest.param(GOOD, id="flat-(4,)"),
    ],
)
def test_evaluate_refuses_boxes_of_the_wrong_shape(shape_bad):
    """Before, any array of 4k numbers was reshaped into k boxes."""
    with pytest.raises(ValueError, match=r"gt_per_image\[0\]: expected shape \(N, 4\)"):
        evaluate([(GOOD[None], [0.9])], [shape_bad])
    with pytest.raises(ValueError, match=r"detections_per_image\[0\] boxes: expected shape"):
        evaluate([(shape_bad, [0.9] * (shape_bad.size // 4))], [GOOD[None]])
    with pytest.raises(ValueError, match=r"gt_boxes: expected shape \(N, 4\)"):
        match_detections(GOOD[None], [0.9], shape_bad.tolist(), 0.5)  # a list: no jaxtyping


def test_evaluate_other_bad_items():
    with pytest.raises(ValueError, match=r"detections_per_image\[1\]: expected an object"):
        evaluate([(GOOD[None], [0.9]), 3.0], [GOOD[None], GOOD[None]])
    with pytest.raises(ValueError, match=r"detections_per_image\[0\] scores: expected 2 scores"):
        evaluate([(np.stack([GOOD, GOOD]), [0.9])], [GOOD[None]])
    for theta in (np.nan, -0.1, 1.0):
        with pytest.raises(ValueError, match="thetas: expected overlap thresholds in"):
            evaluate([(GOOD[None], [0.9])], [GOOD[None]], thetas=(0.3, theta))


def test_empty_and_zero_area_boxes_are_valid():
    """Empty arrays stand for no box; a box with x1 == x2 (zero area) is a box, IoU 0."""
    flat = np.array([10.0, 20.0, 10.0, 50.0])
    assert float(iou(flat, GOOD)) == 0.0
    assert float(iou(flat, flat)) == 0.0
    np.testing.assert_array_equal(box_overlaps(flat[None], GOOD[None]).iou, [[0.0]])
    table = evaluate([(np.zeros((0, 4)), []), ([], [])], [[], np.zeros(0)])
    assert table.n_objects == 0 and table.true_positives.tolist() == [0, 0, 0]


# --- good input: brute-force values ---------------------------------------------------------


def raster_iou(a, b):
    """IoU of integer boxes by counting the unit cells of a pixel grid (independent of the
    closed form): cell (i, j) covers [i, i + 1] x [j, j + 1]."""
    grid = np.zeros((2, 64, 64), bool)
    for k, (x1, y1, x2, y2) in enumerate((a, b)):
        grid[k, int(x1) : int(x2), int(y1) : int(y2)] = True
    inter = np.sum(grid[0] & grid[1])
    union = np.sum(grid[0] | grid[1])
    return inter / union if union else 0.0, inter, grid[0].sum(), grid[1].sum()


boxes_int = st.tuples(
    st.integers(0, 40), st.integers(0, 40), st.integers(0, 20), st.integers(0, 20)
).map(lambda t: np.array([t[0], t[1], t[0] + t[2], t[1] + t[3]], float))


@prop
@given(st.lists(boxes_int, min_size=1, max_size=5), st.lists(boxes_int, min_size=1, max_size=4))
def test_checked_overlaps_equal_pixel_counts(a, b):
    a, b = np.stack(a), np.stack(b)
    table = np.asarray(jax.jit(iou_matrix)(a, b))
    host = box_overlaps(a, b)
    for i in range(a.shape[0]):
        for j in range(b.shape[0]):
            ref, inter, area_a, area_b = raster_iou(a[i], b[j])
            assert table[i, j] == pytest.approx(ref, abs=1e-12)
            assert float(iou(a[i], b[j])) == pytest.approx(ref, abs=1e-12)
            assert host.iou[i, j] == pytest.approx(ref, abs=1e-12)
            assert host.covered_a[i, j] == pytest.approx(inter / area_a if area_a else 0.0)
            assert host.covered_b[i, j] == pytest.approx(inter / area_b if area_b else 0.0)


def brute_force_counts(dets, gts, theta):
    """PASCAL greedy matching written out over every image, with raster IoUs."""
    tp = fp = 0
    for (boxes, scores), gt in zip(dets, gts, strict=True):
        taken = set()
        for i in sorted(range(len(scores)), key=lambda i: (-scores[i], i)):
            overlaps = [raster_iou(boxes[i], g)[0] for g in gt]
            j = int(np.argmax(overlaps)) if overlaps else -1
            if j >= 0 and overlaps[j] > theta and j not in taken:
                taken.add(j)
                tp += 1
            else:
                fp += 1
    return tp, fp


@prop
@given(
    st.lists(
        st.tuples(
            st.lists(st.tuples(boxes_int, st.floats(0, 1)), max_size=4),
            st.lists(boxes_int, max_size=3),
        ),
        min_size=1,
        max_size=3,
    )
)
def test_checked_evaluate_equals_brute_force_matching(images):
    dets = [
        (np.stack([b for b, _ in d]) if d else np.zeros((0, 4)), [s for _, s in d])
        for d, _ in images
    ]
    gts = [np.stack(g) if g else np.zeros((0, 4)) for _, g in images]
    table = evaluate(dets, gts, thetas=(0.3, 0.5))
    for k, theta in enumerate((0.3, 0.5)):
        tp, fp = brute_force_counts(dets, gts, theta)
        assert (table.true_positives[k], table.false_positives[k]) == (tp, fp)
    assert table.n_objects == sum(g.shape[0] for g in gts)
