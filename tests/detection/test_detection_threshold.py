"""Score threshold from false alarms on negative images and the dominant-aspect box of a
mode, against brute force."""

import dataclasses

import cv2
import numpy as np
import pytest

from xrayjax.detection import (
    DetectConfig,
    TrainConfig,
    detect,
    dominant_box,
    false_alarm_threshold,
    threshold_from_negatives,
    train_aism,
)


def brute_force_threshold(scores, rate):
    """The smallest candidate threshold (0, every score, the float just above every score)
    that keeps at most floor(rate * images) of the pooled scores."""
    pooled = np.concatenate([np.asarray(s, float) for s in scores])
    allowed = int(np.floor(rate * len(scores) + 1e-9))
    candidates = [0.0] + [c for s in pooled for c in (s, np.nextafter(s, np.inf))]
    return min(c for c in candidates if c >= 0 and np.sum(pooled >= c) <= allowed)


@pytest.mark.parametrize("seed", range(6))
def test_false_alarm_threshold_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 8))
    # Rounded scores so that ties occur; some images have no detection.
    scores = [np.round(rng.uniform(0, 3, int(rng.integers(0, 5))), 1) for _ in range(n)]
    for rate in (0.0, 0.2, 0.5, 1.0, 2.5):
        t = false_alarm_threshold(scores, rate)
        assert t == brute_force_threshold(scores, rate)
        pooled = np.concatenate(scores)
        assert np.sum(pooled >= t) / n <= rate + 1e-12


def test_false_alarm_threshold_hand_computed_and_errors():
    scores = [np.array([0.9, 0.4]), np.array([]), np.array([0.9, 0.7])]
    # 3 images: rate 0.34 allows 1 false alarm, but the two 0.9s tie: above 0.9.
    assert false_alarm_threshold(scores, 0.34) == np.nextafter(0.9, np.inf)
    assert false_alarm_threshold(scores, 0.67) == np.nextafter(0.7, np.inf)
    assert false_alarm_threshold(scores, 0.0) == np.nextafter(0.9, np.inf)
    assert false_alarm_threshold(scores, 2.0) == 0.0  # 4 scores, 6 allowed
    with pytest.raises(ValueError, match="false_alarms_per_image"):
        false_alarm_threshold(scores, -0.1)
    with pytest.raises(ValueError, match="at least one image"):
        false_alarm_threshold([], 0.5)
    with pytest.raises(ValueError, match=r"negative_scores\[1\]"):
        false_alarm_threshold([np.zeros(2), np.zeros((2, 2))], 0.5)
    with pytest.raises(ValueError, match="non-finite"):
        false_alarm_threshold([np.array([np.nan])], 0.5)


def blobs(seed, shape=(200, 260), n=60):
    """A clutter image of dark and bright blobs and bars."""
    rng = np.random.default_rng(seed)
    img = np.full(shape, 210, np.uint8)
    for _ in range(n):
        x, y = int(rng.integers(0, shape[1])), int(rng.integers(0, shape[0]))
        if rng.uniform() < 0.5:
            cv2.circle(img, (x, y), int(rng.integers(3, 12)), int(rng.integers(0, 200)), -1)
        else:
            cv2.rectangle(img, (x, y), (x + 14, y + 6), int(rng.integers(0, 200)), -1)
    return cv2.GaussianBlur(img, (3, 3), 0.8)


def test_threshold_from_negatives_bounds_false_alarms_and_ignores_boxes():
    crop = blobs(1, (120, 150), 25)
    crop[:6], crop[-6:], crop[:, :6], crop[:, -6:] = 225, 225, 225, 225
    config = TrainConfig(object_size=None, codebook_size=120, max_occurrences=16)
    model = train_aism([crop], config)
    negatives = [blobs(s) for s in (2, 3, 4)]
    base = DetectConfig(max_side=None, threshold=7.0)
    zero = DetectConfig(max_side=None, threshold=0.0)
    raw = [detect(model, im, zero).scores for im in negatives]
    assert sum(s.size for s in raw) >= 2  # clutter gives some false alarms to calibrate on
    for rate in (0.0, 1.0 / 3.0, 1.0):
        got = threshold_from_negatives(model, negatives, base, rate)
        assert got.max_side is None  # the other settings are kept
        t = got.threshold
        kept = sum(detect(model, im, got).boxes.shape[0] for im in negatives)
        assert kept <= rate * len(negatives) + 1e-9
        lower = np.nextafter(t, -np.inf)
        if t > 0:  # minimal: any lower threshold lets more false alarms through
            assert sum(int(np.sum(s >= lower)) for s in raw) > rate * len(negatives) + 1e-9
    # The training object in a negative image, ignored by its box: not a false alarm.
    scene = negatives[0].copy()
    scene[40 : 40 + crop.shape[0], 60 : 60 + crop.shape[1]] = crop
    box = np.array([[60.0, 40.0, 60.0 + crop.shape[1], 40.0 + crop.shape[0]]])
    d = detect(model, scene, zero)
    plain = threshold_from_negatives(model, [scene], base, 0.0).threshold
    ignored = threshold_from_negatives(model, [scene], base, 0.0, ignore=[box]).threshold
    assert plain > d.scores.max()  # with the object counted as a false alarm
    assert ignored < d.scores.max()  # the object's detection is not counted
    with pytest.raises(ValueError, match="ignore"):
        threshold_from_negatives(model, [scene], base, 0.0, ignore=[box, box])
    with pytest.raises(ValueError, match="images"):
        threshold_from_negatives(model, [], base, 0.0)


@pytest.mark.parametrize("seed", range(4))
def test_dominant_box_is_the_mean_of_the_heaviest_aspect_cluster(seed):
    rng = np.random.default_rng(seed)
    # Three clusters of boxes of log aspect -0.7, 0, 0.7 (spread 0.05), random weights.
    boxes, weights, label = [], [], []
    for k, aspect in enumerate((-0.7, 0.0, 0.7)):
        n = int(rng.integers(2, 9))
        a = aspect + rng.uniform(-0.05, 0.05, n)
        area = rng.uniform(8e3, 12e3, n)
        w, h = np.sqrt(area * np.exp(a)), np.sqrt(area / np.exp(a))
        cx, cy = rng.uniform(190, 210, n), rng.uniform(140, 160, n)
        boxes.append(np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1))
        weights.append(rng.uniform(0.1, 1.0, n))
        label.append(np.full(n, k))
    boxes, weights, label = np.concatenate(boxes), np.concatenate(weights), np.concatenate(label)
    got = dominant_box(boxes, weights, 0.2)
    # Brute force: the heaviest cluster, then its weighted mean box.
    heaviest = int(np.argmax([weights[label == k].sum() for k in range(3)]))
    sel = label == heaviest
    want = (weights[sel, None] * boxes[sel]).sum(axis=0) / weights[sel].sum()
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_dominant_box_errors():
    box = np.array([[0.0, 0.0, 10.0, 20.0]])
    np.testing.assert_allclose(dominant_box(box, np.ones(1), 0.2), box[0])
    with pytest.raises(ValueError, match="weights"):
        dominant_box(box, np.zeros(1), 0.2)
    with pytest.raises(ValueError, match="aspect_bandwidth"):
        dominant_box(box, np.ones(1), 0.0)


def test_threshold_from_negatives_counts_only_modes_with_enough_support():
    crop = blobs(1, (120, 150), 25)
    crop[:6], crop[-6:], crop[:, :6], crop[:, -6:] = 225, 225, 225, 225
    model = train_aism([crop], TrainConfig(object_size=None, codebook_size=120, max_occurrences=16))
    negatives = [blobs(s) for s in (2, 3, 4)]
    zero = DetectConfig(max_side=None, threshold=0.0)
    dets = [detect(model, im, zero) for im in negatives]
    # Each false alarm's distinct supporting keypoints, counted from its votes.
    support = [
        np.array([np.unique(np.asarray(d.votes.features)[s]).size for s in d.support], int)
        for d in dets
    ]
    pooled = np.concatenate(support)
    k = 3
    assert (pooled < k).any() and (pooled >= k).any()  # the floor drops some, keeps some
    differs = False
    config = DetectConfig(max_side=None, min_support=k)
    # The false alarms that pass the floor (dropped before the merge, so a mode absorbed by
    # an unsupported one in `dets` may reappear here).
    floored = [detect(model, im, dataclasses.replace(config, threshold=0.0)) for im in negatives]
    for d in floored:
        assert all(np.unique(np.asarray(d.votes.features)[s]).size >= k for s in d.support)
    for rate in (0.0, 1.0 / 3.0, 1.0):
        got = threshold_from_negatives(model, negatives, config, rate)
        assert got.min_support == k  # kept, and used in the calibration:
        want = false_alarm_threshold([d.scores for d in floored], rate)
        assert got.threshold == want
        differs |= want != false_alarm_threshold([d.scores for d in dets], rate)
    assert differs  # the floor changes the calibration here
