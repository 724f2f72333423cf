"""Axis-aligned boxes `(x1, y1, x2, y2)` in pixels."""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float


def bounding_box(
    points: Float[ArrayLike, "n 2"], mask: Bool[ArrayLike, " n"] | None = None
) -> Float[Array, "4"]:
    """The smallest box `(x1, y1, x2, y2)` containing the points (those with `mask` True).
    With no point selected the box is `(inf, inf, -inf, -inf)` (empty, area 0).
    """
    points = jnp.asarray(points)
    if mask is None:
        mask = jnp.ones(points.shape[:1], dtype=bool)
    mask = jnp.asarray(mask)[:, None]
    lo = jnp.min(jnp.where(mask, points, jnp.inf), axis=0)
    hi = jnp.max(jnp.where(mask, points, -jnp.inf), axis=0)
    return jnp.concatenate([lo, hi])


def box_center(box: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch 2"]:
    """Centre `((x1 + x2) / 2, (y1 + y2) / 2)`."""
    box = jnp.asarray(box)
    return (box[..., :2] + box[..., 2:]) / 2


def box_area(box: Float[ArrayLike, "*batch 4"]) -> Float[Array, "*batch"]:
    """Area `(x2 - x1) (y2 - y1)`, 0 for empty or inverted boxes."""
    box = jnp.asarray(box)
    size = jnp.clip(box[..., 2:] - box[..., :2], 0)
    return size[..., 0] * size[..., 1]
