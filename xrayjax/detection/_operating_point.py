"""A model's operating point: several looks at an image, each at its own calibrated score
threshold, joined into one set of detections."""

from collections.abc import Sequence
from typing import Any

import numpy as np
from jaxtyping import ArrayLike

from ._config import DetectConfig, OperatingPoint
from ._detect import Joined, detect, join_detections
from ._model import AISMModel
from ._threshold import threshold_from_negatives


def join_looks(
    looks: Sequence[tuple[ArrayLike, ArrayLike, ArrayLike]],
    merge_iou: float = 0.05,
    fuse: bool = False,
) -> Joined:
    """The detections of several looks at one image joined in order (`join_detections`,
    look by look): all of the first look's, then those of each further look that none of
    the detections joined so far covers. With `fuse`, the boxes of one object are fused,
    weighted by their distinct supporting keypoints (a joined box's support is the sum of
    those behind it, so a third look is weighed against all the keypoints of the first
    two).

    **Arguments:**

    - `looks`: for each look, `(boxes (K, 4), scores (K,), support (K,))`: its kept
      detections and their distinct supporting keypoints (`Detections.distinct_support`).
    - `merge_iou`: the IoU above which two boxes are one object (`join_detections`).
    - `fuse`: fuse the boxes of one object rather than keep the first look's.

    **Returns:** a `Joined` whose `source` is the index of the look each detection comes
    from (its score is that look's own) and whose `support` is the distinct supporting
    keypoints of each joined detection with `fuse`, else `None` (with one look: its
    support).
    """
    if len(looks) == 0:
        raise ValueError("looks: expected the detections of at least one look")
    boxes, scores, support = (np.asarray(a) for a in looks[0])
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    scores = np.asarray(scores, np.float64).reshape(-1)
    source = np.zeros(boxes.shape[0], int)
    if support.shape[0] != boxes.shape[0]:
        raise ValueError(
            f"looks[0]: expected as many supports as boxes, got {support.shape} for {boxes.shape}"
        )
    for i, (b2, s2, p2) in enumerate(looks[1:], start=1):
        fused = (support, p2) if fuse else (None, None)
        joined = join_detections(boxes, scores, b2, s2, merge_iou, *fused)
        added = int(joined.source.sum())
        boxes, scores, support = joined.boxes, joined.scores, joined.support
        source = np.concatenate([source, np.full(added, i, int)])
    return Joined(boxes, scores, source, support)


def detect_looks(model: AISMModel, image: Any, point: OperatingPoint | None = None) -> Joined:
    """Detections of `model` in `image` at an operating point: `detect` with each look's
    settings (its threshold the look's own), joined in order (`join_looks`, with the
    point's `fuse` and `join_iou`).

    **Arguments:**

    - `model`: a trained `AISMModel`.
    - `image`: the image (as `detect` takes it).
    - `point`: the `OperatingPoint`; default the model's own (`model.operating_point`).

    **Returns:** a `Joined` (boxes in image pixels, scores, the look of each, support).
    """
    if point is None:
        point = model.operating_point
        if point is None:
            raise ValueError(
                "point: the model carries no operating point (trained without one, or read "
                "from a model file of format version 2); give one, or train the model with "
                "a recipe (`xrayjax train --recipe`)"
            )
    found = []
    for look in point.looks:
        d = detect(model, image, look)
        found.append((d.boxes, d.scores, d.distinct_support()))
    return join_looks(found, point.join_iou, point.fuse)


def calibrate_looks(
    model: AISMModel,
    images: Sequence[Any],
    looks: Sequence[DetectConfig] | OperatingPoint,
    false_alarms_per_image: float,
    ignore: Sequence[ArrayLike] | None = None,
    max_overlap: float = 0.1,
    recipe: str | None = None,
) -> OperatingPoint:
    """An operating point whose every look's threshold is calibrated on negative images,
    each look on its own (`threshold_from_negatives` at `false_alarms_per_image`).

    **Arguments:**

    - `model`: the trained `AISMModel`.
    - `images`: negative images (as `detect` takes them).
    - `looks`: the looks' `DetectConfig`s (their thresholds are replaced), or an
      `OperatingPoint` whose join (`fuse`, `merge_iou`) and recipe are kept.
    - `false_alarms_per_image`: the allowed mean false alarms per image of each look.
    - `ignore`, `max_overlap`: boxes of each image that are not false alarms (e.g. the
      target itself), as `threshold_from_negatives` takes them.
    - `recipe`: the recipe name to record (default that of `looks`, when an
      `OperatingPoint`).

    **Returns:** the `OperatingPoint`, with `false_alarms_per_image` recorded.
    """
    if isinstance(looks, OperatingPoint):
        base = looks
    else:
        base = OperatingPoint(tuple(looks))
    calibrated = tuple(
        threshold_from_negatives(model, images, look, false_alarms_per_image, ignore, max_overlap)
        for look in base.looks
    )
    return OperatingPoint(
        looks=calibrated,
        fuse=base.fuse,
        merge_iou=base.merge_iou,
        false_alarms_per_image=float(false_alarms_per_image),
        recipe=base.recipe if recipe is None else recipe,
    )
