"""GDXray `ground_truth.txt`: reading every layout, writing the 5-column one."""

import math
import os
import pathlib
import re
from collections.abc import Mapping

import numpy as np
from jaxtyping import Float
from numpy.typing import ArrayLike

from ._atomic import write_text

_SEPARATORS = re.compile(r"[,;\s]+")
_COMMENT_PREFIXES = ("#", "%")


def _positive_image_number(value: float, where: str) -> int:
    if not math.isfinite(value) or value != math.floor(value) or value < 1:
        raise ValueError(f"{where}: image number k must be a positive integer, got {value!r}")
    return int(value)


def read_ground_truth(
    path: str | os.PathLike,
    *,
    clip_to: tuple[int, int] | None = None,
) -> dict[int, Float[np.ndarray, "n 4"]]:
    """Reads a GDXray `ground_truth.txt` into boxes per image.

    Two layouts are understood (one per file):

    - 5 columns `k x1 x2 y1 y2`: image number, then the column range and the row range
      of the box, 1-based inclusive pixel indices as MATLAB writes them. The ends of each
      range are ordered (some GDXray series swap `y1` and `y2`).
    - 9 columns `k x1 y1 x2 y2 x3 y3 x4 y4`: the four corners (x = column, y = row,
      1-based) of a rotated rectangle; the box is their axis-aligned hull. Corners may lie
      outside the image and are kept as they are unless `clip_to` is given.

    Every coordinate is converted to 0-based pixels by subtracting 1, so
    `write_ground_truth` followed by `read_ground_truth` gives the boxes back. Blank lines
    and lines starting with `#` or `%` are skipped; numbers may use scientific notation and
    be separated by spaces, tabs, commas or semicolons.

    **Arguments:**

    - `path`: the text file.
    - `clip_to`: optional image size `(H, W)`; boxes are then clipped to
      `0 <= x <= W - 1`, `0 <= y <= H - 1`.

    **Returns:**

    A dict from image number `k` to a float64 array `(n, 4)` of boxes `(x1, y1, x2, y2)`
    (0-based pixels, `x1 <= x2`, `y1 <= y2`), rows in file order, keys sorted. Images
    without a row have no key: use `boxes.get(k, np.zeros((0, 4)))`.

    **Raises:**

    `FileNotFoundError` when the file is missing; `ValueError` naming the file and line for
    a row that is not 5 or 9 numbers, mixes layouts, holds a non-finite value or a k that
    is not a positive integer.
    """
    path = pathlib.Path(path)
    if clip_to is not None:
        if len(clip_to) != 2 or any(int(s) != s or s < 1 for s in clip_to):
            raise ValueError(
                f"clip_to must be an image size (H, W) of positive integers, got {clip_to!r}"
            )
    if not path.is_file():
        raise FileNotFoundError(f"ground-truth file not found: {path}")
    text = path.read_text(encoding="utf-8", errors="replace")
    per_image: dict[int, list[list[float]]] = {}
    n_columns = None
    for line_number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith(_COMMENT_PREFIXES):
            continue
        where = f"{path}, line {line_number}"
        tokens = [t for t in _SEPARATORS.split(stripped) if t]
        try:
            values = [float(t) for t in tokens]
        except ValueError:
            raise ValueError(f"{where}: expected numbers, got {stripped!r}") from None
        if len(values) not in (5, 9):
            raise ValueError(
                f"{where}: expected 5 columns (k x1 x2 y1 y2) or 9 columns "
                f"(k x1 y1 x2 y2 x3 y3 x4 y4), got {len(values)}: {stripped!r}"
            )
        if n_columns is None:
            n_columns = len(values)
        elif len(values) != n_columns:
            raise ValueError(
                f"{where}: has {len(values)} columns but earlier rows have {n_columns} "
                "(one layout per file)"
            )
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"{where}: non-finite value in {stripped!r}")
        k = _positive_image_number(values[0], where)
        if len(values) == 5:
            _, xa, xb, ya, yb = values
            xs, ys = (xa, xb), (ya, yb)
        else:
            xs, ys = values[1::2], values[2::2]
        box = [min(xs) - 1.0, min(ys) - 1.0, max(xs) - 1.0, max(ys) - 1.0]
        per_image.setdefault(k, []).append(box)
    boxes = {
        k: np.asarray(per_image[k], dtype=np.float64).reshape(-1, 4) for k in sorted(per_image)
    }
    if clip_to is not None:
        height, width = clip_to
        upper = np.array([width - 1, height - 1, width - 1, height - 1], dtype=np.float64)
        boxes = {k: np.clip(b, 0.0, upper) for k, b in boxes.items()}
    return boxes


def write_ground_truth(
    path: str | os.PathLike,
    boxes_per_image: Mapping[int | np.integer, ArrayLike],
) -> None:
    """Writes boxes in GDXray's 5-column layout `k x1 x2 y1 y2` (1-based pixels).

    The inverse of `read_ground_truth`: each 0-based coordinate is written plus 1 with the
    shortest decimal that reads back to the same float64, so a round trip is exact whenever
    `x + 1` is exact in float64 (every pixel coordinate that is a multiple of `2**-20` below
    `2**32` in magnitude; otherwise it is within one unit in the last place). Rows are
    sorted by `k`, in array order within an image; an image with no boxes writes no row.

    **Arguments:**

    - `path`: the text file to write (replaced atomically: `atomic_write`).
    - `boxes_per_image`: mapping from positive image number `k` to an array `(n, 4)` of boxes
      `(x1, y1, x2, y2)`, 0-based pixels, finite, `x1 <= x2`, `y1 <= y2`.

    **Returns:**

    Nothing.
    """
    rows = []
    for k in sorted(boxes_per_image):
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"boxes_per_image: keys must be positive image numbers, got {k!r}")
        boxes = np.asarray(boxes_per_image[k], dtype=np.float64)
        if boxes.ndim != 2 or boxes.shape[1] != 4:
            raise ValueError(
                f"boxes_per_image[{k}]: expected an array of shape (n, 4), got {boxes.shape}"
            )
        if not np.all(np.isfinite(boxes)):
            raise ValueError(f"boxes_per_image[{k}]: boxes must be finite")
        if np.any(boxes[:, 0] > boxes[:, 2]) or np.any(boxes[:, 1] > boxes[:, 3]):
            raise ValueError(f"boxes_per_image[{k}]: boxes must have x1 <= x2 and y1 <= y2")
        for x1, y1, x2, y2 in boxes + 1.0:
            values = (x1, x2, y1, y2)
            rows.append(f"{int(k)} " + " ".join(repr(float(v)) for v in values))
    text = "\n".join(rows) + ("\n" if rows else "")
    write_text(path, text)
