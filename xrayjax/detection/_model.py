"""AISM training: codebook, occurrences, negative down-weighting; save and load."""

import dataclasses
import json
import os
import pathlib
from collections.abc import Callable, Sequence
from typing import Any

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._features import Features, sift
from ._image import shrink_to, to_gray8
from ._kmeans import kmeans, nearest_centres
from ._segment import segment_object

FORMAT_NAME = "xrayjax-aism"
FORMAT_VERSION = 1


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Settings of `train_aism` (stored with the model; the SIFT settings are reused by `detect`).

    - `root`: RootSIFT descriptors (else L2-normalised SIFT).
    - `contrast_threshold`, `edge_threshold`, `sigma`: OpenCV SIFT settings.
    - `min_keypoint_scale`: keypoints smaller than this (pixels, OpenCV size) are ignored
      here and in `detect`.
    - `object_size`: each crop is resized so that its object's longer box side is this
      many pixels (the model's pixel scale); `None` keeps the crops' own pixels.
    - `rotations`: in-plane rotations (degrees) of every crop used as further training
      views; `flip`: also use the mirror image of each (a bag seen from the other side).
    - `codebook_size`: visual words (k of k-means); `kmeans_sample`: most descriptors
      clustered (a random subset; all are then assigned); `kmeans_iterations`.
    - `max_occurrences`: most occurrences kept per codebook entry (a random subset).
    - `negative_strength`: lambda of the negative down-weighting (see `train_aism`);
      `negative_max_side`: negative images are shrunk to this longer side first.
    - `seed`: seed of the k-means key and of the subsets.
    """

    root: bool = True
    contrast_threshold: float = 0.04
    edge_threshold: float = 10.0
    sigma: float = 1.6
    min_keypoint_scale: float = 3.0
    object_size: float | None = 200.0
    rotations: tuple[float, ...] = (0.0,)
    flip: bool = False
    codebook_size: int = 2000
    kmeans_sample: int = 30000
    kmeans_iterations: int = 30
    max_occurrences: int = 32
    negative_strength: float = 1.0
    negative_max_side: int | None = 800
    seed: int = 0

    def sift(self, image: Any, mask: Any = None) -> Features:
        """SIFT features of `image` with these settings (RootSIFT, thresholds, sigma); no
        keypoint is dropped here.
        """
        return sift(
            image,
            mask,
            root=self.root,
            contrast_threshold=self.contrast_threshold,
            edge_threshold=self.edge_threshold,
            sigma=self.sigma,
        )

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["rotations"] = list(self.rotations)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "TrainConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"model config has unknown fields {sorted(unknown)}")
        d = dict(d)
        if "rotations" in d:
            d["rotations"] = tuple(float(r) for r in d["rotations"])
        return cls(**d)


class AISMModel(eqx.Module):
    """A trained Adapted Implicit Shape Model.

    - `codebook`: `(K, 128)` visual words (k-means centres of training descriptors).
    - `entry_weights`: `(K,)` weight of each word's votes in (0, 1] (1 without negatives).
    - `occurrence_boxes`: `(K, O, 4)` for each word's occurrences (padded to O), the
      object's box `(x1, y1, x2, y2)` relative to the training keypoint, divided by its
      scale: a keypoint at `p` with scale `s` votes for the box `p + box * s`.
    - `occurrence_scales`: `(K, O)` the training keypoint's scale (model pixels).
    - `occurrence_counts`: `(K,)` valid occurrences of each word (the first ones).
    - `object_size`: median longer box side of the training objects (model pixels).
    - `config`: the `TrainConfig` used (static).
    """

    codebook: Float[Array, "k 128"]
    entry_weights: Float[Array, " k"]
    occurrence_boxes: Float[Array, "k o 4"]
    occurrence_scales: Float[Array, "k o"]
    occurrence_counts: Int[Array, " k"]
    object_size: float = eqx.field(static=True)
    n_views: int = eqx.field(static=True)
    config: TrainConfig = eqx.field(static=True)

    def sift(self, image: Any, mask: Any = None) -> Features:
        """SIFT features of `image` with this model's settings (small keypoints dropped)."""
        f = self.config.sift(image, mask)
        return f.select(f.scales >= self.config.min_keypoint_scale)


def _box_of(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.min(), ys.min(), xs.max() + 1.0, ys.max() + 1.0])


def _views(
    gray: np.ndarray, mask: np.ndarray, rotations: Sequence[float], flip: bool
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Rotated (and mirrored) copies of a crop and its mask on a canvas that holds them."""
    out = []
    bases = [(gray, mask)] + ([(gray[:, ::-1].copy(), mask[:, ::-1].copy())] if flip else [])
    for g, m in bases:
        h, w = g.shape
        for angle in rotations:
            if angle % 360 == 0:
                out.append((g, m))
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
            out.append((gr, mr))
    return out


def _training_features(
    crop: Any, config: TrainConfig, index: int
) -> tuple[list[Features], list[np.ndarray], list[float]]:
    gray = to_gray8(crop, f"crops[{index}]")
    mask = segment_object(gray)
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
    feats, boxes, sizes = [], [], []
    for g, m in _views(gray, mask, config.rotations, config.flip):
        b = _box_of(m)
        obj = max(b[2] - b[0], b[3] - b[1])
        grow = max(3, int(0.04 * obj)) | 1
        near = cv2.dilate(m.astype(np.uint8), np.ones((grow, grow), np.uint8)) > 0
        f = config.sift(g)
        if f.n_keypoints:
            col = np.clip(np.round(f.positions[:, 0]).astype(int), 0, g.shape[1] - 1)
            row = np.clip(np.round(f.positions[:, 1]).astype(int), 0, g.shape[0] - 1)
            f = f.select(near[row, col] & (f.scales >= config.min_keypoint_scale))
        feats.append(f)
        boxes.append(b)
        sizes.append(float(obj))
    return feats, boxes, sizes


def _negative_descriptors(negatives: Sequence[Any], config: TrainConfig) -> np.ndarray:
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
        f = config.sift(small, mask)
        out.append(f.descriptors[f.scales >= config.min_keypoint_scale])
    return np.concatenate(out) if out else np.zeros((0, 128), np.float32)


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

    The adaptation to cluttered bags: with `negatives` (bag images without the target,
    or `(image, mask)` pairs where only the mask's nonzero pixels are background), each
    entry's share of the training keypoints `f_pos` and of the negative keypoints `f_neg`
    (nearest-entry assignment) give it the weight `f_pos / (f_pos + lambda * f_neg)`
    (`lambda = config.negative_strength`): a word that is as common in bags as on the
    object votes with weight 1 / (1 + lambda), an object-specific word with weight near 1,
    a background word with weight near 0.

    **Arguments:**

    - `crops`: training crops, each a 2-D image (or colour) with one object on a flat,
      bright background (or cut tightly from clutter: then the whole crop is the object).
    - `config`: a `TrainConfig`.
    - `negatives`: optional background images (or `(image, mask)` pairs).
    - `progress`: optional callback `progress(done, total)` called after each crop.

    **Returns:**

    The `AISMModel`.
    """
    if len(crops) == 0:
        raise ValueError("crops: expected at least one training crop")
    all_feats, all_boxes, all_scales, sizes = [], [], [], []
    for i, crop in enumerate(crops):
        feats, boxes, obj_sizes = _training_features(crop, config, i)
        for f, b in zip(feats, boxes, strict=True):
            if f.n_keypoints == 0:
                continue
            all_feats.append(f.descriptors)
            s = f.scales[:, None].astype(np.float64)
            rel = (b[None, :] - np.concatenate([f.positions, f.positions], axis=1)) / s
            all_boxes.append(rel)
            all_scales.append(f.scales.astype(np.float64))
        sizes.extend(obj_sizes)
        if progress is not None:
            progress(i + 1, len(crops))
    if not all_feats:
        raise ValueError("crops: no SIFT keypoint found on any training object")
    descriptors = np.concatenate(all_feats)
    rel_boxes = np.concatenate(all_boxes)
    scales = np.concatenate(all_scales)
    n = descriptors.shape[0]
    rng = np.random.default_rng(config.seed)
    k = int(min(config.codebook_size, max(1, n // 4)))
    sample = descriptors
    if n > config.kmeans_sample:
        sample = descriptors[rng.choice(n, config.kmeans_sample, replace=False)]
    key = jax.random.key(config.seed)
    centres = kmeans(key, jnp.asarray(sample), k, max_iter=config.kmeans_iterations).centres
    labels, _ = nearest_centres(jnp.asarray(descriptors), centres)
    labels = np.asarray(labels)
    counts_all = np.bincount(labels, minlength=k)

    weights = np.ones(k)
    if negatives:
        neg = _negative_descriptors(negatives, config)
        if neg.shape[0] > 0:
            neg_labels, _ = nearest_centres(jnp.asarray(neg), centres)
            neg_counts = np.bincount(np.asarray(neg_labels), minlength=k)
            f_pos = counts_all / n
            f_neg = neg_counts / neg.shape[0]
            denom = f_pos + config.negative_strength * f_neg
            weights = np.where(denom > 0, f_pos / np.where(denom > 0, denom, 1.0), 0.0)

    o = int(min(config.max_occurrences, max(1, counts_all.max())))
    occ_boxes = np.zeros((k, o, 4))
    occ_scales = np.ones((k, o))
    occ_counts = np.zeros(k, np.int64)
    order = np.argsort(labels, kind="stable")
    starts = np.concatenate([[0], np.cumsum(counts_all)])
    for e in range(k):
        idx = order[starts[e] : starts[e + 1]]
        if idx.size > o:
            idx = rng.choice(idx, o, replace=False)
        occ_boxes[e, : idx.size] = rel_boxes[idx]
        occ_scales[e, : idx.size] = scales[idx]
        occ_counts[e] = idx.size
    dtype = jnp.result_type(float)
    return AISMModel(
        codebook=jnp.asarray(centres, jnp.float32),
        entry_weights=jnp.asarray(weights, dtype),
        occurrence_boxes=jnp.asarray(occ_boxes, dtype),
        occurrence_scales=jnp.asarray(occ_scales, dtype),
        occurrence_counts=jnp.asarray(occ_counts, jnp.int32).astype(int),
        object_size=float(np.median(sizes)),
        n_views=len(sizes),
        config=config,
    )


_ARRAYS = (
    "codebook",
    "entry_weights",
    "occurrence_boxes",
    "occurrence_scales",
    "occurrence_counts",
)


def save(path: str | os.PathLike, model: AISMModel) -> None:
    """Write `model` to an `.npz` file: its arrays plus a JSON header (format name and
    version, `TrainConfig`, object size)."""
    meta = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "config": model.config.to_json(),
        "object_size": model.object_size,
        "n_views": model.n_views,
    }
    arrays = {name: np.asarray(getattr(model, name)) for name in _ARRAYS}
    with open(path, "wb") as fh:
        np.savez_compressed(fh, meta=np.array(json.dumps(meta)), **arrays)


def load(path: str | os.PathLike) -> AISMModel:
    """Read a model written by `save`; a clear error for a missing file, a file that is
    not an xrayjax AISM model, or one of another format version."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model file {str(path)!r} does not exist")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as err:  # noqa: BLE001
        raise ValueError(f"{str(path)!r} is not an .npz model file ({err})") from err
    with data:
        if "meta" not in data.files:
            raise ValueError(f"{str(path)!r} is not an xrayjax AISM model (no 'meta' header)")
        meta = json.loads(str(data["meta"]))
        if meta.get("format") != FORMAT_NAME:
            raise ValueError(
                f"{str(path)!r} is not an xrayjax AISM model (format {meta.get('format')!r})"
            )
        if meta.get("version") != FORMAT_VERSION:
            raise ValueError(
                f"{str(path)!r} has model format version {meta.get('version')}, this xrayjax reads "
                f"version {FORMAT_VERSION}: retrain the model"
            )
        missing = [n for n in _ARRAYS if n not in data.files]
        if missing:
            raise ValueError(f"{str(path)!r} lacks the arrays {missing}")
        arrays = {n: data[n] for n in _ARRAYS}
    dtype = jnp.result_type(float)
    k = arrays["codebook"].shape[0]
    if (
        arrays["codebook"].ndim != 2
        or arrays["codebook"].shape[1] != 128
        or arrays["entry_weights"].shape != (k,)
        or arrays["occurrence_boxes"].shape[:1] != (k,)
        or arrays["occurrence_scales"].shape != arrays["occurrence_boxes"].shape[:2]
        or arrays["occurrence_counts"].shape != (k,)
    ):
        raise ValueError(f"{str(path)!r}: inconsistent array shapes in the model file")
    return AISMModel(
        codebook=jnp.asarray(arrays["codebook"], jnp.float32),
        entry_weights=jnp.asarray(arrays["entry_weights"], dtype),
        occurrence_boxes=jnp.asarray(arrays["occurrence_boxes"], dtype),
        occurrence_scales=jnp.asarray(arrays["occurrence_scales"], dtype),
        occurrence_counts=jnp.asarray(arrays["occurrence_counts"]).astype(int),
        object_size=float(meta["object_size"]),
        n_views=int(meta["n_views"]),
        config=TrainConfig.from_json(meta["config"]),
    )
