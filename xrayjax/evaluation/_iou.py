"""Intersection over union of axis-aligned boxes."""

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Real


def _as_float(x: ArrayLike) -> Array:
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def iou(box_a: Real[ArrayLike, "4"], box_b: Real[ArrayLike, "4"]) -> Float[Array, ""]:
    """Intersection over union a_o of two boxes `(x1, y1, x2, y2)`.

    The paper's overlap criterion: a detection is true when a_o > theta. Boxes are
    continuous (area `(x2 - x1) * (y2 - y1)`); two empty boxes have IoU 0.

    **Arguments:**

    - `box_a`, `box_b`: boxes `(x1, y1, x2, y2)` with `x1 <= x2`, `y1 <= y2`.

    **Returns:**

    The scalar IoU in [0, 1].
    """
    a = _as_float(box_a)
    b = _as_float(box_b).astype(a.dtype)
    w = jnp.maximum(jnp.minimum(a[2], b[2]) - jnp.maximum(a[0], b[0]), 0)
    h = jnp.maximum(jnp.minimum(a[3], b[3]) - jnp.maximum(a[1], b[1]), 0)
    inter = w * h
    area_a = jnp.maximum(a[2] - a[0], 0) * jnp.maximum(a[3] - a[1], 0)
    area_b = jnp.maximum(b[2] - b[0], 0) * jnp.maximum(b[3] - b[1], 0)
    union = area_a + area_b - inter
    return jnp.where(union > 0, inter / jnp.where(union > 0, union, 1), jnp.zeros_like(inter))


def iou_matrix(
    boxes_a: Real[ArrayLike, "n 4"], boxes_b: Real[ArrayLike, "m 4"]
) -> Float[Array, "n m"]:
    """Table of `iou` between every box of `boxes_a` and every box of `boxes_b`.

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
    return jax.vmap(lambda x: jax.vmap(lambda y: iou(x, y))(b))(a)
