"""Confusion matrix of labels (e.g. estimated pose states against true states)."""

from collections.abc import Iterable
from typing import Any

import numpy as np


def confusion_matrix(
    true: Iterable[Any], estimated: Iterable[Any], labels: Iterable[Any]
) -> np.ndarray:
    """Counts of (true, estimated) label pairs.

    **Arguments:**

    - `true`: the N true labels (e.g. the true pose states of N views; any hashable
      values, a list or a 1D array).
    - `estimated`: the N estimated labels, in the same order.
    - `labels`: the L distinct labels, in the order of the matrix's rows and columns (a label
      may occur in neither sequence: its row and column are zero).

    **Returns:** `(L, L)` int64 counts: entry `[i, j]` is the number of items whose true
    label is `labels[i]` and whose estimate is `labels[j]` (rows true, columns estimated);
    the diagonal holds the correct estimates and the total is N.
    """
    labels = list(labels)
    if not labels:
        raise ValueError("labels: expected at least one label")
    index = {}
    for i, label in enumerate(labels):
        if label in index:
            raise ValueError(f"labels: expected distinct labels, {label!r} occurs twice")
        index[label] = i
    true, estimated = list(true), list(estimated)
    if len(true) != len(estimated):
        raise ValueError(
            f"true, estimated: expected the same length, got {len(true)} and {len(estimated)}"
        )
    counts = np.zeros((len(labels), len(labels)), np.int64)
    for name, values in (("true", true), ("estimated", estimated)):
        unknown = sorted({repr(v) for v in values if v not in index})
        if unknown:
            raise ValueError(f"{name}: labels {', '.join(unknown)} are not among labels {labels}")
    for t, e in zip(true, estimated, strict=True):
        counts[index[t], index[e]] += 1
    return counts
