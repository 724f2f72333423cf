"""AISM training: codebook, occurrences, negative down-weighting; save and load."""

import contextlib
import dataclasses
import json
import os
import pathlib
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._config import OperatingPoint, TrainConfig
from ._features import Features
from ._image import shrink_to, to_gray8
from ._kmeans import kmeans, nearest_centres
from ._segment import flat_background, object_transmission, segment_object

FORMAT_NAME = "xrayjax-aism"
FORMAT_VERSION = 3
# Versions `load` reads: 2 has the same arrays as 3 and no operating point.
READ_VERSIONS = (2, 3)
# Most vertices of a stored object outline (convex hull, simplified when longer).
MAX_OUTLINE = 48


class AISMModel(eqx.Module):
    """A trained Adapted Implicit Shape Model.

    - `codebook`: `(K, 128)` visual words (k-means centres of training descriptors).
    - `entry_weights`: `(K,)` weight of each word's votes in (0, 1] (1 without negatives).
    - `occurrence_boxes`: `(K, O, 4)` for each word's occurrences (padded to O), the
      object's box `(x1, y1, x2, y2)` relative to the training keypoint, divided by its
      scale: a keypoint at `p` with scale `s` votes for the box `p + box * s`.
    - `occurrence_scales`: `(K, O)` the training keypoint's scale (model pixels).
    - `occurrence_offsets`: `(K, O, 2)` for rotation-aware voting, the offset `u` from the
      training keypoint to the object's reference centre (the box centre of the unrotated
      view) in the keypoint's own frame: `R(-theta) (c - p) / s`, with `theta` the
      keypoint orientation and `R` the rotation in pixel axes (x right, y down).
    - `occurrence_angles`: `(K, O)` the keypoint orientation relative to the training
      object's frame, `delta = theta - alpha` (radians; `alpha` the view's rotation).
    - `occurrence_outlines`: `(K, O)` index into `outlines` of the occurrence's object.
    - `outlines`: `(B, P, 2)` outline polygon (convex hull, padded by repeating a vertex)
      of each training object (each crop and mirror image), unrotated, relative to its
      reference centre, in model pixels.
    - `occurrence_counts`: `(K,)` valid occurrences of each word (the first ones).
    - `object_size`: median longer box side of the training objects (model pixels).
    - `config`: the `TrainConfig` used (static).
    - `operating_point`: how the model is run (`OperatingPoint`: its looks, their join and
      calibrated thresholds; static), `None` for a model without one (`train_aism`'s; see
      `with_operating_point`).
    """

    codebook: Float[Array, "k 128"]
    entry_weights: Float[Array, " k"]
    occurrence_boxes: Float[Array, "k o 4"]
    occurrence_scales: Float[Array, "k o"]
    occurrence_offsets: Float[Array, "k o 2"]
    occurrence_angles: Float[Array, "k o"]
    occurrence_outlines: Int[Array, "k o"]
    outlines: Float[Array, "b p 2"]
    occurrence_counts: Int[Array, " k"]
    object_size: float = eqx.field(static=True)
    n_views: int = eqx.field(static=True)
    config: TrainConfig = eqx.field(static=True)
    operating_point: OperatingPoint | None = eqx.field(static=True, default=None)

    def sift(self, image: Any, mask: Any = None) -> Features:
        """SIFT features of `image` with this model's settings (small keypoints dropped)."""
        f = self.config.sift(image, mask)
        return f.select(f.scales >= self.config.min_keypoint_scale)


def _box_of(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.min(), ys.min(), xs.max() + 1.0, ys.max() + 1.0])


def _views(
    gray: np.ndarray, mask: np.ndarray, rotations: Sequence[float], flip: bool
) -> list[tuple[np.ndarray, np.ndarray, int, np.ndarray, float]]:
    """Rotated (and mirrored) copies of a crop and its mask on a canvas that holds them.

    Each view is `(gray, mask, base, affine, alpha)`: `base` 0 for the crop, 1 for its mirror
    image; `affine` the `(2, 3)` map from the base's pixels to the view's; `alpha` the
    in-plane rotation of the content (radians, in pixel axes x right and y down: a
    direction `(cos a, sin a)` of the base becomes `(cos(a + alpha), sin(a + alpha))`).
    """
    out = []
    bases = [(gray, mask)] + ([(gray[:, ::-1].copy(), mask[:, ::-1].copy())] if flip else [])
    for base, (g, m) in enumerate(bases):
        h, w = g.shape
        for angle in rotations:
            if angle % 360 == 0:
                out.append((g, m, base, np.array([[1.0, 0, 0], [0, 1, 0]]), 0.0))
                continue
            rot = cv2.getRotationMatrix2D((w / 2, h / 2), float(angle), 1.0)
            cos, sin = abs(rot[0, 0]), abs(rot[0, 1])
            nw, nh = int(np.ceil(h * sin + w * cos)), int(np.ceil(h * cos + w * sin))
            rot[0, 2] += nw / 2 - w / 2
            rot[1, 2] += nh / 2 - h / 2
            gr = cv2.warpAffine(
                g, rot, (nw, nh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            )
            mr = cv2.warpAffine(m.astype(np.uint8), rot, (nw, nh), flags=cv2.INTER_NEAREST) > 0
            # OpenCV's positive angle turns the content by -angle in pixel axes (y down).
            out.append((gr, mr, base, rot, -float(np.deg2rad(angle))))
    return out


def outline_polygon(mask: np.ndarray, max_vertices: int = MAX_OUTLINE) -> np.ndarray:
    """The convex hull of a mask's pixels (each pixel the unit square `[x, x+1] x [y, y+1]`)
    as `(P, 2)` vertices `(x, y)`, P <= `max_vertices` (simplified with a growing tolerance
    when longer). Its axis-aligned box is the mask's box, and that of any rotation of the
    hull is the box of the equally rotated pixels.
    """
    ys, xs = np.nonzero(mask)
    if xs.size == 0:
        raise ValueError("mask: expected at least one nonzero pixel")
    corners = np.concatenate(
        [np.stack([xs + dx, ys + dy], axis=1) for dx in (0, 1) for dy in (0, 1)]
    ).astype(np.float32)
    hull = cv2.convexHull(corners).reshape(-1, 2)
    eps = 0.25
    poly = hull
    while poly.shape[0] > max_vertices:
        poly = cv2.approxPolyDP(hull.reshape(-1, 1, 2), eps, True).reshape(-1, 2)
        eps *= 1.5
    return poly.astype(np.float64)


class _View(NamedTuple):
    features: Features
    box: np.ndarray  # object box in the view
    size: float  # longer box side
    centre: np.ndarray  # the base's box centre mapped into the view (rotation voting)
    alpha: float  # content rotation of the view (radians)
    base: int  # 0: the crop, 1: its mirror image


def over_clutter(
    transmission: np.ndarray,
    mask: np.ndarray,
    clutter: Sequence[tuple[np.ndarray, np.ndarray]],
    rng: np.random.Generator,
    tries: int = 20,
) -> np.ndarray | None:
    """An object seen over clutter: its transmission times the gray levels of a random
    background patch of one of the `clutter` images (X-ray transmissions multiply). How
    training views over clutter are made (`TrainConfig.clutter_copies`).

    The patch, of the object view's size, is drawn at a random place of a random clutter
    image (an image smaller than the view is mirrored out to its size) until it lies on
    background under at least 90% of `mask`, at most `tries` times.

    **Arguments:**

    - `transmission`: `(H, W)` transmission of the object view in [0, 1]
      (`object_transmission`).
    - `mask`: `(H, W)` bool mask of the object in the view.
    - `clutter`: `(gray, background)` pairs: an 8-bit clutter image and the bool mask of
      its pixels that may lie under the object (e.g. not on a threat).
    - `rng`: the NumPy generator drawing the image and the place.
    - `tries`: the number of draws.

    **Returns:**

    The `(H, W)` uint8 view, or `None` when no draw lies on background.
    """
    t = transmission
    h, w = t.shape
    for _ in range(tries):
        gray, bg = clutter[int(rng.integers(len(clutter)))]
        if gray.shape[0] < h or gray.shape[1] < w:
            py, px = max(0, h - gray.shape[0]), max(0, w - gray.shape[1])
            gray = np.pad(gray, ((0, py), (0, px)), mode="reflect")
            bg = np.pad(bg, ((0, py), (0, px)), mode="reflect")
        y0 = int(rng.integers(0, gray.shape[0] - h + 1))
        x0 = int(rng.integers(0, gray.shape[1] - w + 1))
        if bg[y0 : y0 + h, x0 : x0 + w][mask].mean() >= 0.9:
            patch = gray[y0 : y0 + h, x0 : x0 + w].astype(np.float64)
            return np.round(patch * t).astype(np.uint8)
    return None


def _training_features(
    crop: Any,
    config: TrainConfig,
    index: int,
    clutter: Sequence[tuple[np.ndarray, np.ndarray]] = (),
) -> tuple[list[_View], list[np.ndarray]]:
    """The training views of one crop and the outline of each base (crop, mirror image)
    relative to its box centre, in model pixels; with `clutter` (and
    `config.clutter_copies`), further views of a flat-background crop over clutter."""
    gray = to_gray8(crop, f"crops[{index}]")
    mask = segment_object(gray)
    copies = config.clutter_copies if clutter and flat_background(gray) else 0
    rng = np.random.default_rng([config.seed, index])
    box = _box_of(mask)
    size = float(max(box[2] - box[0], box[3] - box[1]))
    if config.object_size is not None:
        factor = float(config.object_size) / size
        nw, nh = max(8, round(gray.shape[1] * factor)), max(8, round(gray.shape[0] * factor))
        interp = cv2.INTER_AREA if factor < 1 else cv2.INTER_LINEAR
        gray = cv2.resize(gray, (nw, nh), interpolation=interp)
        mask = cv2.resize(mask.astype(np.uint8), (nw, nh), interpolation=cv2.INTER_NEAREST) > 0
        if not mask.any():
            raise ValueError(f"crops[{index}]: the object vanished when resized")
    # A margin of the crop's own border, so that outline keypoints see some background.
    margin = int(0.15 * max(gray.shape))
    gray = cv2.copyMakeBorder(gray, margin, margin, margin, margin, cv2.BORDER_REPLICATE)
    mask = np.pad(mask, margin)
    views, outlines, centres = [], [], []
    for base_mask in [mask] + ([mask[:, ::-1]] if config.flip else []):
        b0 = _box_of(base_mask)
        c0 = 0.5 * (b0[:2] + b0[2:])
        centres.append(c0)
        outlines.append(outline_polygon(base_mask) - c0[None, :])
    for g, m, base, affine, alpha in _views(gray, mask, config.rotations, config.flip):
        b = _box_of(m)
        obj = max(b[2] - b[0], b[3] - b[1])
        grow = max(3, int(0.04 * obj)) | 1
        near = cv2.dilate(m.astype(np.uint8), np.ones((grow, grow), np.uint8)) > 0
        centre = affine[:, :2] @ centres[base] + affine[:, 2]
        shown = [g]
        if copies:
            t = object_transmission(g, m)
            shown += [over_clutter(t, m, clutter, rng) for _ in range(copies)]
        for image in shown:
            if image is None:
                continue
            f = config.sift(image)
            if f.n_keypoints:
                col = np.clip(np.round(f.positions[:, 0]).astype(int), 0, g.shape[1] - 1)
                row = np.clip(np.round(f.positions[:, 1]).astype(int), 0, g.shape[0] - 1)
                f = f.select(near[row, col] & (f.scales >= config.min_keypoint_scale))
            views.append(_View(f, b, float(obj), centre, alpha, base))
    return views, outlines


def wrap_angle(a):
    """Angles wrapped to [-pi, pi) (NumPy or JAX arrays)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def turned_extent(outlines, phi, xp=np):
    """Axis-aligned extents `(..., 4)` `(x1, y1, x2, y2)` of outlines `(..., P, 2)` turned
    by `phi` (broadcast against `(...)`; pixel axes x right, y down); `xp` is `numpy` or
    `jax.numpy`."""
    c, s = xp.cos(phi)[..., None], xp.sin(phi)[..., None]
    x = c * outlines[..., 0] - s * outlines[..., 1]
    y = s * outlines[..., 0] + c * outlines[..., 1]
    return xp.stack([x.min(axis=-1), y.min(axis=-1), x.max(axis=-1), y.max(axis=-1)], axis=-1)


def _negative_images(
    negatives: Sequence[Any], config: TrainConfig
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each negative as `(gray, background mask)`, shrunk to `config.negative_max_side`."""
    out = []
    for i, item in enumerate(negatives):
        image, mask = item if isinstance(item, tuple) else (item, None)
        gray = to_gray8(image, f"negatives[{i}]")
        small, factor = shrink_to(gray, config.negative_max_side)
        if mask is not None:
            mask = np.asarray(mask)
            if mask.shape != gray.shape:
                raise ValueError(
                    f"negatives[{i}]: mask shape {mask.shape} != image shape {gray.shape}"
                )
            if factor != 1.0:
                mask = cv2.resize(
                    mask.astype(np.uint8), small.shape[::-1], interpolation=cv2.INTER_NEAREST
                )
        out.append((small, np.ones(small.shape, bool) if mask is None else np.asarray(mask) != 0))
    return out


def _negative_descriptors(
    negatives: Sequence[tuple[np.ndarray, np.ndarray]], config: TrainConfig
) -> np.ndarray:
    out = []
    for small, mask in negatives:
        f = config.sift(small, None if mask.all() else mask)
        out.append(f.descriptors[f.scales >= config.min_keypoint_scale])
    return np.concatenate(out) if out else np.zeros((0, 128), np.float32)


class TrainingKeypoints(NamedTuple):
    """The keypoints of every training view (`training_keypoints`), N of them, with what an
    occurrence stores of each (AISM's occurrence: the object relative to the keypoint).

    - `descriptors`: `(N, 128)`.
    - `boxes`: `(N, 4)` the object's box relative to the keypoint, in units of its scale.
    - `scales`: `(N,)` the keypoint scales.
    - `offsets`: `(N, 2)` the offset to the object's reference centre in the keypoint's own
      frame (turned by minus its orientation), in units of its scale.
    - `angles`: `(N,)` the keypoint's orientation relative to the object's frame.
    - `outline_ids`: `(N,)` the training outline each keypoint belongs to.
    - `outlines`: `(L, V, 2)` every training object's outline polygon (padded by repeating
      its first vertex).
    - `sizes`: the object size of every training view (their median is the model's).
    """

    descriptors: np.ndarray
    boxes: np.ndarray
    scales: np.ndarray
    offsets: np.ndarray
    angles: np.ndarray
    outline_ids: np.ndarray
    outlines: np.ndarray
    sizes: tuple[float, ...]


class Occurrences(NamedTuple):
    """The occurrences of every codebook entry (`occurrences`): at most O per entry, padded.
    `boxes (K, O, 4)`, `scales (K, O)` (1 where padded), `offsets (K, O, 2)`, `angles (K,
    O)`, `outlines (K, O)` as in `TrainingKeypoints`, and `counts (K,)` the real ones."""

    boxes: np.ndarray
    scales: np.ndarray
    offsets: np.ndarray
    angles: np.ndarray
    outlines: np.ndarray
    counts: np.ndarray


def training_keypoints(
    crops: Sequence[Any],
    config: TrainConfig,
    clutter: Sequence[Any] = (),
    progress: Callable[[int, int], None] | None = None,
) -> TrainingKeypoints:
    """Step 1: for every crop the object is segmented from the flat background
    (`segment_object`), the crop is brought to the model's pixel scale
    (`config.object_size`), and every training view (the crop, its rotations and mirror
    images, and with `clutter` its copies over background patches) contributes the SIFT
    keypoints on or near the object, each with the object's box relative to it (from the
    object's outline in that view), its offset to the object's centre and its orientation in
    the object's frame. `progress(done, total)` is called after each crop."""
    feats, boxes, scales, sizes = [], [], [], []
    offsets, angles, outline_ids, outlines = [], [], [], []
    for i, crop in enumerate(crops):
        views, crop_outlines = _training_features(crop, config, i, clutter)
        first = len(outlines)
        outlines.extend(crop_outlines)
        for v in views:
            sizes.append(v.size)
            f = v.features
            if f.n_keypoints == 0:
                continue
            feats.append(f.descriptors)
            pos = f.positions.astype(np.float64)
            s = f.scales[:, None].astype(np.float64)
            boxes.append((v.box[None, :] - np.concatenate([pos, pos], axis=1)) / s)
            scales.append(f.scales.astype(np.float64))
            theta = f.orientations.astype(np.float64)
            d = (v.centre[None, :] - pos) / s
            cos, sin = np.cos(theta), np.sin(theta)
            # R(-theta) d, R(t) = [[cos t, -sin t], [sin t, cos t]] in pixel axes.
            offsets.append(
                np.stack([cos * d[:, 0] + sin * d[:, 1], -sin * d[:, 0] + cos * d[:, 1]], 1)
            )
            angles.append(wrap_angle(theta - v.alpha))
            outline_ids.append(np.full(f.n_keypoints, first + v.base, np.int64))
        if progress is not None:
            progress(i + 1, len(crops))
    if not feats:
        raise ValueError("crops: no SIFT keypoint found on any training object")
    n_vertices = max(o.shape[0] for o in outlines)
    padded = [
        np.concatenate([o, np.repeat(o[:1], n_vertices - o.shape[0], axis=0)]) for o in outlines
    ]
    return TrainingKeypoints(
        np.concatenate(feats),
        np.concatenate(boxes),
        np.concatenate(scales),
        np.concatenate(offsets),
        np.concatenate(angles),
        np.concatenate(outline_ids),
        np.stack(padded),
        tuple(sizes),
    )


def learn_codebook(
    descriptors: np.ndarray, config: TrainConfig, rng: np.random.Generator
) -> jnp.ndarray:
    """Step 2, the visual codebook: `kmeans` of the descriptors (at most
    `config.kmeans_sample` of them, drawn with `rng`) into `min(config.codebook_size, N //
    4)` words (at least 1).

    **Returns:** `(K, 128)` codebook entries.
    """
    n = descriptors.shape[0]
    k = int(min(config.codebook_size, max(1, n // 4)))
    sample = descriptors
    if n > config.kmeans_sample:
        sample = descriptors[rng.choice(n, config.kmeans_sample, replace=False)]
    key = jax.random.key(config.seed)
    return kmeans(key, jnp.asarray(sample), k, max_iter=config.kmeans_iterations).centres


def word_weights(
    codebook: Any,
    labels: np.ndarray,
    backgrounds: Sequence[Any],
    config: TrainConfig,
) -> np.ndarray:
    """Step 3, the adaptation to cluttered bags: each entry's share of the training
    keypoints `f_pos` (their nearest entries, `labels`) and of the negative keypoints `f_neg`
    give it the weight `f_pos / (f_pos + lambda * f_neg)` (`lambda =
    config.negative_strength`); 1 for every entry without negatives.

    **Returns:** `(K,)` weights.
    """
    k = np.shape(codebook)[0]
    weights = np.ones(k)
    if not backgrounds:
        return weights
    neg = _negative_descriptors(backgrounds, config)
    if neg.shape[0] == 0:
        return weights
    neg_labels, _ = nearest_centres(jnp.asarray(neg), jnp.asarray(codebook))
    neg_counts = np.bincount(np.asarray(neg_labels), minlength=k)
    f_pos = np.bincount(labels, minlength=k) / labels.shape[0]
    f_neg = neg_counts / neg.shape[0]
    denom = f_pos + config.negative_strength * f_neg
    return np.where(denom > 0, f_pos / np.where(denom > 0, denom, 1.0), 0.0)


def occurrences(
    keypoints: TrainingKeypoints,
    labels: np.ndarray,
    k: int,
    config: TrainConfig,
    rng: np.random.Generator,
) -> Occurrences:
    """Step 4: each training keypoint is an occurrence of its nearest codebook entry
    (`labels`); an entry keeps at most `config.max_occurrences` of them (drawn with `rng`
    when it has more)."""
    counts_all = np.bincount(labels, minlength=k)
    o = int(min(config.max_occurrences, max(1, counts_all.max())))
    occ = Occurrences(
        np.zeros((k, o, 4)),
        np.ones((k, o)),
        np.zeros((k, o, 2)),
        np.zeros((k, o)),
        np.zeros((k, o), np.int64),
        np.zeros(k, np.int64),
    )
    order = np.argsort(labels, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts_all)])
    for e in range(k):
        idx = order[starts[e] : starts[e + 1]]
        if idx.size > o:
            idx = rng.choice(idx, o, replace=False)
        occ.boxes[e, : idx.size] = keypoints.boxes[idx]
        occ.scales[e, : idx.size] = keypoints.scales[idx]
        occ.offsets[e, : idx.size] = keypoints.offsets[idx]
        occ.angles[e, : idx.size] = keypoints.angles[idx]
        occ.outlines[e, : idx.size] = keypoints.outline_ids[idx]
        occ.counts[e] = idx.size
    return occ


def train_aism(
    crops: Sequence[Any],
    config: TrainConfig = TrainConfig(),
    negatives: Sequence[Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> AISMModel:
    """Train an AISM detector from crops of the target object.

    For every crop the object is segmented from the flat background (`segment_object`),
    the crop is brought to the model's pixel scale (`config.object_size`), and every
    training view (the crop, its rotations and mirror images) contributes the SIFT
    keypoints on or near the object. The descriptors are clustered with `kmeans` into the
    codebook; each keypoint becomes an occurrence of its nearest codebook entry, storing
    the object's box relative to the keypoint, in units of the keypoint scale, and that
    scale (the box comes from the object's outline in that view, not the crop's corners).
    For rotation-aware voting each occurrence also stores the offset to the object's
    reference centre in the keypoint's own frame, the keypoint's orientation relative to
    the object's frame, and which training object's outline it belongs to (see
    `AISMModel` and `cast_votes`).

    The adaptation to cluttered bags: with `negatives` (bag images without the target,
    or `(image, mask)` pairs where only the mask's nonzero pixels are background), each
    entry's share of the training keypoints `f_pos` and of the negative keypoints `f_neg`
    (nearest-entry assignment) give it the weight `f_pos / (f_pos + lambda * f_neg)`
    (`lambda = config.negative_strength`): a word that is as common in bags as on the
    object votes with weight 1 / (1 + lambda), an object-specific word with weight near 1,
    a background word with weight near 0. With `config.clutter_copies`, the views of
    each flat-background crop are also seen over random background patches of the
    negatives (X-ray images superpose: transmissions multiply), so that the codebook and
    the occurrences also hold the object's words as clutter alters them in a bag.

    **Arguments:**

    - `crops`: training crops, each a 2-D image (or colour) with one object on a flat,
      bright background (or cut tightly from clutter: then the whole crop is the object).
    - `config`: a `TrainConfig`.
    - `negatives`: optional background images (or `(image, mask)` pairs); also the
      clutter of `config.clutter_copies`.
    - `progress`: optional callback `progress(done, total)` called after each crop.

    **Returns:**

    The `AISMModel`. The steps: `training_keypoints`, `learn_codebook`, `word_weights`,
    `occurrences`.
    """
    if len(crops) == 0:
        raise ValueError("crops: expected at least one training crop")
    if config.clutter_copies > 0 and not negatives:
        raise ValueError(
            "config.clutter_copies: the copies are drawn over the negatives' background, "
            "but no negatives were given"
        )
    backgrounds = _negative_images(negatives, config) if negatives else []
    clutter = backgrounds if config.clutter_copies > 0 else []
    keypoints = training_keypoints(crops, config, clutter, progress)
    rng = np.random.default_rng(config.seed)
    codebook = learn_codebook(keypoints.descriptors, config, rng)
    labels, _ = nearest_centres(jnp.asarray(keypoints.descriptors), codebook)
    labels = np.asarray(labels)
    k = codebook.shape[0]
    weights = word_weights(codebook, labels, backgrounds, config)
    occ = occurrences(keypoints, labels, k, config, rng)
    dtype = jnp.result_type(float)
    return AISMModel(
        codebook=jnp.asarray(codebook, jnp.float32),
        entry_weights=jnp.asarray(weights, dtype),
        occurrence_boxes=jnp.asarray(occ.boxes, dtype),
        occurrence_scales=jnp.asarray(occ.scales, dtype),
        occurrence_offsets=jnp.asarray(occ.offsets, dtype),
        occurrence_angles=jnp.asarray(occ.angles, dtype),
        occurrence_outlines=jnp.asarray(occ.outlines, jnp.int32).astype(int),
        outlines=jnp.asarray(keypoints.outlines, dtype),
        occurrence_counts=jnp.asarray(occ.counts, jnp.int32).astype(int),
        object_size=float(np.median(keypoints.sizes)),
        n_views=len(keypoints.sizes),
        config=config,
    )


_ARRAYS = (
    "codebook",
    "entry_weights",
    "occurrence_boxes",
    "occurrence_scales",
    "occurrence_offsets",
    "occurrence_angles",
    "occurrence_outlines",
    "outlines",
    "occurrence_counts",
)


def with_operating_point(model: AISMModel, point: OperatingPoint | None) -> AISMModel:
    """`model` with the operating point `point` (`None`: without one); the arrays are
    shared."""
    if point is not None and not isinstance(point, OperatingPoint):
        raise ValueError(f"point: expected an OperatingPoint or None, got {type(point).__name__}")
    return dataclasses.replace(model, operating_point=point)


def save(path: str | os.PathLike, model: AISMModel) -> None:
    """Write `model` to an `.npz` file: its arrays plus a JSON header (format name and
    version, `TrainConfig`, object size, the operating point or null).

    The file is written atomically (`xrayjax.data.atomic_write`): an existing file at
    `path` keeps its content until the new one is complete, and a failed or interrupted
    write leaves no partial file.
    """
    from xrayjax.data import atomic_write

    point = model.operating_point
    meta = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "config": model.config.to_json(),
        "object_size": model.object_size,
        "n_views": model.n_views,
        "operating_point": None if point is None else point.to_json(),
    }
    arrays = {name: np.asarray(getattr(model, name)) for name in _ARRAYS}
    with atomic_write(path) as fh:
        np.savez_compressed(fh, meta=np.array(json.dumps(meta)), **arrays)


@contextlib.contextmanager
def _open(path: pathlib.Path):
    """The open `.npz` archive of a model file (closed on exit), or a clear error."""
    if not path.is_file():
        raise FileNotFoundError(f"model file {str(path)!r} does not exist")
    with open(path, "rb") as fh:
        magic = fh.read(4)
        if magic != b"PK\x03\x04":  # an .npz is a zip archive
            what = "an empty file" if not magic else "not a zip archive"
            raise ValueError(f"{str(path)!r} is not an .npz model file ({what})")
        fh.seek(0)
        try:
            data = np.load(fh, allow_pickle=False)
        except Exception as err:  # noqa: BLE001 - any damage: say which file
            raise ValueError(f"{str(path)!r} is not an .npz model file ({err})") from err
        with data:
            yield data


def _header(path: pathlib.Path, data) -> dict[str, Any]:
    if "meta" not in data.files:
        raise ValueError(f"{str(path)!r} is not an xrayjax AISM model (no 'meta' header)")
    try:
        meta = json.loads(str(data["meta"]))
    except (ValueError, OSError) as err:
        raise ValueError(f"{str(path)!r}: its header is not readable ({err})") from err
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise ValueError(
            f"{str(path)!r} is not an xrayjax AISM model (format "
            f"{meta.get('format') if isinstance(meta, dict) else meta!r})"
        )
    return meta


def model_header(path: str | os.PathLike) -> dict[str, Any]:
    """The JSON header of a model file (`format`, `version`, `config`, ...; from version 3
    also `operating_point`), without reading its arrays; a clear error for a missing file
    or one that is not an xrayjax AISM model."""
    path = pathlib.Path(path)
    with _open(path) as data:
        return _header(path, data)


def load(path: str | os.PathLike) -> AISMModel:
    """Read a model written by `save`; a clear error for a missing file, a file that is
    not an xrayjax AISM model, one of a format version this xrayjax does not read, or one
    whose arrays are damaged (not finite, inconsistent shapes or counts).

    Version 3 (this one) stores the operating point; a version-2 file (the same arrays,
    no operating point) loads with `operating_point=None`.
    """
    path = pathlib.Path(path)
    with _open(path) as data:
        meta = _header(path, data)
        version = meta.get("version")
        if version not in READ_VERSIONS:
            raise ValueError(
                f"{str(path)!r} has model format version {version}, this xrayjax reads "
                f"versions {', '.join(map(str, READ_VERSIONS))} (version 2 added the "
                "occurrences' orientations and the objects' outlines for rotation-aware "
                "voting, version 3 the operating point): retrain the model with "
                "`xrayjax train`"
            )
        missing = [n for n in _ARRAYS if n not in data.files]
        if missing:
            raise ValueError(f"{str(path)!r} lacks the arrays {missing}")
        try:
            arrays = {n: data[n] for n in _ARRAYS}
        except Exception as err:  # noqa: BLE001 - a damaged (e.g. cut short) archive
            raise ValueError(f"{str(path)!r}: its arrays are not readable ({err})") from err
    point = meta.get("operating_point") if version >= 3 else None
    try:
        point = None if point is None else OperatingPoint.from_json(point)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{str(path)!r}: its operating point is not readable ({err})") from err
    try:
        config = TrainConfig.from_json(meta["config"])
        object_size, n_views = float(meta["object_size"]), int(meta["n_views"])
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{str(path)!r}: its header is not readable ({err!r})") from err
    if not (np.isfinite(object_size) and object_size > 0) or n_views < 1:
        raise ValueError(
            f"{str(path)!r}: expected a finite object size > 0 and at least one view, got "
            f"object_size {object_size}, n_views {n_views}"
        )
    for name, values in arrays.items():
        kind = np.asarray(values).dtype.kind
        if kind not in "fiu":
            raise ValueError(f"{str(path)!r}: array {name!r} is not numeric ({values.dtype})")
        if kind == "f" and not np.all(np.isfinite(values)):
            bad = int(np.size(values) - np.count_nonzero(np.isfinite(values)))
            raise ValueError(
                f"{str(path)!r}: array {name!r} holds {bad} non-finite value(s) (NaN or "
                "inf): the model is damaged; retrain it with `xrayjax train`"
            )
    dtype = jnp.result_type(float)
    k = arrays["codebook"].shape[0]
    if (
        arrays["codebook"].ndim != 2
        or arrays["codebook"].shape[1] != 128
        or arrays["entry_weights"].shape != (k,)
        or arrays["occurrence_boxes"].shape[:1] != (k,)
        or arrays["occurrence_scales"].shape != arrays["occurrence_boxes"].shape[:2]
        or arrays["occurrence_offsets"].shape != (*arrays["occurrence_scales"].shape, 2)
        or arrays["occurrence_angles"].shape != arrays["occurrence_scales"].shape
        or arrays["occurrence_outlines"].shape != arrays["occurrence_scales"].shape
        or arrays["outlines"].ndim != 3
        or arrays["outlines"].shape[2] != 2
        or arrays["occurrence_outlines"].min(initial=0) < 0
        or arrays["occurrence_outlines"].max(initial=0) >= arrays["outlines"].shape[0]
        or arrays["occurrence_counts"].shape != (k,)
        or arrays["occurrence_counts"].min(initial=0) < 0
        or arrays["occurrence_counts"].max(initial=0) > arrays["occurrence_scales"].shape[1]
        or np.any(arrays["occurrence_scales"] <= 0)
    ):
        raise ValueError(f"{str(path)!r}: inconsistent array shapes in the model file")
    return AISMModel(
        codebook=jnp.asarray(arrays["codebook"], jnp.float32),
        entry_weights=jnp.asarray(arrays["entry_weights"], dtype),
        occurrence_boxes=jnp.asarray(arrays["occurrence_boxes"], dtype),
        occurrence_scales=jnp.asarray(arrays["occurrence_scales"], dtype),
        occurrence_offsets=jnp.asarray(arrays["occurrence_offsets"], dtype),
        occurrence_angles=jnp.asarray(arrays["occurrence_angles"], dtype),
        occurrence_outlines=jnp.asarray(arrays["occurrence_outlines"]).astype(int),
        outlines=jnp.asarray(arrays["outlines"], dtype),
        occurrence_counts=jnp.asarray(arrays["occurrence_counts"]).astype(int),
        object_size=object_size,
        n_views=n_views,
        config=config,
        operating_point=point,
    )
