"""Settings of the AISM detector: `TrainConfig` (training) and `DetectConfig` (one look of
detection), each value checked at construction, with `DetectConfig`'s dependent knobs also
seen as small groups (working image, voting, boxes, selection)."""

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from ._features import Features, sift
from ._image import optical_density8

# Checks of one value: each returns None for a good value, else what was expected.
_Check = Callable[[Any], str | None]


def _is_bool(value: Any) -> bool:
    return isinstance(value, bool | np.bool_)


def _is_integer(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not _is_bool(value)


def _is_real(value: Any) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not _is_bool(value)


def _boolean() -> _Check:
    return lambda v: None if _is_bool(v) else "a bool (True or False)"


def _integer(minimum: int, none: str | None = None) -> _Check:
    """An integer >= `minimum`; with `none`, None too (meaning `none`)."""
    expected = f"an integer >= {minimum}" + (f", or None ({none})" if none else "")

    def check(v: Any) -> str | None:
        if v is None and none:
            return None
        return None if _is_integer(v) and v >= minimum else expected

    return check


def _real(
    low: float | None = None,
    high: float | None = None,
    strict: bool = False,
    none: str | None = None,
    off: str | None = None,
) -> _Check:
    """A finite number >= `low` (> with `strict`) and <= `high`; with `none`, None too;
    `off` says which value switches the setting off."""
    if low is not None and high is not None:
        expected = f"a finite number in {'(' if strict else '['}{low:g}, {high:g}]"
    elif low is not None:
        expected = f"a finite number {'>' if strict else '>='} {low:g}"
    else:
        expected = "a finite number"
    expected += f" ({off})" if off else ""
    expected += f", or None ({none})" if none else ""

    def check(v: Any) -> str | None:
        if v is None and none:
            return None
        ok = _is_real(v) and math.isfinite(v)
        ok = ok and (low is None or (v > low if strict else v >= low))
        ok = ok and (high is None or v <= high)
        return None if ok else expected

    return check


def _scale_range(v: Any) -> str | None:
    expected = "a pair (low, high) of finite numbers with 0 < low < high"
    if not isinstance(v, tuple | list) or len(v) != 2:
        return expected
    lo, hi = v
    ok = all(_is_real(x) and math.isfinite(x) for x in (lo, hi)) and 0 < lo < hi
    return None if ok else expected


def _rotations(v: Any) -> str | None:
    expected = "a non-empty tuple of finite angles (degrees)"
    if not isinstance(v, tuple | list) or len(v) == 0:
        return expected
    return None if all(_is_real(a) and math.isfinite(a) for a in v) else expected


def _shown(value: Any) -> str:
    kind = type(value).__name__
    return (
        f"{value!r}"
        if isinstance(value, bool | int | float | str | None)
        else f"{value!r} ({kind})"
    )


def _validate(owner: str, values: dict[str, Any], checks: dict[str, _Check]) -> None:
    """A ValueError naming `owner.field` for the first value that fails its check."""
    for name, value in values.items():
        expected = checks[name](value)
        if expected is not None:
            raise ValueError(f"{owner}.{name}: expected {expected}, got {_shown(value)}")


def _as_tuple(obj: Any, name: str) -> None:
    """A list given for a tuple field of a frozen dataclass, stored as a tuple (hashable)."""
    value = getattr(obj, name)
    if isinstance(value, list):
        object.__setattr__(obj, name, tuple(value))


_TRAIN_CHECKS: dict[str, _Check] = {
    "root": _boolean(),
    "contrast_threshold": _real(0.0),
    "edge_threshold": _real(0.0, strict=True),
    "sigma": _real(0.0, strict=True),
    "optical_density": _boolean(),
    "min_keypoint_scale": _real(0.0),
    "object_size": _real(0.0, strict=True, none="the crops' own pixels"),
    "rotations": _rotations,
    "flip": _boolean(),
    "codebook_size": _integer(1),
    "kmeans_sample": _integer(1),
    "kmeans_iterations": _integer(1),
    "max_occurrences": _integer(1),
    "negative_strength": _real(0.0),
    "negative_max_side": _integer(1, none="never shrunk"),
    "clutter_copies": _integer(0),
    "seed": _integer(0),
}


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Settings of `train_aism` (stored with the model; the SIFT settings are reused by `detect`).

    - `root`: RootSIFT descriptors (else L2-normalised SIFT).
    - `contrast_threshold` (>= 0), `edge_threshold` (> 0), `sigma` (> 0): OpenCV SIFT
      settings (OpenCV's defaults).
    - `optical_density`: SIFT on the image's optical density (`optical_density8`) rather
      than its gray levels, here and in `detect`: an object over clutter keeps its edges'
      contrast (attenuations add).
    - `min_keypoint_scale`: keypoints smaller than this (pixels, OpenCV size, >= 0) are
      ignored here and in `detect`.
    - `object_size`: each crop is resized so that its object's longer box side is this
      many pixels (> 0; the model's pixel scale); `None` keeps the crops' own pixels.
    - `rotations`: in-plane rotations (degrees, at least one) of every crop used as
      training views; `flip`: also use the mirror image of each (a bag seen from the other
      side).
    - `codebook_size`: visual words (k of k-means); `kmeans_sample`: most descriptors
      clustered (a random subset; all are then assigned); `kmeans_iterations` (each >= 1).
    - `max_occurrences`: most occurrences kept per codebook entry (a random subset, >= 1).
    - `negative_strength`: lambda >= 0 of the negative down-weighting (see `train_aism`;
      0: none); `negative_max_side`: negative images are shrunk to this longer side first
      (`None`: never).
    - `clutter_copies`: with negatives, every training view of a crop on a flat
      background is also seen this many times over a random patch of a negative's
      background (X-ray superposition: the view's transmission times the patch's gray
      levels); their keypoints near the object join the training keypoints. 0: off.
    - `seed`: seed (>= 0) of the k-means key and of the subsets.

    Every value is checked at construction: a bad one is a `ValueError` naming the field
    and what was expected. A list given for `rotations` is kept as a tuple.
    """

    root: bool = True
    contrast_threshold: float = 0.04
    edge_threshold: float = 10.0
    sigma: float = 1.6
    optical_density: bool = False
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
    clutter_copies: int = 0
    seed: int = 0

    def __post_init__(self):
        _validate("TrainConfig", dataclasses.asdict(self), _TRAIN_CHECKS)
        _as_tuple(self, "rotations")

    def sift(self, image: Any, mask: Any = None) -> Features:
        """SIFT features of `image` with these settings (RootSIFT, thresholds, sigma, optical
        density); no keypoint is dropped here.
        """
        return sift(
            optical_density8(image) if self.optical_density else image,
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


# DetectConfig's defaults of the rotation-aware voting's own knobs (only read with
# rotation_voting=True; any other value without it is an error).
_ROTATION_KNOBS = {"angle_bandwidth": 0.35, "mode_angle_boxes": True}

_DETECT_CHECKS: dict[str, _Check] = {
    "max_side": _integer(1, none="never shrunk"),
    "upscale": _real(1.0, off="1: not enlarged"),
    "match_distance": _real(0.0, strict=True),
    "max_matches": _integer(1),
    "scale_range": _scale_range,
    "bandwidth": _real(0.0, strict=True),
    "scale_bandwidth": _real(0.0, strict=True),
    "rotation_voting": _boolean(),
    "angle_bandwidth": _real(0.0, strict=True),
    "mode_angle_boxes": _boolean(),
    "n_seeds": _integer(1),
    "iterations": _integer(0),
    "aspect_bandwidth": _real(0.0, strict=True, none="off: the mean of all the votes' boxes"),
    "keypoint_box_weight": _real(0.0, 1.0, off="0: off"),
    "merge_iou": _real(0.0, 1.0),
    "threshold": _real(0.0),
    "min_support": _integer(1),
    "max_detections": _integer(1),
}


def _check_rotation_knobs(owner: str, rotation_voting: Any, values: dict[str, Any]) -> None:
    """The rotation-aware voting's knobs keep their defaults unless it is on."""
    if rotation_voting:
        return
    for name, default in _ROTATION_KNOBS.items():
        if values[name] != default:
            raise ValueError(
                f"{owner}.{name}: only used with rotation_voting=True, got {name}="
                f"{values[name]!r} with rotation_voting=False; set rotation_voting=True or "
                f"leave {name} at its default {default!r}"
            )


@dataclasses.dataclass(frozen=True)
class WorkingImage:
    """The working pixel scale of `detect` (`DetectConfig.working_image`): `max_side`, then
    `upscale`."""

    max_side: int | None = 800
    upscale: float = 1.0

    def __post_init__(self):
        _validate("WorkingImage", dataclasses.asdict(self), _DETECT_CHECKS)


@dataclasses.dataclass(frozen=True)
class RotationVoting:
    """The rotation-aware voting's own knobs (`DetectConfig.voting.rotation`)."""

    angle_bandwidth: float = 0.35
    mode_angle_boxes: bool = True

    def __post_init__(self):
        _validate("RotationVoting", dataclasses.asdict(self), _DETECT_CHECKS)


@dataclasses.dataclass(frozen=True)
class Voting:
    """Matching, voting and the mode search of `detect` (`DetectConfig.voting`); `rotation`
    is `None` for scale-only voting, else the rotation-aware voting's knobs."""

    match_distance: float = 0.45
    max_matches: int = 4
    scale_range: tuple[float, float] = (0.4, 2.5)
    bandwidth: float = 0.12
    scale_bandwidth: float = 0.35
    rotation: RotationVoting | None = None
    n_seeds: int = 48
    iterations: int = 10

    def __post_init__(self):
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if not (self.rotation is None or isinstance(self.rotation, RotationVoting)):
            raise ValueError(
                f"Voting.rotation: expected None (scale-only voting) or a RotationVoting, "
                f"got {_shown(self.rotation)}"
            )
        del values["rotation"]
        _validate("Voting", values, _DETECT_CHECKS)
        _as_tuple(self, "scale_range")


@dataclasses.dataclass(frozen=True)
class BoxRules:
    """How a mode's box is formed beyond the mean of its votes' boxes
    (`DetectConfig.boxes`)."""

    aspect_bandwidth: float | None = None
    keypoint_box_weight: float = 0.0

    def __post_init__(self):
        _validate("BoxRules", dataclasses.asdict(self), _DETECT_CHECKS)


@dataclasses.dataclass(frozen=True)
class Selection:
    """Which modes become detections (`DetectConfig.selection`): support floor, merge,
    score threshold, count."""

    min_support: int = 1
    merge_iou: float = 0.05
    threshold: float = 1.0
    max_detections: int = 10

    def __post_init__(self):
        _validate("Selection", dataclasses.asdict(self), _DETECT_CHECKS)


@dataclasses.dataclass(frozen=True)
class DetectConfig:
    """Settings of `detect` (one look at an image).

    The working image (`working_image`):

    - `max_side`: images are shrunk so that their longer side is at most this many pixels
      (the fixed working pixel scale; smaller images are used as they are). `None`: never.
    - `upscale`: after that, the working image is enlarged by this factor (>= 1, bicubic;
      1, the default: not at all). For small objects, whose few keypoints at the image's
      own resolution rarely agree on one mode; the model should then be trained at the
      matching object size (`TrainConfig.object_size` times this factor).

    Matching and voting (`voting`):

    - `match_distance`: a keypoint matches every codebook entry within this Euclidean
      descriptor distance (> 0; unit-norm descriptors), at most `max_matches` nearest ones.
    - `scale_range`: votes for objects outside this range `(low, high)`, 0 < low < high, of
      relative scale (object size / training object size, in working pixels) are dropped.
    - `bandwidth`: spatial kernel radius as a fraction of the training object size
      (scaled by the vote's relative scale); `scale_bandwidth`: kernel radius in log s.
    - `rotation_voting`: rotation-aware votes (`cast_votes` with the keypoints'
      orientations: the centre offset turns with the keypoint, each vote carries the
      object's in-plane rotation phi and the box of the training outline turned by phi),
      and mean-shift in (x, y, log s, phi); `False`: scale-only votes (boxes as stored for
      upright training views) and mean-shift in (x, y, log s). Its own knobs, which must
      keep their defaults without it: `angle_bandwidth` (radians) the kernel radius in
      phi, and `mode_angle_boxes`: a mode's box is the mean of its votes' boxes with each
      vote's outline turned by the mode's phi rather than its own (votes spread in phi
      would widen the box).
    - `n_seeds` (>= 1), `iterations` (>= 0): mean-shift starts (strongest bins) and steps.

    Boxes (`boxes`):

    - `aspect_bandwidth`: when set (> 0), a mode's box is the mean of its votes' boxes of
      the dominant aspect, within this many log units (`dominant_box`); `None` (default,
      off): of all its votes.
    - `keypoint_box_weight`: in [0, 1]; when > 0, after merging, each kept mode's box is
      moved this far towards the extent of its supporting test keypoints that lie inside
      it, each grown by its scale (`keypoint_box`; unchanged with fewer than 3 inside).
      The merge itself uses the boxes before this step. 0 (default): off.

    Selection (`selection`):

    - `min_support`: fewest distinct test keypoints among a kept mode's supporting votes
      (1, the default: any mode; a mode of one or two keypoints is one or two parts that
      happen to agree, a frequent false alarm in clutter). Applied before the merge, so
      that such a mode does not absorb a weaker, well-supported one that it overlaps.
    - `merge_iou`: in [0, 1]; a candidate whose box overlaps a stronger one by more than
      this IoU, or lies mostly (> 0.7 of its area) inside it, is merged into it. The
      default is low because the weaker modes next to an object are mostly votes of its
      parts cast at a wrong scale or place: kept, they are false alarms that overlap the
      object a little.
    - `threshold`: smallest score kept (>= 0; score = summed vote weight of the mode).
    - `max_detections`: most detections returned (>= 1).

    The defaults are the method's plain settings (no support floor, no box rule, no
    enlargement); settings chosen on data are recipes (`xrayjax.pipelines`). Every value is
    checked at construction: a bad one is a `ValueError` naming the field and what was
    expected. A list given for `scale_range` is kept as a tuple. The groups are views of
    the fields (`working_image`, `voting`, `boxes`, `selection`); `from_parts` builds a
    config from them.
    """

    max_side: int | None = 800
    upscale: float = 1.0
    match_distance: float = 0.45
    max_matches: int = 4
    scale_range: tuple[float, float] = (0.4, 2.5)
    bandwidth: float = 0.12
    scale_bandwidth: float = 0.35
    rotation_voting: bool = False
    angle_bandwidth: float = 0.35
    mode_angle_boxes: bool = True
    n_seeds: int = 48
    iterations: int = 10
    aspect_bandwidth: float | None = None
    keypoint_box_weight: float = 0.0
    merge_iou: float = 0.05
    threshold: float = 1.0
    min_support: int = 1
    max_detections: int = 10

    def __post_init__(self):
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        _validate("DetectConfig", values, _DETECT_CHECKS)
        _check_rotation_knobs("DetectConfig", self.rotation_voting, values)
        _as_tuple(self, "scale_range")

    @property
    def working_image(self) -> WorkingImage:
        return WorkingImage(self.max_side, self.upscale)

    @property
    def voting(self) -> Voting:
        rotation = None
        if self.rotation_voting:
            rotation = RotationVoting(self.angle_bandwidth, self.mode_angle_boxes)
        return Voting(
            self.match_distance,
            self.max_matches,
            self.scale_range,
            self.bandwidth,
            self.scale_bandwidth,
            rotation,
            self.n_seeds,
            self.iterations,
        )

    @property
    def boxes(self) -> BoxRules:
        return BoxRules(self.aspect_bandwidth, self.keypoint_box_weight)

    @property
    def selection(self) -> Selection:
        return Selection(self.min_support, self.merge_iou, self.threshold, self.max_detections)

    @classmethod
    def from_parts(
        cls,
        working_image: WorkingImage = WorkingImage(),
        voting: Voting = Voting(),
        boxes: BoxRules = BoxRules(),
        selection: Selection = Selection(),
    ) -> "DetectConfig":
        """The config whose groups are these (`DetectConfig.from_parts(**parts)` inverts
        the group properties)."""
        parts = {
            "working_image": (working_image, WorkingImage),
            "voting": (voting, Voting),
            "boxes": (boxes, BoxRules),
            "selection": (selection, Selection),
        }
        for name, (part, kind) in parts.items():
            if not isinstance(part, kind):
                raise ValueError(f"{name}: expected a {kind.__name__}, got {_shown(part)}")
        flat = {
            **dataclasses.asdict(working_image),
            **{f.name: getattr(voting, f.name) for f in dataclasses.fields(voting)},
            **dataclasses.asdict(boxes),
            **dataclasses.asdict(selection),
        }
        rotation = flat.pop("rotation")
        flat["rotation_voting"] = rotation is not None
        flat.update(dataclasses.asdict(rotation if rotation is not None else RotationVoting()))
        return cls(**flat)

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["scale_range"] = list(self.scale_range)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "DetectConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"detection settings have unknown fields {sorted(unknown)}")
        d = dict(d)
        if "scale_range" in d and isinstance(d["scale_range"], list):
            d["scale_range"] = tuple(d["scale_range"])
        return cls(**d)


_POINT_CHECKS: dict[str, _Check] = {
    "fuse": _boolean(),
    "merge_iou": _real(0.0, 1.0, none="the first look's merge_iou"),
    "false_alarms_per_image": _real(0.0, none="not calibrated"),
}


@dataclasses.dataclass(frozen=True)
class OperatingPoint:
    """How a trained model is run: its looks at an image, joined, each at its own score
    threshold (stored with the model by `save`; `detect_looks`).

    - `looks`: the `DetectConfig` of each look, in the order they are joined; each look's
      `threshold` is its score threshold (calibrated on negatives by `calibrate_looks`).
    - `fuse`: how the looks are joined (`join_looks`): `True`, the boxes of one object are
      fused, weighted by their distinct supporting keypoints; `False`, a later look's box
      that an earlier look covers is dropped.
    - `merge_iou`: the IoU above which two looks' boxes are one object; `None` (default):
      the first look's `merge_iou`.
    - `false_alarms_per_image`: the rate the thresholds were calibrated at (`None`: they were
      set, not calibrated).
    - `recipe`: the name of the recipe the settings come from (`None`: none).

    Every value is checked at construction (a `ValueError` naming the field).
    """

    looks: tuple[DetectConfig, ...]
    fuse: bool = False
    merge_iou: float | None = None
    false_alarms_per_image: float | None = None
    recipe: str | None = None

    def __post_init__(self):
        looks = self.looks
        if not isinstance(looks, tuple | list) or len(looks) == 0:
            raise ValueError(
                f"OperatingPoint.looks: expected a non-empty tuple of DetectConfig, got "
                f"{_shown(looks)}"
            )
        for i, look in enumerate(looks):
            if not isinstance(look, DetectConfig):
                raise ValueError(
                    f"OperatingPoint.looks[{i}]: expected a DetectConfig, got {_shown(look)}"
                )
        _as_tuple(self, "looks")
        values = {k: getattr(self, k) for k in _POINT_CHECKS}
        _validate("OperatingPoint", values, _POINT_CHECKS)
        if self.recipe is not None and not (isinstance(self.recipe, str) and self.recipe):
            raise ValueError(
                f"OperatingPoint.recipe: expected a non-empty string or None, got "
                f"{_shown(self.recipe)}"
            )

    @property
    def join_iou(self) -> float:
        """The IoU of the join (`merge_iou`, else the first look's)."""
        return self.looks[0].merge_iou if self.merge_iou is None else self.merge_iou

    @property
    def thresholds(self) -> tuple[float, ...]:
        """Each look's score threshold."""
        return tuple(look.threshold for look in self.looks)

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["looks"] = [look.to_json() for look in self.looks]
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> "OperatingPoint":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"operating point has unknown fields {sorted(unknown)}")
        d = dict(d)
        d["looks"] = tuple(DetectConfig.from_json(look) for look in d.get("looks", ()))
        return cls(**d)
