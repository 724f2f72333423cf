"""Intersection over union of axis-aligned boxes."""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Real


def _as_float(x: ArrayLike) -> Array:
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def _intersection_and_areas(a, b, xp):
    """Intersection area of boxes `a` and `b` (`(..., 4)`, broadcast against each other)
    and their own areas, with the array namespace `xp` (`numpy` or `jax.numpy`). Boxes are
    continuous and ordered (`x1 <= x2`, `y1 <= y2`; the callers check it)."""
    w = xp.maximum(xp.minimum(a[..., 2], b[..., 2]) - xp.maximum(a[..., 0], b[..., 0]), 0)
    h = xp.maximum(xp.minimum(a[..., 3], b[..., 3]) - xp.maximum(a[..., 1], b[..., 1]), 0)
    area_a = xp.maximum(a[..., 2] - a[..., 0], 0) * xp.maximum(a[..., 3] - a[..., 1], 0)
    area_b = xp.maximum(b[..., 2] - b[..., 0], 0) * xp.maximum(b[..., 3] - b[..., 1], 0)
    return w * h, area_a, area_b


def _ratio(num, den, xp):
    """`num / den`, 0 where `den` is 0."""
    return xp.where(den > 0, num / xp.where(den > 0, den, 1), 0)


def _check_boxes(boxes: Array, name: str) -> Array:
    """`boxes` `(..., 4)` unchanged, or an `equinox.error_if` error naming `name` if one
    holds NaN or inf or has `x2 < x1` or `y2 < y1` (inside `jit` too)."""
    boxes = eqx.error_if(
        boxes, ~jnp.all(jnp.isfinite(boxes)), f"{name} must be finite (got NaN or inf)"
    )
    inverted = jnp.any((boxes[..., 2] < boxes[..., 0]) | (boxes[..., 3] < boxes[..., 1]))
    return eqx.error_if(
        boxes, inverted, f"{name} must have x1 <= x2 and y1 <= y2 (got an inverted box)"
    )


def _iou(a: Array, b: Array) -> Array:
    inter, area_a, area_b = _intersection_and_areas(a, b, jnp)
    return _ratio(inter, area_a + area_b - inter, jnp)


def iou(box_a: Real[ArrayLike, "4"], box_b: Real[ArrayLike, "4"]) -> Float[Array, ""]:
    """Intersection over union a_o of two boxes `(x1, y1, x2, y2)`.

    The paper's overlap criterion: a detection is true when a_o > theta. Boxes are
    continuous (area `(x2 - x1) * (y2 - y1)`); two empty boxes (`x1 == x2` or `y1 == y2`)
    have IoU 0. A box with NaN or inf, or with `x2 < x1` or `y2 < y1`, is an error naming
    the argument (`equinox.error_if`, inside `jit` too); so is a shape other than `(4,)`.

    **Arguments:**

    - `box_a`, `box_b`: boxes `(x1, y1, x2, y2)` with `x1 <= x2`, `y1 <= y2`.

    **Returns:**

    The scalar IoU in [0, 1].
    """
    a = _as_float(box_a)
    b = _as_float(box_b).astype(a.dtype)
    for name, box in (("box_a", a), ("box_b", b)):
        if box.shape != (4,):
            raise ValueError(
                f"{name}: expected one box (x1, y1, x2, y2) of shape (4,), got {box.shape}"
            )
    return _iou(_check_boxes(a, "box_a"), _check_boxes(b, "box_b"))


def iou_matrix(
    boxes_a: Real[ArrayLike, "n 4"], boxes_b: Real[ArrayLike, "m 4"]
) -> Float[Array, "n m"]:
    """Table of `iou` between every box of `boxes_a` and every box of `boxes_b`.

    Checked as `iou` (finite, `x1 <= x2`, `y1 <= y2`), once per table.

    **Arguments:**

    - `boxes_a`: `(N, 4)` boxes `(x1, y1, x2, y2)`.
    - `boxes_b`: `(M, 4)` boxes.

    **Returns:**

    `(N, M)` array with entry `[i, j] = iou(boxes_a[i], boxes_b[j])`; empty when N or M is 0.
    """
    a = _as_float(boxes_a)
    b = _as_float(boxes_b).astype(a.dtype)
    if a.ndim != 2 or a.shape[-1] != 4:
        raise ValueError(f"boxes_a: expected shape (N, 4), got {a.shape}")
    if b.ndim != 2 or b.shape[-1] != 4:
        raise ValueError(f"boxes_b: expected shape (M, 4), got {b.shape}")
    if a.shape[0] == 0 or b.shape[0] == 0:
        return jnp.zeros((a.shape[0], b.shape[0]), dtype=a.dtype)
    a, b = _check_boxes(a, "boxes_a"), _check_boxes(b, "boxes_b")
    return jax.vmap(lambda x: jax.vmap(lambda y: _iou(x, y))(b))(a)


class BoxOverlaps(NamedTuple):
    """Result of `box_overlaps`: `(N, M)` NumPy tables.

    - `iou`: `[i, j]` the IoU of `boxes_a[i]` and `boxes_b[j]` (as `iou`).
    - `covered_a`: `[i, j]` the share of `boxes_a[i]`'s area that lies inside `boxes_b[j]`
      (0 for an empty `boxes_a[i]`).
    - `covered_b`: `[i, j]` the share of `boxes_b[j]`'s area that lies inside `boxes_a[i]`.
    """

    iou: np.ndarray
    covered_a: np.ndarray
    covered_b: np.ndarray


def _host_boxes(boxes: ArrayLike, name: str, letter: str) -> np.ndarray:
    b = np.asarray(boxes)
    if not np.issubdtype(b.dtype, np.floating):
        b = b.astype(np.float64)
    if b.ndim != 2 or b.shape[-1] != 4:
        raise ValueError(f"{name}: expected shape ({letter}, 4), got {b.shape}")
    check_host_boxes(b, name)
    return b


def check_host_boxes(boxes: np.ndarray, name: str) -> None:
    """Raise a `ValueError` naming `name` and the first bad row if the `(N, 4)` NumPy boxes
    hold NaN or inf or have `x2 < x1` or `y2 < y1`."""
    bad = ~np.all(np.isfinite(boxes), axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{name}: expected finite boxes, row {i} is {boxes[i].tolist()}")
    bad = (boxes[:, 2] < boxes[:, 0]) | (boxes[:, 3] < boxes[:, 1])
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(
            f"{name}: expected boxes (x1, y1, x2, y2) with x1 <= x2 and y1 <= y2, "
            f"row {i} is {boxes[i].tolist()}"
        )


def box_overlaps(boxes_a: Real[ArrayLike, "n 4"], boxes_b: Real[ArrayLike, "m 4"]) -> BoxOverlaps:
    """The overlaps of every box of `boxes_a` with every box of `boxes_b`, computed on the
    host: the IoU table of `iou_matrix` in NumPy, in the boxes' own floating precision
    (float64 for integer boxes; JAX's precision setting plays no part), with the
    share of each box's area inside the other. For host code that compares overlaps with
    thresholds (merging detections, leaving out detections on given regions). Boxes with
    NaN or inf, or with `x2 < x1` or `y2 < y1`, are a `ValueError` naming the argument and
    the row.

    **Arguments:**

    - `boxes_a`: `(N, 4)` boxes `(x1, y1, x2, y2)`.
    - `boxes_b`: `(M, 4)` boxes.

    **Returns:**

    A `BoxOverlaps` of `(N, M)` tables; empty when N or M is 0.
    """
    a = _host_boxes(boxes_a, "boxes_a", "N")
    b = _host_boxes(boxes_b, "boxes_b", "M")
    dtype = np.result_type(a.dtype, b.dtype)
    a, b = a.astype(dtype, copy=False), b.astype(dtype, copy=False)
    inter, area_a, area_b = _intersection_and_areas(a[:, None, :], b[None, :, :], np)
    return BoxOverlaps(
        _ratio(inter, area_a + area_b - inter, np),
        _ratio(inter, area_a, np),
        _ratio(inter, area_b, np),
    )
