"""The GDXray protocol's detectors from the command line: `xrayjax train --recipe
gdxray-handgun` (and `gdxray-razor_blade`) on one fold's training data and calibration scene,
then `xrayjax detect IMAGE --model m.npz` with no flags, gives the boxes and scores that
paper_repro/aism_gdxray.py's own functions give for that fold's models at the aim's
operating point (its --small run's crops). The protocol's settings as its recipes give them
are checked without GDXray."""

import dataclasses
import json

import cv2
import numpy as np
import pytest

from xrayjax.cli import main
from xrayjax.data import GDXray
from xrayjax.detection import DetectConfig, load


def test_protocol_settings_from_the_recipes(aism_gdxray):
    """The settings the script's tables use, as the recipes give them."""
    settings = aism_gdxray.protocol_settings()
    hand, razor = settings["handgun"], settings["razor"]
    assert (hand.main, razor.main) == ("rotation", "scale")
    assert hand.configs == {
        "rotation": DetectConfig(rotation_voting=True, keypoint_box_weight=0.35, min_support=4),
        "scale": DetectConfig(min_support=4),
        "second": DetectConfig(min_support=8),
        "third": DetectConfig(rotation_voting=True, keypoint_box_weight=0.35, min_support=3),
    }
    assert razor.configs == {
        "rotation": DetectConfig(upscale=2.0, rotation_voting=True, min_support=9),
        "scale": DetectConfig(upscale=2.0, keypoint_box_weight=0.55, min_support=9),
        "second": DetectConfig(upscale=2.0, rotation_voting=True, min_support=9),
    }
    assert hand.looks == ("rotation", "second", "third") and razor.looks == ("scale", "second")
    assert hand.crop_angles == {"rotation": (0.0,), "scale": (0.0, 45.0)}
    assert (hand.rate, razor.rate, hand.aim_rate, razor.aim_rate) == (0.2, 0.2, 1.0, 0.5)
    assert (hand.fuse, razor.fuse) == (True, False)
    assert hand.join_iou == razor.join_iou == DetectConfig().merge_iou
    # A recipe of the other kind replaces the default of its own.
    path = aism_gdxray.RECIPES["razor"]
    again = aism_gdxray.protocol_settings([path])
    assert again["razor"].configs == razor.configs


def test_protocol_settings_errors(aism_gdxray, tmp_path):
    text = (aism_gdxray.RESULTS.parent.parent / "recipes" / "gdxray-handgun.toml").read_text()
    bad = tmp_path / "bad-handgun.toml"
    bad.write_text(
        text.replace('name = "gdxray-handgun"', 'name = "bad-handgun"').replace(
            "look = { rotation_voting = false, min_support = 4 }",
            "look = { rotation_voting = true, min_support = 4 }",
        )
    )
    with pytest.raises(ValueError, match="other_voting\\] look: expected the other voting"):
        aism_gdxray.protocol_settings([bad])
    bad.write_text(
        text.replace('name = "gdxray-handgun"', 'name = "bad-handgun"').replace(
            'kind = "handgun"', 'kind = "knife"'
        )
    )
    with pytest.raises(ValueError, match="kind 'knife': expected one of handgun, razor_blade"):
        aism_gdxray.protocol_settings([bad])


def _link(folder, files):
    """A folder holding links to `files` (GDXray stays where it is)."""
    folder.mkdir(parents=True)
    for f in files:
        (folder / f.name).symlink_to(f)
    return folder


def _series(tmp_path, data, series, k):
    """A series folder with the one image of the protocol and the series' ground truth."""
    path = data.series_path(series)
    return _link(tmp_path / series, [data.image_path(series, k), path / "ground_truth.txt"])


def _crops(tmp_path, data, series, every=8):
    """The protocol's --small training crops of a series: even-numbered, every eighth."""
    nums = [k for k in data.image_numbers(series) if k % 2 == 0][::every]
    return _link(tmp_path / f"{series}_train", [data.image_path(series, k) for k in nums])


def _cli_detections(capsys, image, model):
    capsys.readouterr()
    assert main(["detect", str(image), "--model", str(model)]) == 0
    captured = capsys.readouterr()
    assert captured.err == ""
    return json.loads(captured.out)


def _rounded(boxes, scores):
    return {
        "boxes": [[round(float(v), 1) for v in b] for b in boxes],
        "scores": [round(float(s), 4) for s in scores],
    }


def _same_model(a, b):
    for name in ("codebook", "entry_weights", "occurrence_boxes", "occurrence_counts"):
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)))
    assert a.config == b.config and a.object_size == b.object_size


@pytest.mark.slow
@pytest.mark.gdxray
def test_handgun_recipe_from_the_command_line(aism_gdxray, gdxray_root, tmp_path, capsys):
    ag = aism_gdxray
    data = GDXray(gdxray_root)
    images = ag.load_data(data, small=True)
    hand = ag.protocol_settings()["handgun"]
    fold = "B0009"
    bags = list(images.scenes)
    calibration, negatives = ag.folds(bags)
    assert calibration[fold] == "B0011" and negatives[fold] == ["B0014", "B0016", "B0017"]
    scenes = {s: _series(tmp_path, data, s, k) for s, k in ag.PISTOL_SCENES.items()}
    # The CLI: the revolver crops, the pistols of the four other scenes, the training
    # negatives' backgrounds, calibrated on the calibration scene (its pistol ignored).
    out = tmp_path / "handgun.npz"
    args = ["train", "--recipe", "gdxray-handgun"]
    args += [str(_crops(tmp_path, data, "B0049")), str(_crops(tmp_path, data, "B0079"))]
    args += ["--scene-crops", *(str(scenes[s]) for s in bags if s != fold)]
    args += ["--scene-background", *(str(scenes[s]) for s in negatives[fold])]
    args += ["--negatives", str(scenes[calibration[fold]]), "--out", str(out)]
    assert main(args) == 0
    capsys.readouterr()
    # The script: the fold's main model, its aim thresholds, its looks joined.
    models = ag.handgun_models(images, hand, fold, votings=(hand.main,))
    thresholds = ag.aim_thresholds_of(models, images, hand, fold, ignore_pistols=True)
    image, _ = images.scenes[fold]
    found = ag.look_detections(models, hand, image, np.zeros((0, 4)))
    boxes, scores = ag.joined(found, hand, thresholds)
    model = load(out)
    _same_model(model, models[hand.main])
    point = model.operating_point
    assert point.recipe == "gdxray-handgun" and point.fuse
    assert point.thresholds == tuple(thresholds[look] for look in hand.looks)
    assert point.looks == tuple(
        dataclasses.replace(hand.configs[look], threshold=thresholds[look]) for look in hand.looks
    )
    # The fold's own scene (its pistol), read where GDXray is.
    got = _cli_detections(capsys, data.image_path(fold, ag.PISTOL_SCENES[fold]), out)
    assert got == _rounded(boxes, scores)
    # A held-out revolver composited into the fold's bag (written to the test's own folder).
    bag, pistol = images.scenes[fold]
    placed = ag.composite(bag, images.revolver_test[0], 190.0, np.random.default_rng(0), pistol)
    assert placed is not None
    path = tmp_path / "composite.png"
    cv2.imwrite(str(path), placed[0])
    found = ag.look_detections(models, hand, placed[0], np.zeros((0, 4)))
    got = _cli_detections(capsys, path, out)
    assert len(got["boxes"]) >= 1
    assert got == _rounded(*ag.joined(found, hand, thresholds))


@pytest.mark.slow
@pytest.mark.gdxray
def test_razor_blade_recipe_from_the_command_line(aism_gdxray, gdxray_root, tmp_path, capsys):
    ag = aism_gdxray
    data = GDXray(gdxray_root)
    images = ag.load_data(data, small=True)
    razor = ag.protocol_settings()["razor"]
    fold = "B0014"  # its calibrated threshold of the main look is above 0 in the quick run
    bags = list(images.scenes)
    calibration, negatives = ag.folds(bags)
    scenes = {s: _series(tmp_path, data, s, k) for s, k in ag.PISTOL_SCENES.items()}
    out = tmp_path / "razor.npz"
    args = ["train", "--recipe", "gdxray-razor_blade"]
    args += [str(_crops(tmp_path, data, "B0051")), str(_crops(tmp_path, data, "B0081"))]
    args += ["--scene-background", *(str(scenes[s]) for s in negatives[fold])]
    args += ["--negatives", str(scenes[calibration[fold]]), "--out", str(out)]
    assert main(args) == 0
    capsys.readouterr()
    models = ag.razor_models(images, razor, fold)
    thresholds = ag.aim_thresholds_of(models, images, razor, fold, ignore_pistols=False)
    # A held-out blade composited into the fold's bag (written to the test's own folder).
    bag, pistol = images.scenes[fold]
    placed = ag.composite(bag, images.razor_test[0], 80.0, np.random.default_rng(0), pistol)
    assert placed is not None
    image, _ = placed
    path = tmp_path / "composite.png"
    cv2.imwrite(str(path), image)
    found = ag.look_detections(models, razor, image, np.zeros((0, 4)))
    boxes, scores = ag.joined(found, razor, thresholds)
    model = load(out)
    _same_model(model, models[razor.main])
    point = model.operating_point
    assert point.recipe == "gdxray-razor_blade" and not point.fuse
    assert point.thresholds == tuple(thresholds[look] for look in razor.looks)
    got = _cli_detections(capsys, path, out)
    assert len(got["boxes"]) >= 1
    assert got == _rounded(boxes, scores)
