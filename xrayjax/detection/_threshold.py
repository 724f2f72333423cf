"""Score threshold of a model from its false alarms on negative images."""

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
from jaxtyping import ArrayLike

from xrayjax.evaluation import box_overlaps

from ._detect import DetectConfig, detect
from ._model import AISMModel


def false_alarm_threshold(
    negative_scores: Sequence[ArrayLike], false_alarms_per_image: float
) -> float:
    """The smallest score threshold at which images without the object give at most
    `false_alarms_per_image` false alarms per image on average.

    With the `n` images' scores pooled and sorted `s_1 >= s_2 >= ...`, at most
    `a = floor(rate * n)` detections may stay (a detection stays when its score is >= the
    threshold): the threshold is the next float above `s_{a+1}` (0 when there are no more
    than `a` scores). The mean false alarms on these images at this threshold is <= the
    rate; at any lower threshold it is above (a false-alarm-rate calibration per model,
    in place of one absolute score threshold for every object).

    **Arguments:**

    - `negative_scores`: for each negative image, the scores of its detections
      (`detect` with threshold 0); an image may have none.
    - `false_alarms_per_image`: the allowed mean number of false alarms per image, >= 0.

    **Returns:**

    The threshold (a float >= 0).
    """
    rate = float(false_alarms_per_image)
    if not np.isfinite(rate) or rate < 0:
        raise ValueError(f"false_alarms_per_image: expected a finite value >= 0, got {rate}")
    if len(negative_scores) == 0:
        raise ValueError("negative_scores: expected the scores of at least one image")
    arrays = []
    for i, s in enumerate(negative_scores):
        a = np.asarray(s, np.float64)
        if a.ndim != 1:
            raise ValueError(f"negative_scores[{i}]: expected a 1-D array, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"negative_scores[{i}]: contains non-finite scores")
        arrays.append(a)
    pooled = np.sort(np.concatenate(arrays))[::-1]
    allowed = int(np.floor(rate * len(arrays) + 1e-9))
    if pooled.size <= allowed:
        return 0.0
    return float(np.nextafter(max(pooled[allowed], 0.0), np.inf))


def _outside(boxes: np.ndarray, ignore: np.ndarray, max_overlap: float) -> np.ndarray:
    """Detections whose IoU with every `ignore` box is at most `max_overlap`."""
    if ignore.shape[0] == 0 or boxes.shape[0] == 0:
        return np.ones(boxes.shape[0], bool)
    return box_overlaps(boxes, ignore).iou.max(axis=1) <= max_overlap


def threshold_from_negatives(
    model: AISMModel,
    images: Sequence[Any],
    config: DetectConfig | None = None,
    false_alarms_per_image: float = 0.5,
    ignore: Sequence[ArrayLike] | None = None,
    max_overlap: float = 0.1,
) -> DetectConfig:
    """`config` with the threshold set from the model's false alarms on negative images.

    `detect` runs on every image with threshold 0; detections overlapping an `ignore` box
    of their image (IoU > `max_overlap`: an object that is not a false alarm, such as the
    target itself or a don't-care object) are not counted; the threshold is
    `false_alarm_threshold` of the rest.

    **Arguments:**

    - `model`: the trained `AISMModel`.
    - `images`: negative images (as `detect` takes them).
    - `config`: the detection settings (all but the threshold are kept); default
      `DetectConfig()`.
    - `false_alarms_per_image`: the allowed mean false alarms per image.
    - `ignore`: optional, for each image, `(n, 4)` boxes `(x1, y1, x2, y2)` (image pixels).
    - `max_overlap`: IoU above which a detection counts as on an ignored box.

    **Returns:**

    The `DetectConfig` with the calibrated `threshold`.
    """
    if len(images) == 0:
        raise ValueError("images: expected at least one negative image")
    if ignore is not None and len(ignore) != len(images):
        raise ValueError(
            f"ignore: expected one box array per image ({len(images)}), got {len(ignore)}"
        )
    config = DetectConfig() if config is None else config
    zero = dataclasses.replace(config, threshold=0.0)
    scores = []
    for i, image in enumerate(images):
        d = detect(model, image, zero)
        boxes = np.asarray(d.boxes, np.float64).reshape(-1, 4)
        keep = np.ones(boxes.shape[0], bool)
        if ignore is not None:
            ign = np.asarray(ignore[i], np.float64)
            if ign.size and (ign.ndim != 2 or ign.shape[1] != 4):
                raise ValueError(f"ignore[{i}]: expected shape (n, 4), got {ign.shape}")
            keep = _outside(boxes, ign.reshape(-1, 4), max_overlap)
        scores.append(np.asarray(d.scores, np.float64)[keep])
    threshold = false_alarm_threshold(scores, false_alarms_per_image)
    return dataclasses.replace(config, threshold=threshold)
