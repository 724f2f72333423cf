"""SIFT on the optical density (`optical_density8`, `TrainConfig.optical_density`): closed
form, invariance of the keypoints to a uniform absorber in front of the object, and a
detector trained on it finding the object behind such an absorber."""

import dataclasses

import numpy as np
import pytest
from test_detection_aism import BACKGROUND, paste, textured_object

from xrayjax.detection import (
    DetectConfig,
    TrainConfig,
    detect,
    load,
    optical_density8,
    save,
    train_aism,
)
from xrayjax.evaluation import iou


def test_optical_density8_hand_computed():
    gray = np.array([[255, 0, 127, 15]], np.uint8)
    # -ln((g + 1) / 256) * 255 / ln 256: 0; 255; 255 / 8 = 31.9; 255 / 2 = 127.5 (to even).
    np.testing.assert_array_equal(optical_density8(gray), [[0, 255, 32, 128]])
    # 16-bit and float inputs go through `to_gray8` first.
    np.testing.assert_array_equal(
        optical_density8(gray.astype(np.uint16) * 257), [[0, 255, 32, 128]]
    )


def _matched_share(a, b, tol=1.0):
    """Share of the keypoints of `a` with a keypoint of `b` within `tol` pixels."""
    if a.n_keypoints == 0 or b.n_keypoints == 0:
        return 0.0
    d = np.linalg.norm(a.positions[:, None] - b.positions[None], axis=2)
    return float((d.min(axis=1) < tol).mean())


@pytest.mark.parametrize("transmission", [0.5, 0.25])
def test_density_keypoints_survive_a_uniform_absorber(transmission):
    crop, _ = textured_object(3, (200, 260))
    behind = np.round(crop * transmission).astype(np.uint8)  # gray times the transmission
    gray, density = TrainConfig(), TrainConfig(optical_density=True)
    # In optical density the absorber only adds a constant: the keypoints stay.
    assert _matched_share(density.sift(crop), density.sift(behind)) > 0.9
    if transmission <= 0.25:
        # In gray levels the edges lose contrast and most keypoints are gone.
        assert _matched_share(gray.sift(crop), gray.sift(behind)) < 0.5


def test_density_model_finds_the_object_behind_an_absorber(tmp_path):
    crop, box = textured_object(1)
    config = TrainConfig(
        object_size=None,
        rotations=(0.0,),
        codebook_size=120,
        max_occurrences=16,
        optical_density=True,
    )
    model = train_aism([crop], config)
    path = tmp_path / "density.npz"
    save(path, model)
    model = load(path)
    assert model.config.optical_density  # kept in the model file
    scene, true_box = paste(crop, box, (420, 520), (150, 120))
    scene = np.round(scene * 0.3).astype(np.uint8)  # the whole scene behind an absorber
    assert scene.max() < 0.35 * BACKGROUND
    dets = detect(model, scene, DetectConfig(threshold=0.5, max_side=None))
    assert dets.boxes.shape[0] >= 1
    assert float(iou(dets.boxes[0], true_box)) > 0.6
    # The same model without the density transform does not see the dimmed object as well.
    plain = dataclasses.replace(
        model, config=dataclasses.replace(model.config, optical_density=False)
    )
    weak = detect(plain, scene, DetectConfig(threshold=0.0, max_side=None))
    assert weak.scores.size == 0 or weak.scores[0] < dets.scores[0]
