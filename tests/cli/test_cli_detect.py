"""`xrayjax detect`: an upright-trained model boxes a turned object with
`--rotation-voting`; `--min-support` keeps only well-supported detections; a model trained
with `--optical-density` finds its object behind an absorber; `train --clutter-copies` adds
views of flat-background crops over the `--scenes`' background; a model trained with
`--object-size` finds a small object with `detect --upscale`; `train --contrast-threshold`
is the model's SIFT setting and `detect --keypoint-box` moves boxes linearly towards the
supporting keypoints."""

import json
import re

import cv2
import numpy as np
import pytest

from xrayjax.cli import main
from xrayjax.data import write_ground_truth
from xrayjax.detection import DetectConfig, TrainConfig, detect, load, save, train_aism
from xrayjax.evaluation import iou


def _elongated_crop(seed=0):
    rng = np.random.default_rng(seed)
    crop = np.full((120, 320), 225, np.uint8)
    cv2.fillPoly(
        crop, [np.array([[20, 40], [300, 25], [290, 95], [140, 100], [30, 80]], np.int32)], 60
    )
    for _ in range(25):
        x, y = int(rng.integers(40, 280)), int(rng.integers(40, 85))
        cv2.circle(crop, (x, y), int(rng.integers(3, 9)), int(rng.integers(100, 200)), -1)
    return cv2.GaussianBlur(crop, (3, 3), 0.8)


def _train_args(tmp_path, seed):
    """A folder with one crop, and the `train` arguments for a one-rotation model of it."""
    crops = tmp_path / "crops"
    crops.mkdir()
    crop = _elongated_crop(seed)
    cv2.imwrite(str(crops / "obj_0001.png"), crop)
    path = tmp_path / "model.npz"
    return (
        crop,
        path,
        ["train", "--object", "thing", str(crops), "--out", str(path), "--rotations", "0"],
    )


def _rejects(capsys, args, option, bad_values, message):
    """Each of `bad_values` after `option` ends `args` with an argparse usage error that
    names the option and says `message`."""
    for bad in bad_values:
        with pytest.raises(SystemExit):
            main([*args, option, bad])
        assert f"{option}: {message}" in capsys.readouterr().err


def test_rotation_voting_boxes_a_quarter_turned_object(tmp_path, capsys):
    crop = _elongated_crop()
    model = train_aism([crop], TrainConfig(rotations=(0.0,), codebook_size=150))
    path = tmp_path / "model.npz"
    save(path, model)
    turned = cv2.rotate(crop, cv2.ROTATE_90_CLOCKWISE)  # (320, 120): the object stands upright
    scene = np.full((500, 400), 225, np.uint8)
    scene[90:410, 140:260] = turned
    cv2.imwrite(str(tmp_path / "scene.png"), scene)
    # the object's true box, from its dark pixels in the scene (independent of the detector)
    ys, xs = np.nonzero(scene < 150)
    truth = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)
    image = str(tmp_path / "scene.png")
    assert main(["detect", image, "--model", str(path), "--rotation-voting"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["boxes"]) >= 1
    box = np.array(out["boxes"][0])
    assert float(iou(box, truth)) > 0.7
    # the box stands upright like the object (taller than wide)
    assert box[3] - box[1] > 1.8 * (box[2] - box[0])


def test_min_support_filters_by_distinct_keypoints(tmp_path, capsys):
    crop = _elongated_crop(1)
    model = train_aism([crop], TrainConfig(rotations=(0.0,), codebook_size=150))
    path = tmp_path / "model.npz"
    save(path, model)
    scene = np.full((300, 500), 225, np.uint8)
    scene[90:210, 90:410] = crop
    image = str(tmp_path / "scene.png")
    cv2.imwrite(image, scene)
    assert main(["detect", image, "--model", str(path), "--threshold", "0"]) == 0
    every = json.loads(capsys.readouterr().out)
    assert len(every["boxes"]) >= 1
    # No detection can have more distinct supporting keypoints than the image has keypoints.
    n = model.sift(scene).n_keypoints
    args = ["detect", image, "--model", str(path), "--threshold", "0", "--min-support"]
    assert main([*args, str(n + 1)]) == 0
    assert json.loads(capsys.readouterr().out) == {"boxes": [], "scores": []}
    # The object itself has many: it survives a floor of 10.
    assert main([*args, "10"]) == 0
    strict = json.loads(capsys.readouterr().out)
    assert strict["boxes"][0] == every["boxes"][0]
    _rejects(capsys, args[:-1], "--min-support", ("0", "-3", "two"), "expected an integer >= 1")


def test_optical_density_model_from_the_train_command(tmp_path, capsys):
    crop, path, train = _train_args(tmp_path, 2)
    assert main([*train, "--codebook-size", "120", "--optical-density"]) == 0
    capsys.readouterr()
    assert load(path).config.optical_density
    scene = np.full((300, 500), 225, np.uint8)
    scene[90:210, 90:410] = crop
    scene = np.round(scene * 0.3).astype(np.uint8)  # everything behind an absorber
    ys, xs = np.nonzero(scene < 0.3 * 150)
    truth = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)
    image = str(tmp_path / "scene.png")
    cv2.imwrite(image, scene)
    assert main(["detect", image, "--model", str(path), "--threshold", "0.5"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["boxes"]) >= 1
    assert float(iou(np.array(out["boxes"][0]), truth)) > 0.6


def test_train_clutter_copies_over_the_scenes_background(tmp_path, capsys):
    crops = tmp_path / "crops"
    crops.mkdir()
    cv2.imwrite(str(crops / "obj_0001.png"), _elongated_crop(3))
    # A GDXray-style series: one cluttered image whose ground-truth box holds another object.
    series = tmp_path / "X0001"
    series.mkdir()
    rng = np.random.default_rng(4)
    scene = np.full((300, 420), 215, np.uint8)
    for _ in range(150):
        x, y = int(rng.integers(0, 420)), int(rng.integers(0, 300))
        cv2.circle(scene, (x, y), int(rng.integers(4, 14)), int(rng.integers(60, 200)), -1)
    # The box is cut tightly from clutter (its border is not flat).
    scene[10:61, 10:91] = cv2.resize(rng.integers(40, 200, (6, 9)).astype(np.uint8), (81, 51))
    cv2.imwrite(str(series / "X0001_0001.png"), scene)
    write_ground_truth(series / "ground_truth.txt", {1: np.array([[10.0, 10.0, 90.0, 60.0]])})
    train = ["train", "--object", "thing", str(crops), "--rotations", "0", "--no-flip"]
    train += ["--codebook-size", "100", "--scenes", str(series)]
    plain, copied = tmp_path / "plain.npz", tmp_path / "copied.npz"
    assert main([*train, "--out", str(plain)]) == 0
    assert main([*train, "--out", str(copied), "--clutter-copies", "3"]) == 0
    capsys.readouterr()
    # The flat crop gives 1 + 3 views; the box cut from the scene one (no flat background).
    assert load(plain).n_views == 2 and load(copied).n_views == 2 + 3
    assert load(copied).config.clutter_copies == 3
    code = main(
        ["train", "--object", "thing", str(crops), "--out", str(plain), "--clutter-copies", "1"]
    )
    assert code == 2
    assert re.search("--clutter-copies: .* no --scenes", capsys.readouterr().err)
    train += ["--out", str(plain)]
    _rejects(capsys, train, "--clutter-copies", ("-1", "two"), "expected an integer >= 0")


def test_upscale_finds_a_small_object_trained_at_a_larger_size(tmp_path, capsys):
    crop, path, train = _train_args(tmp_path, 4)
    assert main([*train, "--codebook-size", "120", "--object-size", "160"]) == 0
    capsys.readouterr()
    assert load(path).object_size == pytest.approx(160.0, rel=0.02)
    # The object (280 pixels long in the crop) at a quarter size: 70 pixels, 140 at 2x.
    small = cv2.resize(crop, None, fx=0.25, fy=0.25, interpolation=cv2.INTER_AREA)
    scene = np.full((150, 200), 225, np.uint8)
    scene[50 : 50 + small.shape[0], 60 : 60 + small.shape[1]] = small
    ys, xs = np.nonzero(scene < 150)
    truth = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)
    image = str(tmp_path / "scene.png")
    cv2.imwrite(image, scene)
    detect = ["detect", image, "--model", str(path), "--threshold", "0.5"]
    assert main([*detect, "--upscale", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["boxes"]) >= 1
    assert float(iou(np.array(out["boxes"][0]), truth)) > 0.5
    assert max(out["boxes"][0]) <= 200  # in the scene's own pixels
    _rejects(
        capsys, detect, "--upscale", ("0.5", "two", "nan", "17"), "expected a number in [1, 16]"
    )
    _rejects(capsys, train, "--object-size", ("0", "-3", "big"), "expected a number in (0, 4096]")


def test_contrast_threshold_and_keypoint_box(tmp_path, capsys):
    crop, path, train = _train_args(tmp_path, 5)
    assert main([*train, "--codebook-size", "120", "--contrast-threshold", "0.08"]) == 0
    capsys.readouterr()
    model = load(path)
    assert model.config.contrast_threshold == 0.08
    scene = np.full((300, 500), 225, np.uint8)
    scene[90:210, 90:410] = crop
    # The model extracts what OpenCV's SIFT finds at that threshold (less the keypoints
    # below its smallest scale), fewer than at 0.04.
    smallest = model.config.min_keypoint_scale
    found = {
        t: sum(kp.size >= smallest for kp in cv2.SIFT_create(contrastThreshold=t).detect(scene))
        for t in (0.04, 0.08)
    }
    assert model.sift(scene).n_keypoints == found[0.08] < found[0.04]
    ys, xs = np.nonzero(scene < 150)
    truth = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)
    image = str(tmp_path / "scene.png")
    cv2.imwrite(image, scene)
    detect = ["detect", image, "--model", str(path), "--threshold", "0.5"]
    boxes = {}
    for w in ("0", "0.5", "1"):
        assert main([*detect, "--keypoint-box", w]) == 0
        boxes[w] = np.array(json.loads(capsys.readouterr().out)["boxes"])
    assert len(boxes["0"]) >= 1 and boxes["0"].shape == boxes["1"].shape
    assert float(iou(boxes["1"][0], truth)) > 0.5
    assert np.abs(boxes["1"] - boxes["0"]).max() > 1.0  # the extent differs from the mean box
    # The rule is linear in W: halfway is the mean of none and all the way (for the
    # object's box, which lies inside the image: boxes are clipped to it afterwards).
    np.testing.assert_allclose(boxes["0.5"][0], (boxes["0"][0] + boxes["1"][0]) / 2, atol=0.11)
    bad = ("1.5", "-0.1", "nan", "half")
    _rejects(capsys, detect, "--keypoint-box", bad, "expected a number in [0, 1]")
    bad = ("0", "-0.02", "low")
    _rejects(capsys, train, "--contrast-threshold", bad, "expected a number in (0, 1]")


def _small_object_scene(crop, factor, shape):
    """`crop` resized by `factor` on a flat background of `shape`, and its true box (from
    its dark pixels, independent of the detector)."""
    small = cv2.resize(crop, None, fx=factor, fy=factor, interpolation=cv2.INTER_AREA)
    scene = np.full(shape, 225, np.uint8)
    scene[50 : 50 + small.shape[0], 60 : 60 + small.shape[1]] = small
    ys, xs = np.nonzero(scene < 150)
    return scene, np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)


def test_model_at_a_chosen_size_without_a_working_scale_asks_for_upscale(tmp_path, capsys):
    """A model trained at `--object-size 160` that carries no detection settings finds
    nothing at DetectConfig's working scale on an image of its object at 70 px; `detect`
    refuses to guess (exit 2, one line naming --upscale) and finds it with the flag."""
    crop = _elongated_crop(4)
    model = train_aism([crop], TrainConfig(rotations=(0.0,), codebook_size=120, object_size=160.0))
    assert model.operating_point is None
    path = tmp_path / "model.npz"
    save(path, model)
    scene, truth = _small_object_scene(crop, 0.25, (300, 400))  # 280 px long -> 70 px
    assert len(detect(model, scene, DetectConfig(threshold=0.5)).boxes) == 0  # the failure
    image = str(tmp_path / "scene.png")
    cv2.imwrite(image, scene)
    detect_cli = ["detect", image, "--model", str(path), "--threshold", "0.5"]
    assert main(detect_cli) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("xrayjax detect: error: --upscale: ")
    assert "trained at object size 160 px (train --object-size) and carries no working" in err[0]
    assert main([*detect_cli, "--upscale", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["boxes"]) >= 1 and float(iou(np.array(out["boxes"][0]), truth)) > 0.5
    # --max-side alone also states the working scale: no refusal.
    assert main([*detect_cli, "--max-side", "800"]) == 0
    capsys.readouterr()


def test_model_in_its_crops_own_pixels_detects_on_the_image_own_pixels(tmp_path, capsys):
    """A model trained at the crops' own pixels (`object_size` none) without detection
    settings is used on the image's own pixels, not shrunk to DetectConfig's 800 px: the
    result of `detect` with `max_side=None`, with a note saying so."""
    crop = _elongated_crop(5)
    model = train_aism([crop], TrainConfig(rotations=(0.0,), codebook_size=120, object_size=None))
    path = tmp_path / "model.npz"
    save(path, model)
    scene, truth = _small_object_scene(crop, 1.0, (1000, 2000))  # shrunk 2.5x at 800 px
    image = str(tmp_path / "scene.png")
    cv2.imwrite(image, scene)
    assert main(["detect", image, "--model", str(path), "--threshold", "0.5"]) == 0
    captured = capsys.readouterr()
    expected = detect(model, scene, DetectConfig(threshold=0.5, max_side=None))
    out = json.loads(captured.out)
    assert out["boxes"] == [[round(float(v), 1) for v in b] for b in expected.boxes]
    assert float(iou(np.array(out["boxes"][0]), truth)) > 0.5
    shrunk = detect(model, scene, DetectConfig(threshold=0.5))  # the old default's answer
    assert [list(b) for b in np.round(shrunk.boxes, 1)] != out["boxes"]
    assert "trained in its crops' own pixels (object size none)" in captured.err
    assert "detecting on the image's own pixels" in captured.err
