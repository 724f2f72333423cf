"""The working image (`working_image`, `DetectConfig.upscale`): the resize against OpenCV,
and a small object found by an enlarged working image with boxes in the image's pixels."""

import dataclasses

import cv2
import numpy as np
import pytest
from test_detection_aism import paste, textured_object

from xrayjax.detection import DetectConfig, TrainConfig, detect, train_aism, working_image
from xrayjax.evaluation import iou


@pytest.fixture(scope="module")
def model_at_100():
    """A model of one object, trained at a longer side of 100 pixels."""
    crop, box = textured_object(1)
    config = TrainConfig(object_size=100.0, rotations=(0.0,), codebook_size=120)
    return train_aism([crop], config), crop, box


def test_working_image_shrinks_then_enlarges_as_opencv():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (60, 100), dtype=np.uint8)
    got, factor = working_image(image, 50, 3.0)
    half = cv2.resize(image, (50, 30), interpolation=cv2.INTER_AREA)
    want = cv2.resize(half, (150, 90), interpolation=cv2.INTER_CUBIC)
    assert factor == pytest.approx(1.5)
    np.testing.assert_array_equal(got, want)
    # Without a shrink, only the enlargement; with upscale 1, the image itself.
    got, factor = working_image(image, None, 2.0)
    assert got.shape == (120, 200) and factor == pytest.approx(2.0)
    got, factor = working_image(image, None)
    assert got is image and factor == 1.0


@pytest.mark.parametrize("bad", [0.5, 0.0, -2.0, float("nan"), float("inf")])
def test_working_image_rejects_a_factor_below_one(bad, model_at_100):
    with pytest.raises(ValueError, match="upscale: expected a finite factor >= 1"):
        working_image(np.zeros((10, 10), np.uint8), None, bad)
    with pytest.raises(ValueError, match="DetectConfig.upscale: expected a finite number >= 1"):
        detect(model_at_100[0], np.zeros((10, 10), np.uint8), DetectConfig(upscale=bad))


def test_enlarged_working_image_finds_a_small_object_in_image_pixels(model_at_100):
    model, crop, box = model_at_100
    side = float(max(box[2] - box[0], box[3] - box[1]))
    # The object in the scene is 50 pixels long: at 2x it has the model's size.
    scale = 50.0 / side
    scene, truth = paste(crop, box, (200, 260), (90, 70), scale)
    config = DetectConfig(threshold=0.5, max_side=None)
    # At its own resolution the object has a handful of keypoints: nothing passes.
    assert detect(model, scene, config).boxes.shape[0] == 0
    dets = detect(model, scene, dataclasses.replace(config, upscale=2.0))
    assert dets.boxes.shape[0] >= 1
    assert float(iou(dets.boxes[0], truth)) > 0.6
    assert dets.scales[0] == pytest.approx(1.0, rel=0.2)  # working pixels, model scale
    # Keypoints and votes are reported in the scene's own pixels.
    assert dets.features.positions[:, 0].max() < scene.shape[1]
    centre = 0.5 * (truth[:2] + truth[2:])
    votes = np.asarray(dets.votes.points)[dets.support[0], :2]
    assert np.linalg.norm(np.median(votes, axis=0) - centre) < 0.2 * 50.0
