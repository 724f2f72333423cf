"""Detector recipes (`recipes/gdxray-*.toml`, `detector_recipe`): the GDXray protocols'
settings as the files hold them, and a clear error naming the file and the key for every
bad recipe."""

import pathlib

import pytest

from xrayjax.detection import DetectConfig, OperatingPoint, TrainConfig
from xrayjax.pipelines import config_from_table, detector_recipe, load_recipe, recipe_names


def test_the_gdxray_recipes():
    assert {"gdxray-handgun", "gdxray-razor_blade"} <= set(recipe_names())
    hand = detector_recipe("gdxray-handgun")
    assert hand.name == "gdxray-handgun" and hand.kind == "handgun"
    rotations = (0.0, 90.0, 180.0, 270.0)
    assert hand.train == TrainConfig(
        rotations=rotations,
        flip=True,
        codebook_size=4000,
        optical_density=True,
        contrast_threshold=0.08,
    )
    assert hand.operating_point == OperatingPoint(
        looks=(
            DetectConfig(rotation_voting=True, keypoint_box_weight=0.35, min_support=4),
            DetectConfig(rotation_voting=False, min_support=8),
            DetectConfig(rotation_voting=True, keypoint_box_weight=0.35, min_support=3),
        ),
        fuse=True,
        recipe="gdxray-handgun",
    )
    assert (hand.false_alarms_per_image, hand.ignore_ground_truth, hand.max_overlap) == (
        1.0,
        True,
        0.1,
    )
    razor = detector_recipe("gdxray-razor_blade")
    assert razor.kind == "razor_blade"
    assert razor.train == TrainConfig(
        rotations=rotations,
        flip=True,
        object_size=160.0,
        codebook_size=2000,
        optical_density=False,
        contrast_threshold=0.04,
    )
    assert razor.operating_point == OperatingPoint(
        looks=(
            DetectConfig(upscale=2.0, keypoint_box_weight=0.55, min_support=9),
            DetectConfig(upscale=2.0, rotation_voting=True, min_support=9),
        ),
        fuse=False,
        recipe="gdxray-razor_blade",
    )
    assert (razor.false_alarms_per_image, razor.ignore_ground_truth) == (0.5, False)
    # The record of how they were chosen travels with them.
    for recipe in (hand, razor):
        assert recipe.data["split"]["development_seeds"] == [2, 3, 4]
        assert recipe.data["split"]["test_seed"] == 1
        assert "development" in recipe.data and "protocol" in recipe.data


def test_a_recipe_by_path(tmp_path):
    path = tmp_path / "gdxray-handgun.toml"
    path.write_text(pathlib.Path(load_recipe("gdxray-handgun")["path"]).read_text())
    assert (
        detector_recipe(path).operating_point == detector_recipe("gdxray-handgun").operating_point
    )


GOOD = """
name = "{name}"
kind = "thing"

[train]
rotations = [0, 90]
object_size = "none"

[[looks]]
min_support = 3
upscale = 2

[join]
fuse = false

[calibration]
false_alarms_per_image = 0.5
ignore_ground_truth = true
"""


def _write(tmp_path, text, name="r"):
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace("{name}", name))
    return path


def test_toml_spellings(tmp_path):
    recipe = detector_recipe(_write(tmp_path, GOOD))
    assert recipe.train.object_size is None  # "none"
    assert recipe.train.rotations == (0.0, 90.0)  # a list of ints: floats in a tuple
    (look,) = recipe.operating_point.looks
    assert look.upscale == 2.0 and isinstance(look.upscale, float)
    assert recipe.max_overlap == 0.1  # the default
    assert recipe.operating_point.recipe == "r"


# (what the good recipe's text has, what it becomes, what the message then says)
BAD = [
    ('kind = "thing"', "kind = 3", "kind: expected a non-empty string"),
    ('name = "{name}"', 'name = "other"', "name: expected 'r' .the file's stem"),
    ('kind = "thing"', 'kind = "thing"\ncolour = 1', "colour: not a detector recipe key"),
    (
        'object_size = "none"',
        "object_size = 0",
        r"\[train\] TrainConfig.object_size: expected a finite number > 0",
    ),
    ('object_size = "none"', "objectsize = 1", r"\[train\] objectsize: not a TrainConfig field"),
    (
        "min_support = 3",
        "min_support = 0",
        r"\[\[looks\]\] 1 DetectConfig.min_support: expected an integer >= 1",
    ),
    ("min_support = 3", "threshold = 2.0", r"\[\[looks\]\] 1 threshold: calibrated on negatives"),
    (
        "min_support = 3",
        "angle_bandwidth = 0.2",
        r"\[\[looks\]\] 1 DetectConfig.angle_bandwidth: only used with rotation_voting",
    ),
    ("fuse = false", "fuse = 1", r"\[join\] fuse: expected true or false"),
    (
        "fuse = false",
        "fuse = true\nmerge_iou = 2.0",
        r"\[join\] OperatingPoint.merge_iou: expected a finite number in \[0, 1\]",
    ),
    ("fuse = false", "merge_iou = 0.1", r"\[join\] fuse: missing"),
    ("fuse = false", "fuse = false\nmerge = 0.1", r"\[join\] merge: not a key of \[join\]"),
    (
        "false_alarms_per_image = 0.5",
        "false_alarms_per_image = -1",
        r"\[calibration\] false_alarms_per_image: expected a finite number >= 0",
    ),
    ("false_alarms_per_image = 0.5", "", r"\[calibration\] false_alarms_per_image: missing"),
    (
        "ignore_ground_truth = true",
        'ignore_ground_truth = "yes"',
        r"\[calibration\] ignore_ground_truth: expected true or false",
    ),
    (
        "ignore_ground_truth = true",
        "ignore_ground_truth = true\nmax_overlap = 2",
        r"\[calibration\] max_overlap: expected a number in \[0, 1\]",
    ),
    ("[[looks]]\nmin_support = 3\nupscale = 2\n", "", "missing looks"),
    (
        "[[looks]]\nmin_support = 3\nupscale = 2\n",
        "[looks]\nmin_support = 3\n",
        r"looks: expected one or more \[\[looks\]\] tables",
    ),
]


@pytest.mark.parametrize("old, new, message", BAD)
def test_bad_recipes_name_the_file_and_key(tmp_path, old, new, message):
    assert old in GOOD
    path = _write(tmp_path, GOOD.replace(old, new))
    with pytest.raises(ValueError, match=f"^recipe r.toml: {message}"):
        detector_recipe(path)


def test_missing_tables_and_files(tmp_path):
    path = _write(tmp_path, GOOD.split("[join]")[0])
    with pytest.raises(ValueError, match="^recipe r.toml: missing join, calibration"):
        detector_recipe(path)
    with pytest.raises(ValueError, match="no recipe named 'gdxray-nothing'"):
        detector_recipe("gdxray-nothing")
    with pytest.raises(FileNotFoundError, match="no such file"):
        detector_recipe(tmp_path / "missing.toml")


def test_config_from_table():
    assert config_from_table(DetectConfig, {"scale_range": [0.5, 2.0]}) == DetectConfig(
        scale_range=(0.5, 2.0)
    )
    assert config_from_table(DetectConfig, {"aspect_bandwidth": "none"}) == DetectConfig()
    with pytest.raises(ValueError, match="^here: expected a table of DetectConfig fields"):
        config_from_table(DetectConfig, [1], "here")
    with pytest.raises(ValueError, match="^DetectConfig.keypoint_box_weight: expected"):
        config_from_table(DetectConfig, {"keypoint_box_weight": 2.0})
