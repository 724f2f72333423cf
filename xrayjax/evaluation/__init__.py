"""Scoring detections: IoU, PASCAL VOC matching, Pr / Re / F1 (eq. 8), the paper's tables.

Boxes are `(x1, y1, x2, y2)` with `x1 <= x2`, `y1 <= y2`, in `(4,)` or `(N, 4)` arrays; a NaN
or inf box or score, an inverted box or another shape is an error naming the argument
(`ValueError` on the host, `equinox.error_if` in `iou` and `iou_matrix`, inside `jit` too).
"""

from ._confusion import confusion_matrix as confusion_matrix
from ._evaluate import (
    EvaluationTable as EvaluationTable,
    evaluate as evaluate,
    format_table as format_table,
)
from ._iou import (
    BoxOverlaps as BoxOverlaps,
    box_overlaps as box_overlaps,
    iou as iou,
    iou_matrix as iou_matrix,
)
from ._matching import (
    Matching as Matching,
    PrecisionRecall as PrecisionRecall,
    match_detections as match_detections,
    precision_recall_f1 as precision_recall_f1,
)
