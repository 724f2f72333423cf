"""`DetectConfig`, `TrainConfig` and `OperatingPoint` check every value at construction, with
a message naming the field and what was expected; `DetectConfig`'s groups are views of its
flat fields, and `from_parts` inverts them."""

import dataclasses
import math

import numpy as np
import pytest
from jaxtyping import TypeCheckError

from xrayjax.detection import (
    BoxRules,
    DetectConfig,
    OperatingPoint,
    RotationVoting,
    Selection,
    TrainConfig,
    Voting,
    WorkingImage,
)

NAN, INF = float("nan"), float("inf")

# (field, bad values, what the message says was expected)
DETECT_ERRORS = [
    ("max_side", [0, -5, 800.0, True, "800"], "an integer >= 1, or None (never shrunk)"),
    ("upscale", [0.5, 0.0, NAN, INF, None, True], "a finite number >= 1 (1: not enlarged)"),
    ("match_distance", [0.0, -0.1, NAN, None], "a finite number > 0"),
    ("max_matches", [0, 2.0, None], "an integer >= 1"),
    ("scale_range", [(2.5, 0.4), (0.0, 1.0), (1.0, 1.0), (0.4,), 0.4, (0.4, INF)], "a pair"),
    ("bandwidth", [0.0, -1.0, INF], "a finite number > 0"),
    ("scale_bandwidth", [0.0, NAN], "a finite number > 0"),
    ("rotation_voting", [1, 0, "yes", None], "a bool (True or False)"),
    ("n_seeds", [0, 1.5], "an integer >= 1"),
    ("iterations", [-1, 2.0], "an integer >= 0"),
    ("aspect_bandwidth", [0.0, -0.2, NAN], "a finite number > 0, or None (off"),
    ("keypoint_box_weight", [-0.1, 1.1, None, NAN], "a finite number in [0, 1] (0: off)"),
    ("merge_iou", [-0.01, 1.5, None], "a finite number in [0, 1]"),
    ("threshold", [-1.0, NAN, INF, None], "a finite number >= 0"),
    ("min_support", [0, -1, True, 4.0], "an integer >= 1"),
    ("max_detections", [0, None], "an integer >= 1"),
]

TRAIN_ERRORS = [
    ("root", [1, "true"], "a bool"),
    ("contrast_threshold", [-0.01, NAN, None], "a finite number >= 0"),
    ("edge_threshold", [0.0, INF], "a finite number > 0"),
    ("sigma", [0.0, -1.6], "a finite number > 0"),
    ("optical_density", [0, None], "a bool"),
    ("min_keypoint_scale", [-1.0, NAN], "a finite number >= 0"),
    ("object_size", [0.0, -200.0, NAN, "none"], "a finite number > 0, or None (the crops'"),
    ("rotations", [(), [], (0.0, NAN), 0.0, ("a",)], "a non-empty tuple of finite angles"),
    ("flip", [1, None], "a bool"),
    ("codebook_size", [0, 2000.0, True], "an integer >= 1"),
    ("kmeans_sample", [0, None], "an integer >= 1"),
    ("kmeans_iterations", [0, 3.5], "an integer >= 1"),
    ("max_occurrences", [0, -3], "an integer >= 1"),
    ("negative_strength", [-1.0, INF], "a finite number >= 0"),
    ("negative_max_side", [0, 800.5], "an integer >= 1, or None (never shrunk)"),
    ("clutter_copies", [-1, True, 1.5], "an integer >= 0"),
    ("seed", [-1, 0.5, None], "an integer >= 0"),
]


def _unchecked(cls, **kwargs):
    """`cls(**kwargs)` without the tests' run-time type checker (jaxtyping and beartype wrap
    the constructor and reject a value of the wrong type first): the construction a user
    gets, defaults for the fields not given, then the dataclass's own checks."""
    obj = object.__new__(cls)
    for f in dataclasses.fields(cls):
        object.__setattr__(obj, f.name, kwargs.get(f.name, f.default))
    obj.__post_init__()
    return obj


def _of_annotated_type(cls, field, value) -> bool:
    """Whether the run-time type checker lets `value` through for `field`."""
    try:
        cls(**{field: value})
    except TypeCheckError:
        return False
    except ValueError:
        pass
    return True


def _construct(cls, kwargs):
    """`cls(**kwargs)`; where the tests' type checker refuses a value that users may pass
    (an int for a float, NumPy scalars), the construction users get (`_unchecked`)."""
    try:
        return cls(**kwargs)
    except TypeCheckError:
        return _unchecked(cls, **kwargs)


@pytest.mark.parametrize(
    "cls, field, bad, expected",
    [(DetectConfig, f, b, e) for f, bads, e in DETECT_ERRORS for b in bads]
    + [(TrainConfig, f, b, e) for f, bads, e in TRAIN_ERRORS for b in bads],
)
def test_every_bad_value_is_named_at_construction(cls, field, bad, expected):
    with pytest.raises(ValueError) as error:
        _unchecked(cls, **{field: bad})
    message = str(error.value)
    assert message.startswith(f"{cls.__name__}.{field}: expected {expected}")
    assert f"got {bad!r}" in message
    if _of_annotated_type(cls, field, bad):
        # The same message through the constructor, and through dataclasses.replace.
        with pytest.raises(ValueError, match=f"^{cls.__name__}.{field}: expected"):
            cls(**{field: bad})
        with pytest.raises(ValueError, match=f"^{cls.__name__}.{field}: expected"):
            dataclasses.replace(cls(), **{field: bad})


def test_every_field_has_a_check():
    """Each field of both configs fails on a value of the wrong kind (no field goes
    unchecked)."""
    listed = {f for f, _, _ in DETECT_ERRORS} | {"angle_bandwidth", "mode_angle_boxes"}
    assert listed == {f.name for f in dataclasses.fields(DetectConfig)}
    assert {f for f, _, _ in TRAIN_ERRORS} == {f.name for f in dataclasses.fields(TrainConfig)}


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"max_side": None, "aspect_bandwidth": 0.2, "keypoint_box_weight": 1.0},
        {"upscale": 2, "scale_range": (0.75, 1.35), "bandwidth": 0.08, "match_distance": 0.5},
        {"rotation_voting": True, "angle_bandwidth": 0.2, "mode_angle_boxes": False},
        {"threshold": 0.0, "min_support": np.int64(4), "merge_iou": 1.0, "iterations": 0},
        {"max_side": np.int32(640), "upscale": np.float32(1.5), "rotation_voting": np.bool_(True)},
    ],
)
def test_good_values_construct_unchanged(kwargs):
    config = _construct(DetectConfig, kwargs)
    for k, v in kwargs.items():
        assert getattr(config, k) == v


def test_good_train_values_construct_unchanged():
    kwargs = {
        "object_size": None,
        "negative_max_side": None,
        "rotations": (0.0, 90, -30.5),
        "contrast_threshold": 0.0,
        "negative_strength": 0.0,
        "seed": 7,
    }
    config = _construct(TrainConfig, kwargs)
    for k, v in kwargs.items():
        assert getattr(config, k) == v


@pytest.mark.parametrize("field, value", [("angle_bandwidth", 0.2), ("mode_angle_boxes", False)])
def test_rotation_knobs_only_with_rotation_voting(field, value):
    with pytest.raises(ValueError) as error:
        DetectConfig(**{field: value})
    message = str(error.value)
    assert message.startswith(f"DetectConfig.{field}: only used with rotation_voting=True")
    assert f"{field}={value!r} with rotation_voting=False" in message
    assert "leave" in message and "default" in message
    # With rotation voting it is a setting like any other; its own checks still apply.
    assert getattr(DetectConfig(rotation_voting=True, **{field: value}), field) == value
    # Turning rotation voting off a config that tuned its knob is the same error.
    tuned = DetectConfig(rotation_voting=True, **{field: value})
    with pytest.raises(ValueError, match=f"DetectConfig.{field}: only used with"):
        dataclasses.replace(tuned, rotation_voting=False)


@pytest.mark.parametrize("bad", [0.0, -0.35, NAN, None])
def test_angle_bandwidth_checked_with_rotation_voting(bad):
    with pytest.raises(
        ValueError, match="DetectConfig.angle_bandwidth: expected a finite number > 0"
    ):
        _unchecked(DetectConfig, rotation_voting=True, angle_bandwidth=bad)
    with pytest.raises(ValueError, match="DetectConfig.mode_angle_boxes: expected a bool"):
        _unchecked(DetectConfig, rotation_voting=True, mode_angle_boxes=1)


def test_lists_are_kept_as_tuples():
    config = _unchecked(DetectConfig, scale_range=[0.5, 2.0])
    assert config.scale_range == (0.5, 2.0) and isinstance(config.scale_range, tuple)
    hash(config)
    train = _unchecked(TrainConfig, rotations=[0.0, 180.0])
    assert train.rotations == (0.0, 180.0) and isinstance(train.rotations, tuple)
    hash(train)


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"rotation_voting": True, "angle_bandwidth": 0.2, "mode_angle_boxes": False},
        {"max_side": None, "upscale": 2.0, "aspect_bandwidth": 0.3, "keypoint_box_weight": 0.55},
        {"min_support": 9, "merge_iou": 0.1, "threshold": 2.5, "max_detections": 3},
        {"match_distance": 0.5, "max_matches": 2, "scale_range": (0.75, 1.35), "n_seeds": 8},
    ],
)
def test_groups_are_views_of_the_flat_fields(kwargs):
    config = DetectConfig(**kwargs)
    assert config.working_image == WorkingImage(config.max_side, config.upscale)
    assert config.boxes == BoxRules(config.aspect_bandwidth, config.keypoint_box_weight)
    assert config.selection == Selection(
        config.min_support, config.merge_iou, config.threshold, config.max_detections
    )
    voting = config.voting
    assert voting.match_distance == config.match_distance
    assert voting.scale_range == config.scale_range
    assert voting.n_seeds == config.n_seeds and voting.iterations == config.iterations
    if config.rotation_voting:
        assert voting.rotation == RotationVoting(config.angle_bandwidth, config.mode_angle_boxes)
    else:
        assert voting.rotation is None
    parts = {
        "working_image": config.working_image,
        "voting": config.voting,
        "boxes": config.boxes,
        "selection": config.selection,
    }
    assert DetectConfig.from_parts(**parts) == config
    assert DetectConfig.from_parts() == DetectConfig()


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: WorkingImage(max_side=0), "WorkingImage.max_side: expected an integer >= 1"),
        (lambda: WorkingImage(upscale=0.5), "WorkingImage.upscale: expected a finite number >= 1"),
        (lambda: RotationVoting(angle_bandwidth=0.0), "RotationVoting.angle_bandwidth: expected"),
        (
            lambda: _unchecked(RotationVoting, mode_angle_boxes=None),
            "RotationVoting.mode_angle_boxes: expected",
        ),
        (lambda: Voting(bandwidth=-1.0), "Voting.bandwidth: expected a finite number > 0"),
        (
            lambda: _unchecked(Voting, rotation=True),
            "Voting.rotation: expected None .* or a RotationVoting",
        ),
        (lambda: Voting(scale_range=(3.0, 1.0)), "Voting.scale_range: expected a pair"),
        (lambda: BoxRules(aspect_bandwidth=0.0), "BoxRules.aspect_bandwidth: expected"),
        (lambda: BoxRules(keypoint_box_weight=2.0), "BoxRules.keypoint_box_weight: expected"),
        (lambda: Selection(min_support=0), "Selection.min_support: expected an integer >= 1"),
        (lambda: Selection(threshold=NAN), "Selection.threshold: expected a finite number"),
    ],
)
def test_parts_check_their_values(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_from_parts_checks_the_kind_of_each_part():
    # (the tests' type checker names the parameter first)
    with pytest.raises((ValueError, TypeCheckError), match="voting"):
        DetectConfig.from_parts(voting=Selection())
    with pytest.raises((ValueError, TypeCheckError), match="boxes"):
        DetectConfig.from_parts(boxes=None)


def test_json_round_trips():
    config = DetectConfig(rotation_voting=True, scale_range=(0.5, 2.0), aspect_bandwidth=0.2)
    assert DetectConfig.from_json(config.to_json()) == config
    train = TrainConfig(rotations=(0.0, 90.0), object_size=None)
    assert TrainConfig.from_json(train.to_json()) == train
    with pytest.raises(ValueError, match="unknown fields \\['colour'\\]"):
        DetectConfig.from_json({"colour": 1})
    with pytest.raises(ValueError, match="DetectConfig.min_support: expected"):
        DetectConfig.from_json({"min_support": 0})


def test_operating_point_checks():
    look = DetectConfig(threshold=2.0)
    point = _unchecked(OperatingPoint, looks=[look, DetectConfig(min_support=8)], fuse=True)
    assert isinstance(point.looks, tuple) and point.thresholds == (2.0, 1.0)
    assert point.join_iou == look.merge_iou
    assert OperatingPoint((look,), merge_iou=0.3).join_iou == 0.3
    assert OperatingPoint.from_json(point.to_json()) == point
    bad = [
        ({"looks": ()}, "OperatingPoint.looks: expected a non-empty tuple of DetectConfig"),
        ({"looks": look}, "OperatingPoint.looks: expected a non-empty tuple"),
        (
            {"looks": (look, {"threshold": 1})},
            "OperatingPoint.looks\\[1\\]: expected a DetectConfig",
        ),
        ({"looks": (look,), "fuse": 1}, "OperatingPoint.fuse: expected a bool"),
        ({"looks": (look,), "merge_iou": 1.5}, "OperatingPoint.merge_iou: expected a finite"),
        (
            {"looks": (look,), "false_alarms_per_image": -0.5},
            "OperatingPoint.false_alarms_per_image: expected a finite number >= 0, or None",
        ),
        ({"looks": (look,), "recipe": ""}, "OperatingPoint.recipe: expected a non-empty string"),
        ({"looks": (look,), "recipe": 3}, "OperatingPoint.recipe: expected a non-empty string"),
    ]
    for kwargs, message in bad:
        with pytest.raises(ValueError, match=message):
            _unchecked(OperatingPoint, **kwargs)
    with pytest.raises(ValueError, match="operating point has unknown fields \\['join'\\]"):
        OperatingPoint.from_json({**point.to_json(), "join": "fused"})


def test_defaults_are_finite_and_documented_values():
    """The defaults are the method's plain settings (no floor, no box rule, no enlargement)."""
    config = DetectConfig()
    assert config.min_support == 1 and config.keypoint_box_weight == 0.0
    assert config.upscale == 1.0 and config.aspect_bandwidth is None
    assert not config.rotation_voting
    assert all(
        math.isfinite(v) for v in dataclasses.asdict(config).values() if isinstance(v, float)
    )
