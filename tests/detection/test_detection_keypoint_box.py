"""The keypoint-extent box of a mode (`keypoint_box`, `DetectConfig.keypoint_box_weight`),
against hand computation and brute force."""

import cv2
import numpy as np
import pytest

from xrayjax.detection import DetectConfig, TrainConfig, detect, keypoint_box, train_aism


def brute_force(box, positions, scales, weight, min_keypoints=3):
    """One keypoint at a time: the grown extent of those inside `box`, blended."""
    x1 = y1 = np.inf
    x2 = y2 = -np.inf
    n = 0
    for (x, y), s in zip(positions, scales, strict=True):
        if box[0] <= x <= box[2] and box[1] <= y <= box[3]:
            n += 1
            x1, y1 = min(x1, x - s), min(y1, y - s)
            x2, y2 = max(x2, x + s), max(y2, y + s)
    if weight == 0 or n < min_keypoints:
        return np.asarray(box, float)
    return [(1 - weight) * b + weight * e for b, e in zip(box, (x1, y1, x2, y2), strict=True)]


def test_keypoint_box_hand_computed_thin_object():
    # A square box whose keypoints lie in a thin upright band (a thin object): the box
    # narrows towards the band; the keypoint outside the box is not used.
    box = np.array([0.0, 0.0, 100.0, 100.0])
    pos = np.array([[40.0, 10.0], [60.0, 50.0], [50.0, 90.0], [150.0, 50.0]])
    sc = np.array([2.0, 3.0, 1.0, 5.0])
    # Extent of the three inside: x 38..63, y 8..91.
    np.testing.assert_allclose(keypoint_box(box, pos, sc, 1.0), [38.0, 8.0, 63.0, 91.0])
    np.testing.assert_allclose(keypoint_box(box, pos, sc, 0.5), [19.0, 4.0, 81.5, 95.5])
    np.testing.assert_allclose(keypoint_box(box, pos, sc, 0.0), box)
    # Only two keypoints inside: too few, the box is kept.
    np.testing.assert_allclose(keypoint_box(box, pos[1:], sc[1:], 0.5), box)
    np.testing.assert_allclose(
        keypoint_box(box, pos[1:], sc[1:], 0.5, min_keypoints=2), [24.5, 23.5, 81.5, 95.5]
    )


@pytest.mark.parametrize("seed", range(5))
def test_keypoint_box_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    box = np.sort(rng.uniform(0, 200, 4).reshape(2, 2), axis=0).T.reshape(-1)[[0, 2, 1, 3]]
    pos = rng.uniform(-20, 220, (int(rng.integers(0, 40)), 2))
    sc = rng.uniform(1, 12, pos.shape[0])
    for weight in (0.0, 0.35, 1.0):
        np.testing.assert_allclose(
            keypoint_box(box, pos, sc, weight), brute_force(box, pos, sc, weight), rtol=1e-12
        )


def test_keypoint_box_errors():
    box = np.array([0.0, 0.0, 10.0, 10.0])
    pos, sc = np.zeros((3, 2)), np.ones(3)
    with pytest.raises(ValueError, match="weight"):
        keypoint_box(box, pos, sc, 1.5)
    with pytest.raises(ValueError, match="box"):
        keypoint_box(box[:3], pos, sc, 0.5)
    with pytest.raises(ValueError, match="positions, scales"):
        keypoint_box(box, pos, sc[:2], 0.5)
    with pytest.raises(ValueError, match="min_keypoints"):
        keypoint_box(box, pos, sc, 0.5, min_keypoints=0)


def textured_bar(seed, shape=(90, 240)):
    """A dark elongated bar with bright blobs on a flat background."""
    rng = np.random.default_rng(seed)
    img = np.full(shape, 225, np.uint8)
    h, w = shape
    cv2.rectangle(img, (20, 20), (w - 21, h - 21), 60, -1)
    for _ in range(30):
        x, y = int(rng.integers(25, w - 25)), int(rng.integers(25, h - 25))
        cv2.circle(img, (x, y), int(rng.integers(3, 8)), int(rng.integers(120, 210)), -1)
    return cv2.GaussianBlur(img, (3, 3), 0.8)


def test_detect_keypoint_box_weight_blends_with_supporting_keypoints():
    crop = textured_bar(3)
    model = train_aism([crop], TrainConfig(object_size=None, codebook_size=120, max_occurrences=16))
    scene = np.full((420, 560), 225, np.uint8)
    scene[150 : 150 + crop.shape[0], 160 : 160 + crop.shape[1]] = crop
    big = cv2.resize(scene, None, fx=2.0, fy=2.0, interpolation=cv2.INTER_LINEAR)
    base = DetectConfig(threshold=0.5, max_side=560, rotation_voting=True)
    plain = detect(model, big, base)
    assert plain.boxes.shape[0] >= 1
    for weight in (0.35, 1.0):
        got = detect(model, big, DetectConfig(**{**base.__dict__, "keypoint_box_weight": weight}))
        assert got.boxes.shape == plain.boxes.shape  # merging uses the unrefined boxes
        np.testing.assert_allclose(got.scores, plain.scores)
        for k in range(got.boxes.shape[0]):
            # Brute force from the detection's own supporting keypoints (image pixels:
            # positions and scales shrink with the image, so the blend is the same).
            f = plain.features_of(k)
            want = brute_force(plain.boxes[k], f.positions, f.scales, weight)
            np.testing.assert_allclose(got.boxes[k], want, rtol=1e-5, atol=1e-3)
        assert not np.allclose(got.boxes[0], plain.boxes[0])
    with pytest.raises(ValueError, match="keypoint_box_weight"):
        detect(model, big, DetectConfig(keypoint_box_weight=-0.1))
