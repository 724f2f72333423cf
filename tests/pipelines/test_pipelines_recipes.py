"""The recipe files (`recipes/*.toml`) as the readers (`twin_recipe`, `detector_recipe`,
`config_from_table`) give them: every field against the file's TOML text read with
`tomllib` alone, and a bad value of any kind named by the file and the key."""

import dataclasses
import math
import pathlib
import tomllib
import typing

import pytest

from xrayjax import pipelines, sim
from xrayjax.active import InspectionConfig
from xrayjax.detection import DetectConfig, TrainConfig

RECIPES = pathlib.Path(__file__).resolve().parents[2] / "recipes"
FILES = sorted(RECIPES.glob("*.toml"))


def _toml(path: pathlib.Path) -> dict:
    with open(path, "rb") as f:
        return tomllib.load(f)


# The files of each reader: a detector recipe has [[looks]], a twin recipe train_poses; the
# others (a protocol's settings) are tables that load_recipe gives as they are.
DETECTORS = [p for p in FILES if "looks" in _toml(p)]
TWINS = [p for p in FILES if "train_poses" in _toml(p)]


def _as_python(value):
    """A TOML value as the configurations hold it: "none" is None, lists are tuples."""
    if value == "none":
        return None
    if isinstance(value, list):
        return tuple(_as_python(v) for v in value)
    return value


def _assert_config(config, cls, table: dict, **fixed):
    """`config` is a `cls` whose every field is the table's value (or `fixed`'s), else the
    field's default; a float field holds a float even where the file writes an integer."""
    assert type(config) is cls
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    assert set(table) <= names and set(fixed) <= names
    for f in dataclasses.fields(cls):
        if f.name in fixed:
            expected = fixed[f.name]
        elif f.name in table:
            expected = _as_python(table[f.name])
        else:
            expected = f.default
        actual = getattr(config, f.name)
        assert actual == expected, (cls.__name__, f.name, actual, expected)
        if hints[f.name] in (float, float | None, tuple[float, ...], tuple[float, float]):
            for item in actual if isinstance(actual, tuple) else (actual,):
                assert item is None or type(item) is float, (cls.__name__, f.name, actual)


def test_every_recipe_file_is_read_by_one_reader():
    stems = {p.stem for p in FILES}
    assert {"gdxray-handgun", "gdxray-razor_blade"} <= {p.stem for p in DETECTORS}
    assert {"twin-handgun", "twin-razor_blade"} <= {p.stem for p in TWINS}
    assert "twin-paper-protocol" in stems
    assert not set(DETECTORS) & set(TWINS)
    for path in FILES:
        # load_recipe is the file's tables as tomllib reads them, with the path added.
        assert pipelines.load_recipe(path) == {**_toml(path), "path": str(path)}


@pytest.mark.parametrize(
    "path, quick",
    [(p, q) for p in TWINS for q in (False, True) if not q or "quick" in _toml(p)],
    ids=lambda v: v.stem if isinstance(v, pathlib.Path) else ("quick" if v else "full"),
)
def test_twin_recipes_field_by_field(path, quick):
    data = _toml(path)
    kind = data["kind"]
    if quick:
        for key, value in data["quick"].items():
            data[key] = {**data[key], **value} if isinstance(value, dict) else value
    recipe = pipelines.twin_recipe(kind, quick, path)
    assert recipe == pipelines.twin_recipe(kind, quick, path.stem)  # the name: the same file
    assert recipe.kind == kind in sim.THREATS
    assert recipe.train_poses == tuple((float(g), float(t)) for g, t in data["train_poses"])
    assert recipe.clutter_seeds == tuple(data["clutter_seeds"])
    assert recipe.negative_seeds == tuple(data["negative_seeds"])
    assert recipe.reference_gammas == tuple(data["reference_gammas"])
    for name in ("pose_max_distance", "score_threshold"):
        assert getattr(recipe, name) == data[name]
        assert type(getattr(recipe, name)) is float
    _assert_config(recipe.train, TrainConfig, data["train"])
    _assert_config(recipe.detect, DetectConfig, data["detect"], threshold=0.0)
    _assert_config(
        recipe.inspection,
        InspectionConfig,
        data["inspection"],
        threshold=float(data["score_threshold"]),
    )


@pytest.mark.parametrize("path", DETECTORS, ids=lambda p: p.stem)
def test_detector_recipes_field_by_field(path):
    data = _toml(path)
    recipe = pipelines.detector_recipe(path)
    assert (recipe.name, recipe.kind) == (data["name"], data["kind"]) == (path.stem, recipe.kind)
    _assert_config(recipe.train, TrainConfig, data["train"])
    point = recipe.operating_point
    assert len(point.looks) == len(data["looks"])
    for look, table in zip(point.looks, data["looks"], strict=True):
        _assert_config(look, DetectConfig, table)
    assert point.fuse is data["join"]["fuse"]
    assert point.merge_iou == data["join"].get("merge_iou")
    assert point.false_alarms_per_image is None  # calibrated later
    assert point.recipe == path.stem
    calibration = data["calibration"]
    assert recipe.false_alarms_per_image == calibration["false_alarms_per_image"]
    assert recipe.ignore_ground_truth is calibration["ignore_ground_truth"]
    assert recipe.max_overlap == calibration.get("max_overlap", 0.1)
    assert recipe.data == {**data, "path": str(path)}
    # A script's own look (aism_gdxray's other voting), read by the same reader.
    other = data.get("protocol", {}).get("other_voting")
    if other is not None:
        look = other.get("look", {})
        _assert_config(pipelines.config_from_table(DetectConfig, look), DetectConfig, look)


def _edited(tmp_path, stem: str, old: str, new: str) -> pathlib.Path:
    text = (RECIPES / f"{stem}.toml").read_text()
    assert text.count(old) == 1, old
    path = tmp_path / f"{stem}.toml"
    path.write_text(text.replace(old, new))
    return path


# (recipe, its text, what it becomes, the key and the message that follow the file's name)
BAD = [
    # a wrong type
    ("twin-handgun", "codebook_size = 1500", 'codebook_size = "many"', r"\[train\] codebook_size: expected an integer, got 'many'"),
    ("twin-handgun", "min_support = 1", "min_support = 1.5", r"\[detect\] min_support: expected an integer, got 1.5"),
    ("twin-handgun", "eps0 = 5.0", "eps0 = [5.0]", r"\[inspection\] eps0: expected a number, got \[5.0\]"),
    ("twin-handgun", "flip = true", 'flip = "yes"', r"\[train\] flip: expected true or false, got 'yes'"),
    ("gdxray-handgun", "codebook_size = 4000", "codebook_size = 4000.0", r"\[train\] codebook_size: expected an integer, got 4000.0"),
    ("gdxray-handgun", "min_support = 8", 'min_support = "8"', r"\[\[looks\]\] 2 min_support: expected an integer, got '8'"),
    ("gdxray-handgun", "fuse = true", "fuse = 1", r"\[join\] fuse: expected true or false, got 1"),
    ("gdxray-razor_blade", "ignore_ground_truth = false", "ignore_ground_truth = 0", r"\[calibration\] ignore_ground_truth: expected true or false, got 0"),
    # an unknown key
    ("twin-handgun", "new_step_deg = 10.0", "new_step_deg = 10.0\nstep = 1", r"\[inspection\] step: not a InspectionConfig field \(known: .*nd_move"),
    ("twin-razor_blade", "min_support = 4", "min_support = 4\nsupport = 4", r"\[detect\] support: not a DetectConfig field"),
    ("gdxray-handgun", 'kind = "handgun"', 'kind = "handgun"\nthreshold = 1.0', r"threshold: not a detector recipe key \(known: name, kind"),
    ("gdxray-razor_blade", "keypoint_box_weight = 0.55", "keypoint_box_weight = 0.55\nflipped = true", r"\[\[looks\]\] 1 flipped: not a DetectConfig field"),
    ("gdxray-handgun", "max_overlap = 0.1", "max_overlap = 0.1\nrate = 1", r"\[calibration\] rate: not a key of \[calibration\]"),
    # a bad enum value
    ("twin-handgun", 'nd_move = "new"', 'nd_move = "sideways"', r"\[inspection\] nd_move: expected 'new' or 'policy', got 'sideways'"),
    ("twin-razor_blade", 'nd_move = "new"', 'nd_move = "new"\nstrategy = "greedy"', r"\[inspection\] strategy: expected one of \('single', 'q', 'random'\), got 'greedy'"),
    # a NaN
    ("twin-handgun", "score_threshold = 2.5", "score_threshold = nan", r"score_threshold: expected a number \(not NaN\), got nan"),
    ("twin-handgun", "pose_max_distance = 0.7", "pose_max_distance = nan", r"pose_max_distance: expected a number > 0 \(not NaN\), got nan"),
    ("twin-razor_blade", "bandwidth = 0.08", "bandwidth = nan", r"\[detect\] bandwidth: expected a number \(not NaN\), got nan"),
    ("twin-handgun", "[0.0, 20.0]", "[0.0, nan]", r"train_poses: expected a number \(not NaN\), got nan"),
    ("gdxray-handgun", "contrast_threshold = 0.08", "contrast_threshold = nan", r"\[train\] contrast_threshold: expected a number \(not NaN\), got nan"),
    ("gdxray-handgun", "rotations = [0.0, 90.0, 180.0, 270.0]", "rotations = [0.0, nan]", r"\[train\] rotations: expected a number \(not NaN\), got nan"),
    ("gdxray-handgun", "keypoint_box_weight = 0.35\nmin_support = 4", "keypoint_box_weight = nan\nmin_support = 4", r"\[\[looks\]\] 1 keypoint_box_weight: expected a number \(not NaN\), got nan"),
    ("gdxray-razor_blade", "false_alarms_per_image = 0.5", "false_alarms_per_image = nan", r"\[calibration\] false_alarms_per_image: expected a finite number >= 0 \(not NaN\), got nan"),
    ("gdxray-razor_blade", "max_overlap = 0.1", "max_overlap = nan", r"\[calibration\] max_overlap: expected a number in \[0, 1\] \(not NaN\), got nan"),
    # a value the configuration rejects
    ("gdxray-razor_blade", "object_size = 160.0", "object_size = -1", r"\[train\] TrainConfig.object_size: expected a finite number > 0"),
    ("gdxray-razor_blade", "false_alarms_per_image = 0.5", "false_alarms_per_image = inf", r"\[calibration\] false_alarms_per_image: expected a finite number >= 0, got inf"),
]  # fmt: skip


@pytest.mark.parametrize("stem, old, new, message", BAD)
def test_a_bad_value_names_the_file_and_the_key(tmp_path, stem, old, new, message):
    path = _edited(tmp_path, stem, old, new)
    read = pipelines.detector_recipe if stem.startswith("gdxray-") else pipelines.twin_recipe
    args = (path,) if stem.startswith("gdxray-") else (stem.split("-", 1)[1], False, path)
    with pytest.raises(ValueError, match=rf"^recipe {stem}\.toml: {message}"):
        read(*args)


def test_config_from_table_without_a_file():
    table = {"eps0": 2, "nd_move": "policy", "relative": 0.1}
    config = pipelines.config_from_table(InspectionConfig, table)
    _assert_config(config, InspectionConfig, table)
    with pytest.raises(ValueError, match=r"^\[x\] nd_move: expected 'new' or 'policy'"):
        pipelines.config_from_table(InspectionConfig, {"nd_move": "back"}, "[x]")
    with pytest.raises(ValueError, match=r"^eps1: expected a number \(not NaN\), got nan"):
        pipelines.config_from_table(InspectionConfig, {"eps1": math.nan})
    with pytest.raises(ValueError, match=r"^\[x\] goal: expected a string, got 3"):
        pipelines.config_from_table(InspectionConfig, {"goal": 3}, "[x]")
    with pytest.raises(ValueError, match=r"^\[x\] scale_range: expected a list of 2 values"):
        pipelines.config_from_table(DetectConfig, {"scale_range": [1.0, 2.0, 3.0]}, "[x]")
