"""Hough voting of the AISM: votes from matches (vmap) and mean-shift mode search."""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._model import AISMModel, turned_extent, wrap_angle


class Votes(NamedTuple):
    """Votes in the space (x, y, log s) of object centre and relative scale, with the
    object's in-plane rotation (rotation-aware voting; 0 otherwise).

    - `points`: `(V, 3)` vote `(x, y, log s)`: the object centre voted for and the log of
      the object's scale relative to the training object.
    - `boxes`: `(V, 4)` the box `(x1, y1, x2, y2)` each vote implies.
    - `weights`: `(V,)` vote weights (0 for padding).
    - `features`: `(V,)` index of the test keypoint that cast the vote.
    - `angles`: `(V,)` the voted rotation phi of the object relative to its training
      frame (radians in [-pi, pi), pixel axes x right and y down).
    """

    points: Float[Array, "v 3"]
    boxes: Float[Array, "v 4"]
    weights: Float[Array, " v"]
    features: Int[Array, " v"]
    angles: Float[Array, " v"]


def _rotation_box(model: AISMModel, position, scale, rel_scale, theta, entry):
    """Centres, boxes and rotations of the rotation-aware votes of one match."""
    c, s_ = jnp.cos(theta), jnp.sin(theta)
    u = model.occurrence_offsets[entry]
    centre = position[None, :] + scale * jnp.stack(
        [c * u[:, 0] - s_ * u[:, 1], s_ * u[:, 0] + c * u[:, 1]], axis=1
    )
    phi = wrap_angle(theta - model.occurrence_angles[entry])
    poly = model.outlines[model.occurrence_outlines[entry]]  # (O, P, 2)
    ext = turned_extent(poly, phi, jnp)
    boxes = jnp.concatenate([centre, centre], axis=1) + rel_scale[:, None] * ext
    return centre, boxes, phi


def _match_votes(model: AISMModel, position, scale, entry, weight, theta):
    """All votes of one match (keypoint at `position` with `scale`, codebook `entry`;
    orientation `theta`, or `None` for votes that ignore it)."""
    count = model.occurrence_counts[entry]
    rel_scale = scale / model.occurrence_scales[entry]
    if theta is None:
        boxes = (
            position[None, :].repeat(2, axis=0).reshape(1, 4)
            + model.occurrence_boxes[entry] * scale
        )
        centre = 0.5 * (boxes[:, :2] + boxes[:, 2:])
        phi = jnp.zeros_like(rel_scale)
    else:
        centre, boxes, phi = _rotation_box(model, position, scale, rel_scale, theta, entry)
    points = jnp.concatenate([centre, jnp.log(rel_scale)[:, None]], axis=1)
    valid = jnp.arange(model.occurrence_boxes.shape[1]) < count
    per_occurrence = (
        weight * model.entry_weights[entry] / jnp.maximum(count, 1).astype(weight.dtype)
    )
    weights = jnp.where(valid, per_occurrence, jnp.zeros_like(per_occurrence))
    return points, boxes, weights, phi


@jax.jit
def cast_votes(
    model: AISMModel,
    positions: Float[Array, "m 2"],
    scales: Float[Array, " m"],
    entries: Int[Array, " m"],
    weights: Float[Array, " m"],
    orientations: Float[Array, " m"] | None = None,
) -> tuple[Float[Array, "m o 3"], Float[Array, "m o 4"], Float[Array, "m o"], Float[Array, "m o"]]:
    """Votes of every match, computed with `jax.vmap` over the matches.

    Match `m` (a test keypoint at `p = positions[m]` with scale `s = scales[m]`, matched to
    codebook entry `entries[m]` with weight `weights[m]` = 1 / number of entries it
    matched) casts one vote per occurrence `o` of the entry, of relative scale `s / s_o`
    and weight `weights[m] * w_entry / |occurrences|`:

    - `orientations=None` (scale-only voting): box `p + box_o * s`, centre its middle,
      rotation 0;
    - with the keypoints' `orientations` theta (radians, OpenCV's `KeyPoint.angle`; it
      turns with the image content in pixel axes x right, y down): centre
      `p + s R(theta) u_o`, object rotation `phi = theta - delta_o`, and box the
      axis-aligned box of the occurrence's training outline rotated by `phi`, scaled by
      `s / s_o` and placed at the centre.

    **Returns:**

    `(points (M, O, 3), boxes (M, O, 4), weights (M, O), angles (M, O))`; padded
    occurrences weigh 0.
    """
    if orientations is None:
        return jax.vmap(lambda p, s, e, w: _match_votes(model, p, s, e, w, None))(
            positions, scales, entries, weights
        )
    return jax.vmap(lambda p, s, e, w, t: _match_votes(model, p, s, e, w, t))(
        positions, scales, entries, weights, orientations
    )


class Modes(NamedTuple):
    """Result of `mean_shift`: `points (S, D)` converged modes (D = 3, or 4 with the
    rotation), `scores (S,)` vote weight in each mode's kernel, `boxes (S, 4)` weighted
    mean box of those votes, `support (S, V)`."""

    points: Float[Array, "s d"]
    scores: Float[Array, " s"]
    boxes: Float[Array, "s 4"]
    support: Array


def _in_kernel(points, mode, radius, scale_radius, angle_radius):
    h = radius * jnp.exp(mode[2])
    d = ((points[:, 0] - mode[0]) / h) ** 2 + ((points[:, 1] - mode[1]) / h) ** 2
    d = d + ((points[:, 2] - mode[2]) / scale_radius) ** 2
    if points.shape[1] == 4:
        d = d + (wrap_angle(points[:, 3] - mode[3]) / angle_radius) ** 2
    return d <= 1.0


@functools.partial(jax.jit, static_argnames=("iterations",))
def mean_shift(
    points: Float[Array, "v d"],
    boxes: Float[Array, "v 4"],
    weights: Float[Array, " v"],
    seeds: Float[Array, "s d"],
    radius: Float[Array, ""],
    scale_radius: Float[Array, ""],
    iterations: int = 10,
    angle_radius: Float[Array, ""] | None = None,
) -> Modes:
    """Mean-shift in (x, y, log s), or (x, y, log s, phi) with phi circular, with a
    scale-adaptive ball kernel, from every seed.

    The kernel around a mode `(x, y, l)` is the ellipsoid `((x_v - x) / (r e^l))^2 +
    ((y_v - y) / (r e^l))^2 + ((l_v - l) / r_s)^2 <= 1`: its spatial radius grows with the
    object's scale e^l (the balloon estimator of the ISM). With a fourth coordinate phi
    (points and seeds `(., 4)`) the term `(wrap(phi_v - phi) / r_phi)^2` is added, wrap
    to [-pi, pi). Each step moves the mode to the weighted mean of the votes inside (phi:
    their circular mean); a mode with no vote inside stays.

    **Arguments:**

    - `points`, `boxes`, `weights`: the votes (`Votes` fields; phi as a fourth column of
      `points` for the 4-D search).
    - `seeds`: `(S, D)` starting points.
    - `radius`: spatial radius at relative scale 1 (pixels); `scale_radius`: in log s.
    - `iterations`: mean-shift steps (static).
    - `angle_radius`: kernel radius in phi (radians); needed when D = 4.

    **Returns:**

    `Modes` (points, scores, boxes, support).
    """
    d = points.shape[1]
    if d not in (3, 4) or seeds.shape[1] != d:
        raise ValueError(
            f"points, seeds: expected 3 or 4 columns each, got {points.shape}, {seeds.shape}"
        )
    if d == 4 and angle_radius is None:
        raise ValueError("angle_radius: needed for 4-D points (x, y, log s, phi)")

    def one(seed):
        def step(_, mode):
            inside = _in_kernel(points, mode, radius, scale_radius, angle_radius)
            w = jnp.where(inside, weights, jnp.zeros_like(weights))
            total = jnp.sum(w)
            safe = jnp.where(total > 0, total, 1.0)
            new = jnp.sum(w[:, None] * points[:, :3], axis=0) / safe
            if d == 4:
                dphi = wrap_angle(points[:, 3] - mode[3])
                shift = jnp.arctan2(jnp.sum(w * jnp.sin(dphi)), jnp.sum(w * jnp.cos(dphi)))
                new = jnp.concatenate([new, wrap_angle(mode[3:] + shift)])
            return jnp.where(total > 0, new, mode)

        mode = jax.lax.fori_loop(0, iterations, step, seed)
        inside = _in_kernel(points, mode, radius, scale_radius, angle_radius) & (weights > 0)
        w = jnp.where(inside, weights, jnp.zeros_like(weights))
        total = jnp.sum(w)
        box = jnp.sum(w[:, None] * boxes, axis=0) / jnp.where(total > 0, total, 1.0)
        return mode, total, box, inside

    modes, scores, out_boxes, support = jax.vmap(one)(seeds)
    return Modes(modes, scores, out_boxes, support)


def strongest_bins(
    points: np.ndarray,
    weights: np.ndarray,
    radius: float,
    scale_radius: float,
    n: int,
    angle_radius: float | None = None,
) -> np.ndarray:
    """Seeds for `mean_shift`: the weighted means of the `n` heaviest bins of a histogram
    of the votes, with bins of side `radius * s` in x, y (s the bin's scale),
    `scale_radius` in log s and, for 4-D points (x, y, log s, phi), `angle_radius` in phi
    (the seed's phi the bin's circular mean).

    **Returns:**

    `(min(n, bins), D)` seeds, heaviest first.
    """
    d = points.shape[1]
    if d == 4 and angle_radius is None:
        raise ValueError("angle_radius: needed for 4-D points (x, y, log s, phi)")
    keep = weights > 0
    p, w = points[keep], weights[keep]
    if p.shape[0] == 0:
        return np.zeros((0, d))
    lb = np.floor(p[:, 2] / scale_radius).astype(np.int64)
    cell = radius * np.exp((lb + 0.5) * scale_radius)
    xb = np.floor(p[:, 0] / cell).astype(np.int64)
    yb = np.floor(p[:, 1] / cell).astype(np.int64)
    cols = [lb, xb, yb]
    if d == 4:
        n_phi = max(1, int(np.floor(2 * np.pi / angle_radius)))
        cols.append(np.floor((p[:, 3] + np.pi) / (2 * np.pi) * n_phi).astype(np.int64) % n_phi)
    keys = np.stack(cols, axis=1)
    uniq, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    mass = np.bincount(inverse, weights=w, minlength=uniq.shape[0])
    top = np.argsort(-mass, kind="stable")[:n]
    seeds = np.zeros((top.shape[0], d))
    for k in range(3):
        sums = np.bincount(inverse, weights=w * p[:, k], minlength=uniq.shape[0])
        seeds[:, k] = sums[top] / mass[top]
    if d == 4:
        sin = np.bincount(inverse, weights=w * np.sin(p[:, 3]), minlength=uniq.shape[0])
        cos = np.bincount(inverse, weights=w * np.cos(p[:, 3]), minlength=uniq.shape[0])
        seeds[:, 3] = np.arctan2(sin[top], cos[top])
    return seeds


def dominant_box(
    boxes: Float[np.ndarray, "v 4"],
    weights: Float[np.ndarray, " v"],
    aspect_bandwidth: float,
    iterations: int = 8,
) -> Float[np.ndarray, " 4"]:
    """The box of a mode from the boxes its votes imply: the weighted mean of the votes
    whose aspect agrees with the dominant one.

    A mode's votes come from training views of several in-plane rotations (SIFT
    descriptors are rotation invariant, so one word holds occurrences of every rotated
    copy): near the object's centre their boxes mix upright and lying shapes, and their
    plain mean is too square. The dominant log aspect `a* = log(w / h)` is the heaviest
    mode of the weighted votes' log aspects under a flat kernel of half-width
    `aspect_bandwidth` (1-D mean-shift started from the aspect of every vote, at most 64
    of them spread over the range); the box is the weighted mean of the votes with
    `|a - a*| <= aspect_bandwidth`.

    **Arguments:**

    - `boxes`: `(V, 4)` boxes `(x1, y1, x2, y2)` of the mode's votes (V >= 1).
    - `weights`: `(V,)` their weights (> 0 for at least one).
    - `aspect_bandwidth`: kernel half-width in log aspect (> 0).
    - `iterations`: mean-shift steps.

    **Returns:**

    The `(4,)` box.
    """
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    w = np.asarray(weights, np.float64).reshape(-1)
    if b.shape[0] != w.shape[0] or b.shape[0] == 0:
        raise ValueError(
            f"boxes, weights: expected (V, 4) and (V,) with V >= 1, got {b.shape}, {w.shape}"
        )
    if not np.any(w > 0):
        raise ValueError("weights: expected at least one positive weight")
    if not aspect_bandwidth > 0:
        raise ValueError(f"aspect_bandwidth: expected > 0, got {aspect_bandwidth}")
    ok = w > 0
    b, w = b[ok], w[ok]
    width = np.maximum(b[:, 2] - b[:, 0], 1e-9)
    height = np.maximum(b[:, 3] - b[:, 1], 1e-9)
    a = np.log(width / height)
    order = np.argsort(a, kind="stable")
    starts = a[order[np.unique(np.linspace(0, a.size - 1, min(a.size, 64)).round().astype(int))]]
    for _ in range(iterations):
        inside = np.abs(a[None, :] - starts[:, None]) <= aspect_bandwidth
        mass = inside @ w
        starts = np.where(mass > 0, (inside @ (w * a)) / np.where(mass > 0, mass, 1.0), starts)
    inside = np.abs(a[None, :] - starts[:, None]) <= aspect_bandwidth
    best = int(np.argmax(inside @ w))
    sel = inside[best]
    return (w[sel, None] * b[sel]).sum(axis=0) / w[sel].sum()


def keypoint_box(
    box: np.ndarray,
    positions: np.ndarray,
    scales: np.ndarray,
    weight: float,
    min_keypoints: int = 3,
) -> Float[np.ndarray, " 4"]:
    """A mode's box moved towards the extent of its own supporting keypoints.

    The votes of a mode come from training views of many 3-D poses, so the mean of the
    boxes they imply is too square for thin or elongated views; the test keypoints that
    cast those votes lie on the object itself. Of the keypoints inside `box`, the extent
    `e = (min(x - s), min(y - s), max(x + s), max(y + s))` (each keypoint grown by its
    scale `s`) is taken, and the result is `(1 - weight) * box + weight * e`. With fewer
    than `min_keypoints` keypoints inside, or `weight = 0`, `box` is returned unchanged.

    **Arguments:**

    - `box`: `(4,)` box `(x1, y1, x2, y2)`.
    - `positions`: `(N, 2)` the supporting keypoints' positions (same pixels as `box`).
    - `scales`: `(N,)` their scales (`Features.scales`).
    - `weight`: in [0, 1].
    - `min_keypoints`: fewest keypoints inside `box` for the extent to be used (>= 1).

    **Returns:**

    The `(4,)` box.
    """
    b = np.asarray(box, np.float64).reshape(-1)
    p = np.asarray(positions, np.float64)
    s = np.asarray(scales, np.float64).reshape(-1)
    if b.shape != (4,):
        raise ValueError(f"box: expected shape (4,), got {np.shape(box)}")
    if p.ndim != 2 or p.shape[1] != 2 or s.shape[0] != p.shape[0]:
        raise ValueError(
            f"positions, scales: expected (N, 2) and (N,), got {p.shape}, {np.shape(scales)}"
        )
    if not 0.0 <= weight <= 1.0:
        raise ValueError(f"weight: expected a value in [0, 1], got {weight}")
    if min_keypoints < 1:
        raise ValueError(f"min_keypoints: expected >= 1, got {min_keypoints}")
    inside = (p[:, 0] >= b[0]) & (p[:, 0] <= b[2]) & (p[:, 1] >= b[1]) & (p[:, 1] <= b[3])
    if weight == 0.0 or int(inside.sum()) < min_keypoints:
        return b
    q, r = p[inside], s[inside]
    extent = np.array(
        [(q[:, 0] - r).min(), (q[:, 1] - r).min(), (q[:, 0] + r).max(), (q[:, 1] + r).max()]
    )
    return (1.0 - weight) * b + weight * extent
