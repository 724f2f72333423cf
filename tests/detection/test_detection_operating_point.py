"""A model's operating point: looks joined in order (`join_looks` against `join_detections`
chained by hand), detections at the operating point (`detect_looks` against `detect` at
threshold 0, filtered and joined), thresholds calibrated per look (`calibrate_looks` against
`threshold_from_negatives`), and the model file that carries it (format version 3; version 2
reads without one; older versions refused with the remedy)."""

import dataclasses
import json

import cv2
import numpy as np
import pytest
from jaxtyping import TypeCheckError

from xrayjax.detection import (
    FORMAT_VERSION,
    DetectConfig,
    OperatingPoint,
    TrainConfig,
    calibrate_looks,
    detect,
    detect_looks,
    join_detections,
    join_looks,
    load,
    model_header,
    save,
    threshold_from_negatives,
    train_aism,
    with_operating_point,
)


def _random_looks(rng, n_looks):
    """Boxes around a few objects, so that the looks overlap, with scores and supports."""
    centres = rng.uniform(40, 260, (4, 2))
    looks = []
    for _ in range(n_looks):
        k = int(rng.integers(0, 6))
        c = centres[rng.integers(0, 4, k)] + rng.normal(0, 6, (k, 2))
        half = rng.uniform(8, 30, (k, 2))
        boxes = np.concatenate([c - half, c + half], axis=1)
        looks.append((boxes, rng.uniform(0, 5, k), rng.integers(1, 20, k).astype(float)))
    return looks


def _chained(looks, merge_iou, fuse):
    """`join_detections` look by look, as written out by hand."""
    b, s, p = looks[0]
    source = [0] * b.shape[0]
    for i, (b2, s2, p2) in enumerate(looks[1:], start=1):
        j = join_detections(b, s, b2, s2, merge_iou, *((p, p2) if fuse else (None, None)))
        source += [i] * int(j.source.sum())
        b, s, p = j.boxes, j.scores, j.support
    return b, s, np.array(source, int), p


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("fuse", [False, True])
def test_join_looks_is_join_detections_look_by_look(seed, fuse):
    rng = np.random.default_rng(seed)
    looks = _random_looks(rng, int(rng.integers(1, 5)))
    got = join_looks(looks, 0.1, fuse)
    boxes, scores, source, support = _chained(looks, 0.1, fuse)
    np.testing.assert_array_equal(got.boxes, np.asarray(boxes, float).reshape(-1, 4))
    np.testing.assert_array_equal(got.scores, scores)
    np.testing.assert_array_equal(got.source, source)
    if fuse or len(looks) == 1:
        np.testing.assert_array_equal(got.support, support)
    else:
        assert got.support is None
    # Every look's own detections are those its source names, with their own scores.
    for i, (_, s, _) in enumerate(looks):
        assert set(got.scores[got.source == i]) <= set(s)
    assert (got.source[: looks[0][0].shape[0]] == 0).all()


def test_join_looks_hand_computed_and_errors():
    first = (np.array([[0.0, 0.0, 10.0, 10.0]]), np.array([3.0]), np.array([2.0]))
    second = (
        np.array([[1.0, 1.0, 11.0, 11.0], [50.0, 50.0, 60.0, 60.0]]),
        np.array([2.0, 1.0]),
        np.array([6.0, 4.0]),
    )
    third = (np.array([[52.0, 50.0, 62.0, 60.0]]), np.array([9.0]), np.array([4.0]))
    got = join_looks([first, second, third], 0.05, fuse=True)
    # The covered second box fuses with the first (weights 2 and 6), the far one is added,
    # and the third look's box is covered by it: fused too (weights 4 and 4).
    np.testing.assert_allclose(got.boxes, [[0.75, 0.75, 10.75, 10.75], [51.0, 50.0, 61.0, 60.0]])
    np.testing.assert_array_equal(got.scores, [3.0, 1.0])
    np.testing.assert_array_equal(got.source, [0, 1])
    np.testing.assert_array_equal(got.support, [8.0, 8.0])
    unfused = join_looks([first, second, third], 0.05)
    np.testing.assert_array_equal(unfused.boxes, [[0, 0, 10, 10], [50, 50, 60, 60]])
    with pytest.raises(ValueError, match="looks: expected the detections of at least one look"):
        join_looks([])
    with pytest.raises(ValueError, match="looks\\[0\\]: expected as many supports as boxes"):
        join_looks([(first[0], first[1], np.zeros(3))])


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


@pytest.fixture(scope="module")
def trained():
    """A model of a blob crop, a scene holding it over clutter, and negatives."""
    crop = _blobs(1, (120, 150), 25)
    crop[:6], crop[-6:], crop[:, :6], crop[:, -6:] = 225, 225, 225, 225
    config = TrainConfig(object_size=None, codebook_size=120, max_occurrences=16)
    model = train_aism([crop], config)
    scene = _blobs(7, (260, 320), 40)
    scene[60:180, 90:240] = crop
    return model, scene, [_blobs(s) for s in (2, 3, 4)]


LOOKS = (
    DetectConfig(max_side=None, rotation_voting=True, keypoint_box_weight=0.35, min_support=4),
    DetectConfig(max_side=None, min_support=2),
    DetectConfig(max_side=None, rotation_voting=True, min_support=1),
)


@pytest.mark.parametrize("fuse", [False, True])
def test_detect_looks_is_each_look_filtered_then_joined(trained, fuse):
    model, scene, negatives = trained
    point = calibrate_looks(model, negatives, OperatingPoint(LOOKS, fuse=fuse), 0.5)
    got = detect_looks(model, scene, point)
    # By hand: each look at threshold 0, kept at its calibrated threshold, joined in order.
    kept = []
    for look in point.looks:
        d = detect(model, scene, dataclasses.replace(look, threshold=0.0))
        keep = d.scores >= look.threshold
        kept.append((d.boxes[keep], d.scores[keep], d.distinct_support()[keep]))
    want = _chained(kept, LOOKS[0].merge_iou, fuse)
    assert got.boxes.shape[0] >= 1
    np.testing.assert_array_equal(got.boxes, want[0])
    np.testing.assert_array_equal(got.scores, want[1])
    np.testing.assert_array_equal(got.source, want[2])
    # The model's own operating point is the default.
    carried = with_operating_point(model, point)
    np.testing.assert_array_equal(detect_looks(carried, scene).boxes, got.boxes)
    with pytest.raises(ValueError, match="point: the model carries no operating point"):
        detect_looks(model, scene)


def test_calibrate_looks_is_threshold_from_negatives_per_look(trained):
    model, scene, negatives = trained
    ignore = [np.zeros((0, 4)), np.array([[0.0, 0.0, 60.0, 60.0]]), np.zeros((0, 4))]
    point = calibrate_looks(model, negatives, LOOKS, 0.5, ignore, 0.2, recipe="blobs")
    for look, got in zip(LOOKS, point.looks, strict=True):
        want = threshold_from_negatives(model, negatives, look, 0.5, ignore, 0.2)
        assert got == want
    assert point.false_alarms_per_image == 0.5 and point.recipe == "blobs"
    assert not point.fuse and point.merge_iou is None
    # From an operating point: its join and recipe kept.
    base = OperatingPoint(LOOKS[:2], fuse=True, merge_iou=0.2, recipe="r")
    again = calibrate_looks(model, negatives, base, 0.5, ignore, 0.2)
    assert again.looks == point.looks[:2]
    assert (again.fuse, again.merge_iou, again.recipe) == (True, 0.2, "r")


def test_model_file_carries_its_operating_point(trained, tmp_path):
    model, scene, negatives = trained
    point = calibrate_looks(model, negatives, OperatingPoint(LOOKS, fuse=True, recipe="blobs"), 1.0)
    path = tmp_path / "m.npz"
    save(path, with_operating_point(model, point))
    header = model_header(path)
    assert header["version"] == FORMAT_VERSION == 3
    assert header["operating_point"]["recipe"] == "blobs"
    back = load(path)
    assert back.operating_point == point
    np.testing.assert_array_equal(
        detect_looks(back, scene).boxes, detect_looks(model, scene, point).boxes
    )
    # Without one: null in the file, None back.
    save(tmp_path / "plain.npz", model)
    assert model_header(tmp_path / "plain.npz")["operating_point"] is None
    assert load(tmp_path / "plain.npz").operating_point is None
    # (the tests' type checker names the parameter first)
    with pytest.raises((ValueError, TypeCheckError), match="point"):
        with_operating_point(model, LOOKS[0])


def _rewrite(path, out, **meta_changes):
    data = dict(np.load(path))
    meta = json.loads(str(data["meta"]))
    for k, v in meta_changes.items():
        if v is None:
            meta.pop(k, None)
        else:
            meta[k] = v
    data["meta"] = np.array(json.dumps(meta))
    np.savez(out, **data)
    return out


def test_older_model_files(trained, tmp_path):
    model, scene, _ = trained
    save(tmp_path / "m.npz", model)
    # Version 2: the same arrays, no operating point: read without one.
    v2 = _rewrite(tmp_path / "m.npz", tmp_path / "v2.npz", version=2, operating_point=None)
    old = load(v2)
    assert old.operating_point is None and model_header(v2)["version"] == 2
    np.testing.assert_array_equal(old.codebook, model.codebook)
    # Version 1 (and any other): the version, what this xrayjax reads, and what to do.
    v1 = _rewrite(tmp_path / "m.npz", tmp_path / "v1.npz", version=1)
    with pytest.raises(
        ValueError, match="model format version 1, this xrayjax reads versions 2, 3 .*retrain"
    ):
        load(v1)
    # An unreadable operating point is named as such.
    bad = _rewrite(tmp_path / "m.npz", tmp_path / "bad.npz", operating_point={"looks": []})
    with pytest.raises(ValueError, match="its operating point is not readable"):
        load(bad)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        model_header(tmp_path / "missing.npz")
