"""AISM detection: match, vote, find modes, merge, box, threshold."""

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from numpy.typing import ArrayLike

from xrayjax.evaluation import box_overlaps

from ._config import DetectConfig
from ._features import Features
from ._image import to_gray8, working_image
from ._kmeans import squared_distances
from ._model import AISMModel, turned_extent
from ._voting import (
    Modes,
    Votes,
    cast_votes,
    dominant_box,
    keypoint_box,
    mean_shift,
    strongest_bins,
)


class Detections(NamedTuple):
    """Result of `detect`, strongest first, in the input image's own pixels.

    - `boxes`: `(K, 4)` boxes `(x1, y1, x2, y2)`; `scores`: `(K,)`; `scales`: `(K,)`
      relative object scale of each mode.
    - `angles`: `(K,)` each mode's in-plane rotation phi of the object relative to its
      training frame (radians; 0 without rotation-aware voting).
    - `support`: tuple of K index arrays into `votes`, the votes inside each mode's kernel.
    - `votes`: all votes (`Votes`, in image pixels, log s of the working scale).
    - `features`: the test image's SIFT features (image pixels).
    """

    boxes: np.ndarray
    scores: np.ndarray
    scales: np.ndarray
    support: tuple
    votes: Votes
    features: Features
    angles: np.ndarray

    def distinct_support(self) -> np.ndarray:
        """`(K,)` number of distinct test keypoints among each detection's supporting votes
        (what `DetectConfig.min_support` counts)."""
        feats = np.asarray(self.votes.features)
        return np.array([np.unique(feats[s]).size for s in self.support], int)

    def features_of(self, k: int) -> Features:
        """The keypoints whose votes support detection `k` (for `estimate_pose`)."""
        idx = np.unique(np.asarray(self.votes.features)[self.support[k]])
        return self.features.select(idx)


def _bucket(n: int, minimum: int = 256) -> int:
    """Padded size (a power of two) so that jitted stages compile for few shapes."""
    return max(minimum, 1 << int(np.ceil(np.log2(max(n, 1)))))


@functools.partial(jax.jit, static_argnames=("max_matches",))
def _match(descriptors, codebook, max_distance, max_matches: int):
    d2 = squared_distances(descriptors, codebook)
    neg, idx = jax.lax.top_k(-d2, max_matches)
    ok = -neg <= max_distance**2
    return idx, ok


def match_codebook(model: AISMModel, descriptors: np.ndarray, config: DetectConfig):
    """Matches of test descriptors to the codebook: every entry within
    `config.match_distance` (at most `config.max_matches` nearest), weight 1 / |matches|.

    **Returns:**

    `(feature_index (M,), entry (M,), weight (M,))` NumPy arrays.
    """
    n = descriptors.shape[0]
    k = int(model.codebook.shape[0])
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    padded = np.zeros((_bucket(n), 128), np.float32)
    padded[:n] = descriptors
    mm = int(min(config.max_matches, k))
    idx, ok = _match(jnp.asarray(padded), model.codebook, jnp.float32(config.match_distance), mm)
    idx, ok = np.asarray(idx)[:n], np.asarray(ok)[:n]
    per_feature = ok.sum(axis=1)
    feat, slot = np.nonzero(ok)
    return feat, idx[feat, slot], 1.0 / per_feature[feat]


def _merge(boxes: np.ndarray, scores: np.ndarray, merge_iou: float) -> list[int]:
    keep: list[int] = []
    overlaps = box_overlaps(boxes, boxes)
    for i in np.argsort(-scores, kind="stable"):
        ok = True
        for j in keep:
            if overlaps.iou[i, j] > merge_iou or overlaps.covered_a[i, j] > 0.7:
                ok = False
                break
        if ok:
            keep.append(int(i))
    return keep


class Joined(NamedTuple):
    """Result of `join_detections`: `boxes (K + L', 4)`, `scores (K + L',)`, `source
    (K + L',)` (0 for a detection of the first detector, 1 for one of the second; the
    scores are each detector's own) and `support (K + L',)`, the distinct supporting
    keypoints of each joined detection (`None` when not given)."""

    boxes: np.ndarray
    scores: np.ndarray
    source: np.ndarray
    support: np.ndarray | None


def join_detections(
    first_boxes: ArrayLike,
    first_scores: ArrayLike,
    second_boxes: ArrayLike,
    second_scores: ArrayLike,
    merge_iou: float = 0.05,
    first_support: ArrayLike | None = None,
    second_support: ArrayLike | None = None,
) -> Joined:
    """The detections of two detectors on one image (e.g. rotation-aware and scale-only
    voting, each with its own threshold): all of the first, then those of the second that
    none of the first already covers. A second box is covered when it overlaps a first one
    by an IoU above `merge_iou` or when either lies mostly (> 0.7 of its area) inside the
    other: the two detectors boxed the same object, each in its own way.

    With `first_support` and `second_support` (each detection's distinct supporting
    keypoints, `Detections.distinct_support`), the two boxes of one object are fused: each
    covered second box goes to the first box it overlaps most (by IoU), and a first box
    becomes the support-weighted mean of itself and the second boxes it got, its support
    their sum (so that joining a third detector weighs it by all the keypoints behind it).
    Without them, covered second boxes are dropped.

    **Returns:** a `Joined`.
    """
    b1 = np.asarray(first_boxes, np.float64).reshape(-1, 4)
    b2 = np.asarray(second_boxes, np.float64).reshape(-1, 4)
    s1 = np.asarray(first_scores, np.float64).reshape(-1)
    s2 = np.asarray(second_scores, np.float64).reshape(-1)
    for name, b, sc in (("first", b1, s1), ("second", b2, s2)):
        if b.shape[0] != sc.shape[0]:
            raise ValueError(
                f"{name}_boxes, {name}_scores: expected (K, 4) and (K,), got "
                f"{np.shape(b)}, {np.shape(sc)}"
            )
    if not 0.0 <= merge_iou <= 1.0:
        raise ValueError(f"merge_iou: expected a value in [0, 1], got {merge_iou}")
    if (first_support is None) != (second_support is None):
        raise ValueError("first_support, second_support: expected both or neither")
    fuse = first_support is not None
    if fuse:
        p1 = np.asarray(first_support, np.float64).reshape(-1)
        p2 = np.asarray(second_support, np.float64).reshape(-1)
        for name, p, n in (("first", p1, b1.shape[0]), ("second", p2, b2.shape[0])):
            if p.shape[0] != n or np.any(p < 0):
                raise ValueError(
                    f"{name}_support: expected ({n},) non-negative counts, got shape "
                    f"{np.shape(p)} with minimum {p.min() if p.size else None}"
                )

    overlaps = box_overlaps(b2, b1)

    def cover(i: int) -> int:
        """Index of the first box covering second box `i` that it overlaps most, -1 for
        none."""
        best, best_iou = -1, -1.0
        for k in range(b1.shape[0]):
            overlap = overlaps.iou[i, k]
            covered = overlaps.covered_a[i, k] > 0.7 or overlaps.covered_b[i, k] > 0.7
            if (overlap > merge_iou or covered) and overlap > best_iou:
                best, best_iou = k, overlap
        return best

    owner = np.array([cover(i) for i in range(b2.shape[0])], int).reshape(-1)
    extra = owner < 0
    boxes = np.concatenate([b1, b2[extra]])
    scores = np.concatenate([s1, s2[extra]])
    source = np.concatenate([np.zeros(b1.shape[0], int), np.ones(int(extra.sum()), int)])
    if not fuse:
        return Joined(boxes, scores, source, None)
    weighted, total = b1 * p1[:, None], p1.copy()
    for j in np.nonzero(~extra)[0]:
        weighted[owner[j]] += p2[j] * b2[j]
        total[owner[j]] += p2[j]
    fused = np.where(total[:, None] > 0, weighted / np.maximum(total, 1e-300)[:, None], b1)
    boxes[: b1.shape[0]] = fused
    return Joined(boxes, scores, source, np.concatenate([total, p2[extra]]))


def select_modes(
    boxes: np.ndarray, scores: np.ndarray, supported: np.ndarray, config: DetectConfig
) -> list[int]:
    """Indices of the kept modes, strongest first: of the `supported` modes (enough
    distinct keypoints, `config.min_support`), those that survive the merge
    (`config.merge_iou`, strongest first) with a score of at least `config.threshold`, at
    most `config.max_detections`. Unsupported modes go before the merge: a strong mode of
    one or two keypoints must not absorb a weaker, well-supported mode that it overlaps."""
    candidates = np.nonzero(np.asarray(supported, bool))[0]
    keep = [
        int(candidates[j])
        for j in _merge(boxes[candidates], scores[candidates], config.merge_iou)
        if scores[candidates[j]] >= config.threshold
    ]
    return keep[: config.max_detections]


def _boxes_at_angle(outlines, points, outline_ids, weights, phi) -> np.ndarray:
    """Weighted mean of the votes' boxes, each vote's outline turned by the mode's `phi`
    (instead of the vote's own) and scaled and placed by the vote."""
    ext = turned_extent(outlines, phi)
    r = np.exp(points[:, 2])[:, None]
    boxes = np.concatenate([points[:, :2], points[:, :2]], axis=1) + r * ext[outline_ids]
    return (weights[:, None] * boxes).sum(axis=0) / weights.sum()


def _empty(features: Features, dtype) -> Detections:
    votes = Votes(
        jnp.zeros((0, 3), dtype),
        jnp.zeros((0, 4), dtype),
        jnp.zeros((0,), dtype),
        jnp.zeros((0,), int),
        jnp.zeros((0,), dtype),
    )
    return Detections(np.zeros((0, 4)), np.zeros(0), np.zeros(0), (), votes, features, np.zeros(0))


class HoughVotes(NamedTuple):
    """The votes of one image in the working image's pixels (`hough_votes`), V of them.

    - `points`: `(V, 3)` the object centre (x, y) and log s each vote implies.
    - `angles`: `(V,)` the object's in-plane rotation phi (0 without rotation voting).
    - `boxes`: `(V, 4)` the object box each vote implies; `weights`: `(V,)` > 0.
    - `keypoint`: `(V,)` the test keypoint that cast it; `outline`: `(V,)` the training
      outline of its occurrence.
    - `rotation`: whether the votes carry phi (`DetectConfig.rotation_voting`).
    """

    points: np.ndarray
    angles: np.ndarray
    boxes: np.ndarray
    weights: np.ndarray
    keypoint: np.ndarray
    outline: np.ndarray
    rotation: bool

    @property
    def space(self) -> np.ndarray:
        """`(V, 3)` or `(V, 4)`: the voting space mean-shift searches, (x, y, log s[, phi])."""
        if self.rotation:
            return np.concatenate([self.points, self.angles[:, None]], axis=1)
        return self.points


def working_features(
    model: AISMModel, gray: np.ndarray, config: DetectConfig
) -> tuple[Features, float]:
    """Step 1: the image (8-bit gray) at the working pixel scale (`config.max_side`, then
    `config.upscale`) and its SIFT features with the model's settings, in working pixels.

    **Returns:** `(features, factor)`, with working = `factor` x image pixels.
    """
    small, factor = working_image(gray, config.max_side, config.upscale, "config.upscale")
    return model.sift(small), factor


def hough_votes(model: AISMModel, features: Features, config: DetectConfig) -> HoughVotes:
    """Step 2, the AISM's voting: each keypoint matches every codebook entry within
    `config.match_distance` (weight 1 / |matches|, `match_codebook`); each match casts one
    vote per occurrence of its entry (`cast_votes`, vmapped over the matches): object
    centre, relative scale, box, weight `w_entry / (|matches| |occurrences|)`, and with
    `config.rotation_voting` the object's in-plane rotation (from the keypoint's
    orientation). Votes of zero weight or outside `config.scale_range` are left out."""
    dtype = model.occurrence_boxes.dtype
    rotation = bool(config.rotation_voting)
    feat_idx, entries, match_w = match_codebook(model, features.descriptors, config)
    m = feat_idx.shape[0]
    if m == 0:
        z = np.zeros(0)
        return HoughVotes(
            np.zeros((0, 3)), z, np.zeros((0, 4)), z, z.astype(np.int64), z.astype(int), rotation
        )
    mp = _bucket(m)
    pad = lambda a, fill: np.concatenate([a, np.full(mp - m, fill, a.dtype)])  # noqa: E731
    theta = None
    if rotation:
        theta = jnp.asarray(pad(features.orientations[feat_idx].astype(float), 0.0), dtype)
    positions = np.zeros((mp, 2))
    positions[:m] = features.positions[feat_idx]
    points, boxes, weights, angles = cast_votes(
        model,
        jnp.asarray(positions, dtype),
        jnp.asarray(pad(features.scales[feat_idx].astype(float), 1.0), dtype),
        jnp.asarray(pad(entries.astype(np.int64), 0)).astype(int),
        jnp.asarray(pad(match_w.astype(float), 0.0), dtype),
        theta,
    )
    o = points.shape[1]
    points = np.asarray(points).reshape(-1, 3)
    boxes = np.asarray(boxes).reshape(-1, 4)
    weights = np.asarray(weights).reshape(-1)
    angles = np.asarray(angles).reshape(-1)
    keypoint = np.repeat(pad(feat_idx.astype(np.int64), 0), o)
    outline = np.asarray(model.occurrence_outlines)[pad(entries.astype(np.int64), 0)].reshape(-1)
    lo, hi = np.log(config.scale_range[0]), np.log(config.scale_range[1])
    keep = (weights > 0) & (points[:, 2] >= lo) & (points[:, 2] <= hi)
    return HoughVotes(
        points[keep],
        angles[keep],
        boxes[keep],
        weights[keep],
        keypoint[keep],
        outline[keep],
        rotation,
    )


def vote_modes(model: AISMModel, votes: HoughVotes, config: DetectConfig) -> Modes:
    """Step 3: mean-shift in the voting space (x, y, log s[, phi]) with a scale-adaptive
    kernel (`mean_shift`, radius `config.bandwidth` x the training object size) from the
    `config.n_seeds` strongest histogram bins (`strongest_bins`). A mode's score is its
    summed vote weight and its box the weighted mean of the boxes its votes imply.

    **Returns:** `Modes` as NumPy arrays, one per start used (M <= `config.n_seeds`):
    `points (M, 3|4)`, `scores (M,)`, `boxes (M, 4)`, `support (M, V)`.
    """
    dtype = model.occurrence_boxes.dtype
    space, v = votes.space, votes.weights.shape[0]
    radius = config.bandwidth * model.object_size
    angle_radius = config.angle_bandwidth if votes.rotation else None
    seeds = strongest_bins(
        space, votes.weights, radius, config.scale_bandwidth, config.n_seeds, angle_radius
    )
    vp = _bucket(v, 1024)
    pad = lambda a: np.concatenate([a, np.zeros((vp - v, *a.shape[1:]), a.dtype)])  # noqa: E731
    starts = np.zeros((config.n_seeds, space.shape[1]))
    starts[: seeds.shape[0]] = seeds
    modes = mean_shift(
        jnp.asarray(pad(space), dtype),
        jnp.asarray(pad(votes.boxes), dtype),
        jnp.asarray(pad(votes.weights), dtype),
        jnp.asarray(starts, dtype),
        jnp.asarray(radius, dtype),
        jnp.asarray(config.scale_bandwidth, dtype),
        iterations=config.iterations,
        angle_radius=None if angle_radius is None else jnp.asarray(angle_radius, dtype),
    )
    n = seeds.shape[0]
    return Modes(
        points=np.asarray(modes.points)[:n],
        scores=np.asarray(modes.scores)[:n],
        boxes=np.array(modes.boxes)[:n],
        support=np.asarray(modes.support)[:n, :v],
    )


def mode_boxes(
    model: AISMModel, votes: HoughVotes, modes: Modes, config: DetectConfig
) -> np.ndarray:
    """Step 3, the boxes: with rotation voting and `config.mode_angle_boxes`, each mode's
    box is the weighted mean of its votes' boxes with every outline turned by the mode's
    phi; with `config.aspect_bandwidth`, the mean of the boxes of the dominant aspect among
    its votes (`dominant_box`); otherwise `modes.boxes`.

    **Returns:** `(M, 4)` boxes (a new array).
    """
    boxes = np.array(modes.boxes)
    used = [i for i in range(boxes.shape[0]) if modes.scores[i] > 0]
    if votes.rotation and config.mode_angle_boxes:
        outlines = np.asarray(model.outlines)
        for i in used:
            sup = modes.support[i]
            boxes[i] = _boxes_at_angle(
                outlines,
                votes.points[sup],
                votes.outline[sup],
                votes.weights[sup],
                modes.points[i, 3],
            )
    if config.aspect_bandwidth is not None:
        for i in used:
            sup = modes.support[i]
            boxes[i] = dominant_box(votes.boxes[sup], votes.weights[sup], config.aspect_bandwidth)
    return boxes


def select_detections(
    votes: HoughVotes,
    modes: Modes,
    boxes: np.ndarray,
    features: Features,
    config: DetectConfig,
) -> tuple[list[int], np.ndarray]:
    """Step 4: modes with fewer than `config.min_support` distinct supporting keypoints are
    dropped, the overlapping candidates left merged (the stronger kept) and scores below
    `config.threshold` dropped (`select_modes`); with `config.keypoint_box_weight` > 0 each
    kept box is moved towards the extent of its supporting keypoints (`keypoint_box`).

    **Returns:** `(kept, boxes)`: the kept modes' indices, strongest first, and the `(M, 4)`
    boxes with the kept ones moved (a new array).
    """
    n = modes.scores.shape[0]
    # The distinct test keypoints behind a candidate, found once and only when a rule asks.
    keypoints = functools.cache(lambda i: np.unique(votes.keypoint[modes.support[i]]))
    supported = np.array(
        [config.min_support == 1 or keypoints(i).size >= config.min_support for i in range(n)],
        bool,
    )
    kept = select_modes(boxes, modes.scores, supported, config)
    boxes = np.array(boxes)
    if config.keypoint_box_weight > 0:
        for i in kept:
            kp = keypoints(i)
            boxes[i] = keypoint_box(
                boxes[i], features.positions[kp], features.scales[kp], config.keypoint_box_weight
            )
    return kept, boxes


def _in_image(
    shape: tuple[int, int],
    factor: float,
    features: Features,
    votes: HoughVotes,
    modes: Modes,
    boxes: np.ndarray,
    kept: list[int],
    dtype,
) -> Detections:
    """Step 5: the kept modes as `Detections` in the image's own pixels."""
    inv = 1.0 / factor
    h, w = shape
    out = np.clip(boxes[kept] * inv, 0, [w, h, w, h]) if kept else np.zeros((0, 4))
    points = votes.points
    votes_image = Votes(
        jnp.asarray(np.concatenate([points[:, :2] * inv, points[:, 2:]], axis=1), dtype),
        jnp.asarray(votes.boxes * inv, dtype),
        jnp.asarray(votes.weights, dtype),
        jnp.asarray(votes.keypoint).astype(int),
        jnp.asarray(votes.angles, dtype),
    )
    return Detections(
        boxes=out,
        scores=modes.scores[kept],
        scales=np.exp(modes.points[kept, 2]) if kept else np.zeros(0),
        support=tuple(np.nonzero(modes.support[i])[0] for i in kept),
        votes=votes_image,
        features=features.transformed(inv),
        angles=(modes.points[kept, 3] if votes.rotation else np.zeros(len(kept)))
        if kept
        else np.zeros(0),
    )


def detect(model: AISMModel, image: Any, config: DetectConfig = DetectConfig()) -> Detections:
    """Detect the model's object in an image: the AISM's voting and mode search, in five
    steps.

    1. `working_features`: the image at the working pixel scale and its SIFT features.
    2. `hough_votes`: codebook matches, each casting one vote per occurrence (vmapped).
    3. `vote_modes` and `mode_boxes`: mean-shift modes of the voting space and their boxes.
    4. `select_detections`: support floor, merge, threshold, keypoint boxes.
    5. the kept modes mapped back to the image's own pixels.

    **Arguments:**

    - `model`: a trained `AISMModel`.
    - `image`: 2-D image (uint8, uint16, bool, float in [0, 1]) or `(H, W, 3)` colour.
    - `config`: a `DetectConfig`.

    **Returns:**

    `Detections` (boxes, scores, scales, support, votes, features), strongest first;
    K = 0 when nothing passes (also for an image without keypoints).
    """
    gray = to_gray8(image)
    dtype = model.occurrence_boxes.dtype
    features, factor = working_features(model, gray, config)
    if features.n_keypoints == 0:
        return _empty(features.transformed(1.0 / factor), dtype)
    votes = hough_votes(model, features, config)
    if votes.weights.shape[0] == 0:
        return _empty(features.transformed(1.0 / factor), dtype)
    modes = vote_modes(model, votes, config)
    boxes = mode_boxes(model, votes, modes, config)
    kept, boxes = select_detections(votes, modes, boxes, features, config)
    return _in_image(gray.shape, factor, features, votes, modes, boxes, kept, dtype)
