"""`xrayjax train` writes the model's operating point (a recipe's looks and join, or the
flags' one look, each threshold calibrated on --negatives) and `xrayjax detect` with no
flags uses it; flags override it; a model without one gets a note saying why and what to do."""

import dataclasses
import json
import re

import cv2
import numpy as np
import pytest

from xrayjax.cli import main
from xrayjax.data import write_ground_truth
from xrayjax.detection import (
    DetectConfig,
    OperatingPoint,
    calibrate_looks,
    detect,
    detect_looks,
    load,
    model_header,
    save,
    threshold_from_negatives,
)


def _blobs(seed, shape=(200, 260), n=60):
    rng = np.random.default_rng(seed)
    img = np.full(shape, 210, np.uint8)
    for _ in range(n):
        x, y = int(rng.integers(0, shape[1])), int(rng.integers(0, shape[0]))
        if rng.uniform() < 0.5:
            cv2.circle(img, (x, y), int(rng.integers(3, 12)), int(rng.integers(0, 200)), -1)
        else:
            cv2.rectangle(img, (x, y), (x + 14, y + 6), int(rng.integers(0, 200)), -1)
    return cv2.GaussianBlur(img, (3, 3), 0.8)


@pytest.fixture
def files(tmp_path):
    """A crop folder, a scene with the object over clutter, and two negative images."""
    crop = _blobs(1, (120, 150), 25)
    crop[:6], crop[-6:], crop[:, :6], crop[:, -6:] = 225, 225, 225, 225
    (tmp_path / "crops").mkdir()
    cv2.imwrite(str(tmp_path / "crops" / "obj_0001.png"), crop)
    scene = _blobs(7, (260, 320), 40)
    scene[60:180, 90:240] = crop
    cv2.imwrite(str(tmp_path / "scene.png"), scene)
    negatives = []
    for s in (2, 3):
        negatives.append(tmp_path / f"neg_{s}.png")
        cv2.imwrite(str(negatives[-1]), _blobs(s))
    return tmp_path, scene, negatives


TRAIN = ["--rotations", "0", "--no-flip", "--codebook-size", "120", "--object-size", "150"]


def _detect(capsys, *args):
    capsys.readouterr()
    assert main(["detect", *map(str, args)]) == 0
    captured = capsys.readouterr()
    return json.loads(captured.out), captured.err


def _rounded(boxes, scores):
    return {
        "boxes": [[round(float(v), 1) for v in b] for b in boxes],
        "scores": [round(float(s), 4) for s in scores],
    }


def test_flags_train_one_calibrated_look(files, capsys):
    tmp, scene, negatives = files
    out = tmp / "m.npz"
    args = ["train", "--object", "thing", tmp / "crops", "--out", out, *TRAIN]
    args += ["--negatives", *negatives, "--false-alarms-per-image", "0.5"]
    assert main([*map(str, args), "--min-support", "2", "--max-side", "400"]) == 0
    summary = json.loads(capsys.readouterr().out)
    model = load(out)
    look = DetectConfig(min_support=2, max_side=400)
    images = [cv2.imread(str(n), cv2.IMREAD_UNCHANGED) for n in negatives]
    want = threshold_from_negatives(model, images, look, 0.5)
    assert model.operating_point == OperatingPoint((want,), false_alarms_per_image=0.5)
    assert summary["operating_point"]["looks"] == 1
    assert summary["operating_point"]["recipe"] is None
    # detect with no flags: the stored look at its calibrated threshold.
    got, err = _detect(capsys, tmp / "scene.png", "--model", out)
    d = detect(model, scene, want)
    assert got == _rounded(d.boxes, d.scores) and err == ""
    assert len(got["boxes"]) >= 1
    # A flag overrides that setting of the stored look.
    got, _ = _detect(capsys, tmp / "scene.png", "--model", out, "--threshold", "0")
    d = detect(model, scene, dataclasses.replace(want, threshold=0.0))
    assert got == _rounded(d.boxes, d.scores)


RECIPE = """
name = "blob-thing"
kind = "thing"

[train]
rotations = [0.0]
flip = false
codebook_size = 120
object_size = 150.0

[[looks]]
min_support = 3
keypoint_box_weight = 0.5

[[looks]]
rotation_voting = true
min_support = 1

[join]
fuse = true

[calibration]
false_alarms_per_image = 1.0
ignore_ground_truth = true
negatives = "clutter images"
"""


def test_recipe_trains_calibrates_and_detect_reproduces_it(files, capsys, monkeypatch):
    tmp, scene, negatives = files
    (tmp / "recipes").mkdir()
    (tmp / "recipes" / "blob-thing.toml").write_text(RECIPE)
    monkeypatch.setenv("XRAYJAX_RECIPES", str(tmp / "recipes"))
    # Negatives in a series folder whose ground truth holds the target: ignored there.
    series = tmp / "N0001"
    series.mkdir()
    cv2.imwrite(str(series / "N0001_0001.png"), scene)
    box = np.array([[90.0, 60.0, 239.0, 179.0]])
    write_ground_truth(series / "ground_truth.txt", {1: box})
    out = tmp / "m.npz"
    args = ["train", "--recipe", "blob-thing", tmp / "crops", "--out", out]
    assert main([*map(str, args), "--negatives", str(series), *map(str, negatives)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["object"] == "thing"
    model = load(out)
    point = model.operating_point
    assert point.recipe == "blob-thing" and point.fuse and len(point.looks) == 2
    assert point.false_alarms_per_image == 1.0
    assert model.config.codebook_size <= 120 and model.config.object_size == 150.0
    images = [scene] + [cv2.imread(str(n), cv2.IMREAD_UNCHANGED) for n in negatives]
    ignore = [box, np.zeros((0, 4)), np.zeros((0, 4))]
    looks = (
        DetectConfig(min_support=3, keypoint_box_weight=0.5),
        DetectConfig(rotation_voting=True),
    )
    base = dataclasses.replace(point, looks=looks)  # the recipe's, before calibration
    want = calibrate_looks(model, images, base, 1.0, ignore)
    assert point == want
    got, err = _detect(capsys, tmp / "scene.png", "--model", out)
    j = detect_looks(model, scene)
    assert got == _rounded(j.boxes, j.scores) and err == ""
    assert len(got["boxes"]) >= 1
    # Flags override every look.
    got, _ = _detect(capsys, tmp / "scene.png", "--model", out, "--min-support", "500")
    assert got == {"boxes": [], "scores": []}
    # --no-ignore-ground-truth: the target in the series image counts as a false alarm.
    other = tmp / "n.npz"
    args = [*args[:-1], other, "--negatives", series, "--no-ignore-ground-truth"]
    assert main([*map(str, args)]) == 0
    counted = load(other).operating_point
    assert counted.thresholds == calibrate_looks(model, [scene], base, 1.0).thresholds
    assert counted.thresholds != calibrate_looks(model, [scene], base, 1.0, [box]).thresholds


def test_scene_crops_and_background(files, capsys):
    tmp, scene, _ = files
    series = tmp / "S0001"
    series.mkdir()
    cv2.imwrite(str(series / "S0001_0001.png"), scene)
    cv2.imwrite(str(series / "S0001_0002.png"), _blobs(9, (260, 320)))  # no ground truth
    write_ground_truth(series / "ground_truth.txt", {1: np.array([[90.0, 60.0, 239.0, 179.0]])})
    base = ["train", "--object", "thing", str(tmp / "crops"), "--out", str(tmp / "m.npz"), *TRAIN]
    counts = {}
    for option in ("--scenes", "--scene-crops", "--scene-background"):
        assert main([*base, option, str(series)]) == 0
        s = json.loads(capsys.readouterr().out)
        counts[option] = (s["crops"], s["negatives"])
        assert "operating_point" not in s  # no --negatives, no detection flag: none stored
    assert counts == {"--scenes": (2, 1), "--scene-crops": (2, 0), "--scene-background": (1, 1)}
    assert model_header(tmp / "m.npz")["operating_point"] is None


def test_train_errors(files, capsys, monkeypatch):
    tmp, _, negatives = files
    (tmp / "recipes").mkdir()
    (tmp / "recipes" / "blob-thing.toml").write_text(RECIPE)
    monkeypatch.setenv("XRAYJAX_RECIPES", str(tmp / "recipes"))
    base = ["train", str(tmp / "crops"), "--out", str(tmp / "m.npz")]
    neg = ["--negatives", *map(str, negatives)]
    cases = [
        ([], "--object: name the target"),
        (["--recipe", "blob-thing"], "--negatives: the recipe blob-thing calibrates"),
        (["--recipe", "blob-thing", "--object", "knife", *neg], "--object 'knife': the recipe"),
        (["--object", "thing", *neg], "--false-alarms-per-image: needed with --negatives"),
        (["--object", "thing", *neg, "--threshold", "2"], "--threshold: the thresholds are"),
    ]
    cases += [
        (["--recipe", "nothing"], "--recipe: no recipe named 'nothing'"),
        (
            ["--object", "t", "--negatives", str(tmp / "no.png"), "--false-alarms-per-image", "1"],
            "--negatives: .* does not exist",
        ),
    ]
    for extra, message in cases:
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err
        assert re.search(message, err) and len(err.strip().splitlines()) == 1, err
    with pytest.raises(SystemExit):
        main([*base, "--object", "thing", "--false-alarms-per-image", "-1"])
    assert "--false-alarms-per-image: expected a number >= 0" in capsys.readouterr().err


def _rewrite(path, out, **changes):
    data = dict(np.load(path))
    meta = json.loads(str(data["meta"]))
    meta.update(changes)
    data["meta"] = np.array(json.dumps(meta))
    np.savez(out, **data)


def test_models_without_an_operating_point(files, capsys):
    tmp, scene, _ = files
    out = tmp / "m.npz"
    assert main(["train", "--object", "thing", str(tmp / "crops"), "--out", str(out), *TRAIN]) == 0
    model = load(out)
    assert model.operating_point is None
    d = detect(model, scene, DetectConfig())
    # Trained at --object-size 150, it carries no working scale: --upscale must say it.
    assert main(["detect", str(tmp / "scene.png"), "--model", str(out)]) == 2
    assert "--upscale: " in capsys.readouterr().err
    got, err = _detect(capsys, tmp / "scene.png", "--model", out, "--upscale", "1")
    assert got == _rounded(d.boxes, d.scores)
    assert "carries no operating point (it was trained without --recipe or --negatives)" in err
    assert "xrayjax train --recipe" in err
    # A model file of format version 2 (before models carried one): said so.
    save(tmp / "plain.npz", model)
    _rewrite(tmp / "plain.npz", tmp / "v2.npz", version=2)
    got, err = _detect(capsys, tmp / "scene.png", "--model", tmp / "v2.npz", "--upscale", "1")
    assert got == _rounded(d.boxes, d.scores)
    assert "it is a model of format version 2, before models carried one" in err
    # With flags there is nothing to note.
    got, err = _detect(
        capsys, tmp / "scene.png", "--model", tmp / "v2.npz", "--threshold", "0", "--upscale", "1"
    )
    assert err == ""
    d = detect(model, scene, DetectConfig(threshold=0.0))
    assert got == _rounded(d.boxes, d.scores)
