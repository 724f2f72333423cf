"""Pr / Re / F1 over a set of images at several overlap thresholds (Tables 3 and 4)."""

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ._matching import (
    PrecisionRecall,
    check_boxes,
    check_scores,
    match_detections,
    precision_recall_f1,
)


class EvaluationTable:
    """Pr, Re and F1 at each overlap threshold theta, as in the paper's Tables 3 and 4.

    Attributes (NumPy arrays, one entry per theta): `thetas`, `precision`, `recall`, `f1`,
    `true_positives`, `false_positives`; and `n_objects`, `n_images`.
    """

    def __init__(self, thetas: Sequence[float], results: Sequence[PrecisionRecall], n_images: int):
        self.thetas = np.asarray(thetas, dtype=np.float64)
        self.precision = np.array([r.precision for r in results])
        self.recall = np.array([r.recall for r in results])
        self.f1 = np.array([r.f1 for r in results])
        self.true_positives = np.array([r.true_positives for r in results], dtype=np.int64)
        self.false_positives = np.array([r.false_positives for r in results], dtype=np.int64)
        self.n_objects = results[0].n_objects if results else 0
        self.n_images = int(n_images)

    def __getitem__(self, theta: float) -> PrecisionRecall:
        """The `PrecisionRecall` at the threshold `theta`."""
        (idx,) = np.nonzero(np.isclose(self.thetas, theta))
        if idx.size == 0:
            raise KeyError(f"theta {theta} not evaluated; thetas are {self.thetas.tolist()}")
        i = int(idx[0])
        return PrecisionRecall(
            float(self.precision[i]),
            float(self.recall[i]),
            float(self.f1[i]),
            int(self.true_positives[i]),
            int(self.false_positives[i]),
            self.n_objects,
        )

    def as_dict(self) -> dict[str, Any]:
        """Plain-Python form (JSON-serialisable)."""
        return {
            "thetas": self.thetas.tolist(),
            "precision": self.precision.tolist(),
            "recall": self.recall.tolist(),
            "f1": self.f1.tolist(),
            "true_positives": self.true_positives.tolist(),
            "false_positives": self.false_positives.tolist(),
            "n_objects": self.n_objects,
            "n_images": self.n_images,
        }

    def __repr__(self) -> str:
        cells = ", ".join(
            f"a_o>{t:g}: Pr={p:.3f} Re={r:.3f} F1={f:.3f}"
            for t, p, r, f in zip(self.thetas, self.precision, self.recall, self.f1, strict=True)
        )
        return f"EvaluationTable({cells}; N_p={self.n_objects}, images={self.n_images})"


def _boxes_scores(item: Any, name: str) -> tuple[np.ndarray, np.ndarray]:
    if hasattr(item, "boxes") and hasattr(item, "scores"):
        boxes, scores = item.boxes, item.scores
    else:
        try:
            boxes, scores = item
        except (TypeError, ValueError):
            raise ValueError(
                f"{name}: expected an object with boxes and scores or a pair (boxes, scores), "
                f"got {type(item).__name__}"
            ) from None
    boxes = check_boxes(boxes, f"{name} boxes")
    return boxes, check_scores(scores, f"{name} scores", boxes.shape[0])


def evaluate(
    detections_per_image: Sequence[Any],
    gt_per_image: Sequence[Any],
    thetas: Sequence[float] = (0.3, 0.4, 0.5),
) -> EvaluationTable:
    """Precision, recall and F1 (eq. 8) pooled over images, at each overlap threshold.

    Every image is matched on its own (`match_detections`, PASCAL VOC rule); TP and FP
    are summed over the images and N_p is the total number of ground-truth objects.

    **Arguments:**

    - `detections_per_image`: one item per image, each either an object with `boxes`
      `(K, 4)` and `scores` `(K,)` attributes (e.g. `xrayjax.detection.Detections`) or a
      pair `(boxes, scores)`; `K` may be 0.
    - `gt_per_image`: one `(G, 4)` array of ground-truth boxes per image (G may be 0).
    - `thetas`: the overlap thresholds.

    Every box must be finite with `x1 <= x2` and `y1 <= y2` and of shape `(K, 4)` (an empty
    array stands for no box), every score finite, every theta in [0, 1): anything else is a
    `ValueError` naming the image and the argument (a box with `x2 < x1` is not a miss).

    **Returns:**

    An `EvaluationTable` (`table[0.5].f1`, `table.precision`, ...); format it with
    `format_table`.
    """
    if len(detections_per_image) != len(gt_per_image):
        raise ValueError(
            f"detections_per_image has {len(detections_per_image)} images but gt_per_image has "
            f"{len(gt_per_image)}"
        )
    thetas = tuple(float(t) for t in thetas)
    if not thetas:
        raise ValueError("thetas: expected at least one overlap threshold")
    for theta in thetas:
        if not 0.0 <= theta < 1.0:
            raise ValueError(f"thetas: expected overlap thresholds in [0, 1), got {theta}")
    dets = [
        _boxes_scores(d, f"detections_per_image[{i}]") for i, d in enumerate(detections_per_image)
    ]
    gts = [check_boxes(g, f"gt_per_image[{i}]") for i, g in enumerate(gt_per_image)]
    n_objects = sum(g.shape[0] for g in gts)
    results = []
    for theta in thetas:
        tp = fp = 0
        for (boxes, scores), gt in zip(dets, gts, strict=True):
            m = match_detections(boxes, scores, gt, theta)
            tp += m.true_positives
            fp += m.false_positives
        results.append(precision_recall_f1(tp, fp, n_objects))
    return EvaluationTable(thetas, results, len(gts))


def format_table(
    tables: Mapping[str, EvaluationTable], fmt: str = "markdown", percent: bool = True
) -> str:
    """Rows of methods, columns Pr / Re / F1 under each threshold a_o > theta (Tables 3/4).

    **Arguments:**

    - `tables`: method name -> `EvaluationTable`; all must share the same thetas.
    - `fmt`: `"markdown"` or `"csv"`.
    - `percent`: write values in percent (one decimal) rather than as fractions.

    **Returns:**

    The table as a string (with TP, FP and N_p columns at the end of each row).
    """
    if not tables:
        raise ValueError("tables: expected at least one method")
    if fmt not in ("markdown", "csv"):
        raise ValueError(f"fmt: expected 'markdown' or 'csv', got {fmt!r}")
    first = next(iter(tables.values()))
    for name, t in tables.items():
        if not np.array_equal(t.thetas, first.thetas):
            raise ValueError(
                f"tables[{name!r}] has thetas {t.thetas.tolist()}, expected {first.thetas.tolist()}"
            )
    header = ["method"]
    for t in first.thetas:
        header += [f"Pr (a_o>{t:g})", f"Re (a_o>{t:g})", f"F1 (a_o>{t:g})"]
    header += ["TP", "FP", "N_p"]

    def value(v: float) -> str:
        return f"{100 * v:.1f}" if percent else f"{v:.3f}"

    rows = []
    for name, t in tables.items():
        row = [name]
        for i in range(t.thetas.shape[0]):
            row += [value(t.precision[i]), value(t.recall[i]), value(t.f1[i])]
        row += [
            "/".join(str(x) for x in t.true_positives.tolist()),
            "/".join(str(x) for x in t.false_positives.tolist()),
            str(t.n_objects),
        ]
        rows.append(row)
    if fmt == "csv":
        return "\n".join(",".join(r) for r in [header, *rows]) + "\n"
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"
