"""One-to-one matching of detections to ground truth (PASCAL VOC rule) and eq. 8."""

from typing import Any, NamedTuple

import numpy as np
from jaxtyping import ArrayLike, Bool, Float, Int, Real

from ._iou import check_host_boxes, iou_matrix


def check_boxes(x: Any, name: str) -> np.ndarray:
    """`x` as `(N, 4)` float64 boxes, or a `ValueError` naming `name`: any empty array is
    `(0, 4)`; other shapes, NaN or inf, and `x2 < x1` or `y2 < y1` are errors."""
    a = np.asarray(x, dtype=np.float64)
    if a.size == 0:
        return np.zeros((0, 4))
    if a.ndim != 2 or a.shape[1] != 4:
        raise ValueError(f"{name}: expected shape (N, 4) boxes (x1, y1, x2, y2), got {a.shape}")
    check_host_boxes(a, name)
    return a


def check_scores(x: Any, name: str, n: int) -> np.ndarray:
    """`x` as `(n,)` float64 finite scores, or a `ValueError` naming `name`."""
    s = np.asarray(x, dtype=np.float64)
    if s.size == 0 and n == 0:
        return np.zeros(0)
    if s.ndim != 1 or s.shape[0] != n:
        raise ValueError(f"{name}: expected {n} scores (one per box), got shape {s.shape}")
    bad = ~np.isfinite(s)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{name}: expected finite scores, entry {i} is {s[i]}")
    return s


class Matching(NamedTuple):
    """Result of `match_detections`, one entry per detection in the order given.

    - `is_true`: `(K,)` bool, the detection is a true positive.
    - `gt_index`: `(K,)` int, the ground-truth box it was matched to, or -1.
    - `overlap`: `(K,)` float, its largest IoU with any ground-truth box (0 when there is none).
    """

    is_true: Bool[np.ndarray, " k"]
    gt_index: Int[np.ndarray, " k"]
    overlap: Float[np.ndarray, " k"]

    @property
    def true_positives(self) -> int:
        return int(np.sum(self.is_true))

    @property
    def false_positives(self) -> int:
        return int(self.is_true.shape[0] - np.sum(self.is_true))


def match_detections(
    boxes: Real[ArrayLike, "k 4"] | list,
    scores: Real[ArrayLike, " k"] | list,
    gt_boxes: Real[ArrayLike, "g 4"] | list,
    theta: float = 0.5,
) -> Matching:
    """Greedy one-to-one matching of detections to ground truth, PASCAL VOC rule.

    Detections are visited by decreasing score (ties: the order given). Each takes the
    ground-truth box it overlaps most (largest IoU a_o); it is a true positive when
    a_o > theta and that box is not yet taken by a higher-scored detection, otherwise a
    false positive (a second detection of a taken object is a false alarm).

    **Arguments:**

    - `boxes`: `(K, 4)` detected boxes `(x1, y1, x2, y2)`; `K` may be 0.
    - `scores`: `(K,)` their scores.
    - `gt_boxes`: `(G, 4)` ground-truth boxes; `G` may be 0.
    - `theta`: overlap threshold (the paper uses 0.3, 0.4, 0.5).

    Boxes must be finite with `x1 <= x2` and `y1 <= y2`, scores finite: anything else is a
    `ValueError` naming the argument.

    **Returns:**

    A `Matching` with `is_true`, `gt_index`, `overlap`, in the order of `boxes`.
    """
    det = check_boxes(boxes, "boxes")
    gt = check_boxes(gt_boxes, "gt_boxes")
    sc = check_scores(scores, "scores", det.shape[0])
    if not 0.0 <= theta < 1.0:
        raise ValueError(f"theta: expected an overlap threshold in [0, 1), got {theta}")
    k = det.shape[0]
    is_true = np.zeros(k, dtype=bool)
    gt_index = np.full(k, -1, dtype=np.int64)
    overlap = np.zeros(k)
    if k == 0 or gt.shape[0] == 0:
        return Matching(is_true, gt_index, overlap)
    table = np.asarray(iou_matrix(det, gt))
    taken = np.zeros(gt.shape[0], dtype=bool)
    for i in np.argsort(-sc, kind="stable"):
        j = int(np.argmax(table[i]))
        overlap[i] = table[i, j]
        if table[i, j] > theta and not taken[j]:
            taken[j] = True
            is_true[i] = True
            gt_index[i] = j
    return Matching(is_true, gt_index, overlap)


class PrecisionRecall(NamedTuple):
    """Precision, recall and F1 of eq. 8, with the counts they come from."""

    precision: float
    recall: float
    f1: float
    true_positives: int
    false_positives: int
    n_objects: int


def precision_recall_f1(
    true_positives: int, false_positives: int, n_objects: int
) -> PrecisionRecall:
    """The paper's eq. 8: Pr = TP / (TP + FP), Re = TP / N_p, F1 = 2 Pr Re / (Pr + Re).

    `N_p` is the number of objects to find (ground-truth boxes), so a missed object
    lowers recall and a duplicate detection counts as a false positive.
    Zero denominators: Pr = 1 when nothing was detected (no false alarm was made),
    Re = 1 when there was nothing to find, F1 = 0 when Pr + Re = 0.

    **Arguments:**

    - `true_positives`: TP, detections matched to an object.
    - `false_positives`: FP, the other detections.
    - `n_objects`: N_p, objects in the ground truth (at least TP).

    **Returns:**

    A `PrecisionRecall` (precision, recall, f1 in [0, 1], and the counts).
    """
    tp, fp, n = int(true_positives), int(false_positives), int(n_objects)
    if tp < 0 or fp < 0 or n < 0:
        raise ValueError(f"counts must be non-negative, got TP={tp}, FP={fp}, N_p={n}")
    if tp > n:
        raise ValueError(f"true_positives ({tp}) cannot exceed n_objects ({n})")
    precision = tp / (tp + fp) if tp + fp > 0 else 1.0
    recall = tp / n if n > 0 else 1.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    return PrecisionRecall(precision, recall, f1, tp, fp, n)
