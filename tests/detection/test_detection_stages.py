"""The five steps of `detect`, each against an independent computation: the working scale
in closed form, the votes against a brute-force match and a plain-Python vote loop, the modes
of a voting space of known clusters, the boxes of a dominant aspect, the support floor and
the keypoint boxes."""

import dataclasses

import numpy as np
import pytest
from reference_voting import cast_votes_loop
from test_detection_aism import paste, textured_object

from xrayjax.detection import (
    DetectConfig,
    Features,
    HoughVotes,
    Modes,
    TrainConfig,
    detect,
    hough_votes,
    mode_boxes,
    select_detections,
    to_gray8,
    train_aism,
    vote_modes,
    working_features,
)


@pytest.fixture(scope="module")
def trained():
    crop, box = textured_object(1)
    config = TrainConfig(object_size=None, rotations=(0.0,), codebook_size=120, max_occurrences=16)
    return train_aism([crop], config), crop, box


@pytest.fixture(scope="module")
def scene(trained):
    _, crop, box = trained
    return paste(crop, box, (300, 400), (120, 60))


@pytest.mark.parametrize(
    "max_side, upscale, factor", [(None, 1.0, 1.0), (200, 1.0, 0.5), (200, 1.5, 0.75)]
)
def test_working_features_scale(trained, scene, max_side, upscale, factor):
    model = trained[0]
    image = to_gray8(scene[0])  # 300 x 400: its longer side is 400 pixels
    features, f = working_features(model, image, DetectConfig(max_side=max_side, upscale=upscale))
    assert f == pytest.approx(factor)
    assert features.n_keypoints > 0
    w, h = 400 * factor, 300 * factor
    p = np.asarray(features.positions)
    assert np.all((p >= -0.5) & (p <= [w + 0.5, h + 0.5]))


@pytest.mark.parametrize("rotation", [False, True])
def test_hough_votes_equal_brute_force_matches_and_votes(trained, scene, rotation):
    model = trained[0]
    config = DetectConfig(match_distance=0.6, max_matches=4, rotation_voting=rotation)
    features, _ = working_features(model, to_gray8(scene[0]), config)
    votes = hough_votes(model, features, config)
    # Brute force: every codebook entry within the match distance among the 4 nearest.
    d = np.sqrt(
        ((np.asarray(features.descriptors)[:, None] - np.asarray(model.codebook)[None]) ** 2).sum(
            -1
        )
    )
    feat, entry, weight = [], [], []
    for i, row in enumerate(d):
        near = [e for e in np.argsort(row, kind="stable")[:4] if row[e] <= 0.6]
        if not near:
            continue
        feat += [i] * len(near)
        entry += near
        weight += [1.0 / len(near)] * len(near)
    assert 0 < len(set(feat)) < d.shape[0], "expected some keypoints matched and some not"
    feat, entry = np.array(feat), np.array(entry)
    theta = np.asarray(features.orientations)[feat] if rotation else None
    points, boxes, w, angles = cast_votes_loop(
        model,
        np.asarray(features.positions)[feat],
        np.asarray(features.scales)[feat],
        entry,
        np.array(weight),
        theta,
    )
    o = points.shape[1]
    keypoint = np.repeat(feat, o)
    points, boxes, w, angles = (
        points.reshape(-1, 3),
        boxes.reshape(-1, 4),
        w.reshape(-1),
        angles.reshape(-1),
    )
    lo, hi = np.log(config.scale_range)
    keep = (w > 0) & (points[:, 2] >= lo) & (points[:, 2] <= hi)

    def rows(k, p, a, b, ww):  # votes as sorted rows, to compare as sets
        table = np.column_stack([k, p, a, b, ww])
        return table[np.lexsort(table.T[::-1])]

    np.testing.assert_allclose(
        rows(votes.keypoint, votes.points, votes.angles, votes.boxes, votes.weights),
        rows(keypoint[keep], points[keep], angles[keep], boxes[keep], w[keep]),
        rtol=1e-5,
        atol=1e-4,
    )
    assert votes.rotation is rotation
    assert votes.space.shape == (votes.weights.size, 4 if rotation else 3)


def _cluster_votes(rng, centers, counts, size, spread=0.5):
    """Votes around each centre (x, y, log s = 0), each implying a box of `size` around its
    point; weight 1; keypoint ids distinct per vote."""
    pts, boxes = [], []
    for (x, y), n in zip(centers, counts, strict=True):
        p = np.column_stack([rng.normal(x, spread, n), rng.normal(y, spread, n), np.zeros(n)])
        pts.append(p)
        half = np.array([size[0] / 2, size[1] / 2])
        boxes.append(np.column_stack([p[:, :2] - half, p[:, :2] + half]))
    pts, boxes = np.concatenate(pts), np.concatenate(boxes)
    v = pts.shape[0]
    return HoughVotes(
        pts, np.zeros(v), boxes, np.ones(v), np.arange(v), np.zeros(v, int), rotation=False
    )


def test_vote_modes_find_known_clusters(trained):
    model = trained[0]
    rng = np.random.default_rng(3)
    votes = _cluster_votes(rng, [(100.0, 80.0), (300.0, 220.0)], [30, 12], (60.0, 40.0))
    modes = vote_modes(model, votes, DetectConfig(n_seeds=8))
    order = np.argsort(-modes.scores)
    a, b = order[0], next(i for i in order if abs(modes.points[i, 0] - 300.0) < 5)
    # Each mode holds its cluster's votes: its score is their summed weight, its point their
    # mean, its box the mean of their boxes.
    assert modes.scores[a] == pytest.approx(30.0) and modes.scores[b] == pytest.approx(12.0)
    first = np.arange(30)
    np.testing.assert_array_equal(np.nonzero(modes.support[a])[0], first)
    np.testing.assert_allclose(modes.points[a], votes.points[first].mean(0), atol=1e-4)
    np.testing.assert_allclose(modes.boxes[a], votes.boxes[first].mean(0), atol=1e-3)
    np.testing.assert_allclose(modes.boxes[b], votes.boxes[30:].mean(0), atol=1e-3)


def test_mode_boxes_of_the_dominant_aspect(trained):
    model = trained[0]
    # Six votes imply a lying box (80 x 40), three an upright one (40 x 80), same centre.
    lying = np.tile([60.0, 80.0, 140.0, 120.0], (6, 1)) + np.arange(6)[:, None]
    upright = np.tile([80.0, 60.0, 120.0, 140.0], (3, 1))
    boxes = np.concatenate([lying, upright])
    centres = np.column_stack(
        [0.5 * (boxes[:, 0] + boxes[:, 2]), 0.5 * (boxes[:, 1] + boxes[:, 3])]
    )
    votes = HoughVotes(
        np.column_stack([centres, np.zeros(9)]),
        np.zeros(9),
        boxes,
        np.ones(9),
        np.arange(9),
        np.zeros(9, int),
        rotation=False,
    )
    modes = Modes(
        points=np.array([[100.0, 100.0, 0.0]]),
        scores=np.array([9.0]),
        boxes=boxes.mean(0, keepdims=True),
        support=np.ones((1, 9), bool),
    )
    plain = mode_boxes(model, votes, modes, DetectConfig())
    np.testing.assert_array_equal(plain, modes.boxes)
    dominant = mode_boxes(model, votes, modes, DetectConfig(aspect_bandwidth=0.3))
    np.testing.assert_allclose(dominant[0], lying.mean(0))


def test_select_detections_support_floor_threshold_and_keypoint_box():
    # Mode 0: ten votes cast by five distinct keypoints; mode 1 (stronger, far away): twelve
    # votes cast by one keypoint; mode 2: score below the threshold.
    keypoint = np.concatenate([np.repeat(np.arange(5), 2), np.full(12, 5), [6]])
    v = keypoint.size
    support = np.zeros((3, v), bool)
    support[0, :10], support[1, 10:22], support[2, 22] = True, True, True
    modes = Modes(
        points=np.zeros((3, 3)),
        scores=np.array([10.0, 12.0, 0.5]),
        boxes=np.array([[0.0, 0.0, 100.0, 100.0], [300.0, 300, 400, 400], [500, 0, 560, 60]]),
        support=support,
    )
    votes = HoughVotes(
        np.zeros((v, 3)),
        np.zeros(v),
        np.zeros((v, 4)),
        np.ones(v),
        keypoint,
        np.zeros(v, int),
        False,
    )
    positions = np.array([[20.0, 30], [40, 50], [60, 20], [70, 70], [30, 80], [350, 350], [0, 0]])
    features = Features(
        positions=positions,
        scales=np.full(7, 2.0),
        orientations=np.zeros(7),
        descriptors=np.zeros((7, 128), np.float32),
    )
    config = DetectConfig(threshold=1.0)
    kept, boxes = select_detections(votes, modes, modes.boxes, features, config)
    assert kept == [1, 0]  # strongest first; mode 2 below the threshold
    np.testing.assert_array_equal(boxes, modes.boxes)
    floor = dataclasses.replace(config, min_support=3, keypoint_box_weight=1.0)
    kept, boxes = select_detections(votes, modes, modes.boxes, features, floor)
    assert kept == [0]  # one keypoint's votes are not enough
    # Weight 1: the box is the extent of its five keypoints, each grown by its scale.
    p = positions[:5]
    np.testing.assert_allclose(boxes[0], [*(p.min(0) - 2.0), *(p.max(0) + 2.0)])


def test_detect_is_its_five_steps(trained, scene):
    """`detect` composed by hand from the public steps gives the same detections."""
    model = trained[0]
    config = DetectConfig(rotation_voting=True, aspect_bandwidth=0.3, keypoint_box_weight=0.5)
    image = to_gray8(scene[0])
    features, factor = working_features(model, image, config)
    votes = hough_votes(model, features, config)
    modes = vote_modes(model, votes, config)
    kept, boxes = select_detections(
        votes, modes, mode_boxes(model, votes, modes, config), features, config
    )
    d = detect(model, scene[0], config)
    np.testing.assert_allclose(d.boxes, np.clip(boxes[kept] / factor, 0, [400, 300, 400, 300]))
    np.testing.assert_allclose(d.scores, modes.scores[kept])
    assert d.boxes.shape[0] >= 1
