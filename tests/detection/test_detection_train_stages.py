"""The four steps of `train_aism`, each against an independent computation: the stored boxes
and centre offsets give back the object's box and centre from every keypoint, the codebook is
a k-means fixed point of its sample, the word weights follow their formula on brute-force
nearest entries, and the occurrences are the entries' own keypoints."""

import numpy as np
import pytest
from test_detection_aism import textured_object

from xrayjax.detection import (
    TrainConfig,
    learn_codebook,
    occurrences,
    train_aism,
    training_keypoints,
    word_weights,
)

CONFIG = TrainConfig(object_size=None, rotations=(0.0,), codebook_size=40, max_occurrences=6)


@pytest.fixture(scope="module")
def crop_and_keypoints():
    crop, box = textured_object(1)
    return crop, box, training_keypoints([crop], CONFIG)


def test_training_keypoints_give_back_the_objects_box(crop_and_keypoints):
    crop, box, kp = crop_and_keypoints
    n = kp.descriptors.shape[0]
    assert n > 10 and kp.boxes.shape == (n, 4) and kp.offsets.shape == (n, 2)
    # Most training keypoints are SIFT keypoints of the crop itself (found by an identical
    # descriptor; those near the object's mask border are described on the masked view).
    # From such a keypoint's position, position + relative box x scale is the object's box:
    # the polygon's box within two pixels, the same from every keypoint.
    f = CONFIG.sift(crop, None)
    d = ((kp.descriptors[:, None] - f.descriptors[None]) ** 2).sum(-1)
    match = np.argmin(d, axis=1)
    same = d[np.arange(n), match] < 1e-10
    assert same.sum() >= n // 2
    match = match[same]
    np.testing.assert_allclose(f.scales[match], kp.scales[same])
    p = f.positions[match]
    absolute = np.concatenate([p, p], axis=1) + kp.boxes[same] * kp.scales[same, None]
    np.testing.assert_allclose(absolute, np.tile(absolute[0], (len(match), 1)), atol=1e-4)
    np.testing.assert_allclose(absolute[0], box, atol=2.0)
    # The unrotated view: each keypoint's angle is its own orientation.
    np.testing.assert_allclose(np.cos(kp.angles[same]), np.cos(f.orientations[match]), atol=1e-9)
    assert len(kp.sizes) == 1 and kp.outlines.shape[0] == 1 and np.all(kp.outline_ids == 0)


def test_training_keypoints_offsets_point_at_the_centre(crop_and_keypoints):
    _, box, kp = crop_and_keypoints
    # Position p = box_x1y1 - s * rel[:2] (from the stored box), then the centre from
    # p + s R(theta) offset must be one point for every keypoint.
    p = box[:2][None] - kp.scales[:, None] * kp.boxes[:, :2]
    t = kp.angles
    r = np.stack(
        [
            np.cos(t) * kp.offsets[:, 0] - np.sin(t) * kp.offsets[:, 1],
            np.sin(t) * kp.offsets[:, 0] + np.cos(t) * kp.offsets[:, 1],
        ],
        axis=1,
    )
    centres = p + kp.scales[:, None] * r
    np.testing.assert_allclose(centres, np.tile(centres.mean(0), (len(t), 1)), atol=1e-4)
    inside = (box[:2] <= centres.mean(0)) & (centres.mean(0) <= box[2:])
    assert inside.all()


def test_learn_codebook_is_a_kmeans_fixed_point_of_its_sample(crop_and_keypoints):
    _, _, kp = crop_and_keypoints
    config = TrainConfig(codebook_size=6, kmeans_sample=30, kmeans_iterations=100, seed=3)
    n = kp.descriptors.shape[0]
    assert n > 30
    codebook = np.asarray(learn_codebook(kp.descriptors, config, np.random.default_rng(3)))
    assert codebook.shape == (6, 128)
    sample = kp.descriptors[np.random.default_rng(3).choice(n, 30, replace=False)]
    nearest = np.argmin(((sample[:, None] - codebook[None]) ** 2).sum(-1), axis=1)
    for e in np.unique(nearest):
        np.testing.assert_allclose(codebook[e], sample[nearest == e].mean(0), atol=1e-4)
    small = TrainConfig(codebook_size=500)
    assert learn_codebook(kp.descriptors, small, np.random.default_rng(0)).shape[0] == n // 4


def test_word_weights_follow_their_formula(crop_and_keypoints):
    crop, _, kp = crop_and_keypoints
    config = TrainConfig(negative_strength=2.0)
    codebook = np.asarray(learn_codebook(kp.descriptors, config, np.random.default_rng(0)))
    labels = np.argmin(((kp.descriptors[:, None] - codebook[None]) ** 2).sum(-1), axis=1)
    assert np.array_equal(word_weights(codebook, labels, [], config), np.ones(len(codebook)))
    background = np.asarray(np.random.default_rng(4).integers(90, 250, (180, 240)), np.uint8)
    weights = word_weights(codebook, labels, [(background, np.ones_like(background, bool))], config)
    f = config.sift(background, None)
    neg = f.descriptors[f.scales >= config.min_keypoint_scale]
    assert neg.shape[0] > 0
    neg_labels = np.argmin(((neg[:, None] - codebook[None]) ** 2).sum(-1), axis=1)
    k = codebook.shape[0]
    f_pos = np.bincount(labels, minlength=k) / labels.size
    f_neg = np.bincount(neg_labels, minlength=k) / neg.shape[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        want = np.where(f_pos + 2.0 * f_neg > 0, f_pos / (f_pos + 2.0 * f_neg), 0.0)
    np.testing.assert_allclose(weights, want, atol=1e-12)
    assert (weights < 1).any()


def test_occurrences_are_the_entries_own_keypoints(crop_and_keypoints):
    _, _, kp = crop_and_keypoints
    n = kp.descriptors.shape[0]
    labels = np.arange(n) % 3  # entry 0, 1, 2 in turn; entry 3 has none
    occ = occurrences(kp, labels, 4, CONFIG, np.random.default_rng(0))
    o = CONFIG.max_occurrences
    assert occ.boxes.shape == (4, o, 4)
    np.testing.assert_array_equal(occ.counts, [min(o, np.sum(labels == e)) for e in range(3)] + [0])
    rows = np.column_stack([kp.boxes, kp.scales, kp.offsets, kp.angles])
    for e in range(3):
        own = {tuple(r) for r in rows[labels == e]}
        c = occ.counts[e]
        stored = np.column_stack(
            [occ.boxes[e, :c], occ.scales[e, :c], occ.offsets[e, :c], occ.angles[e, :c]]
        )
        assert all(tuple(r) in own for r in stored)
        assert len({tuple(r) for r in stored}) == c  # drawn without replacement
    np.testing.assert_array_equal(occ.boxes[3], 0.0)
    np.testing.assert_array_equal(occ.scales[3], 1.0)


def test_train_aism_is_its_four_steps(crop_and_keypoints):
    crop, _, kp = crop_and_keypoints
    model = train_aism([crop], CONFIG)
    codebook = learn_codebook(kp.descriptors, CONFIG, np.random.default_rng(CONFIG.seed))
    np.testing.assert_allclose(np.asarray(model.codebook), np.asarray(codebook), atol=1e-6)
    assert model.object_size == pytest.approx(float(np.median(kp.sizes)))
    assert int(np.asarray(model.occurrence_counts).sum()) <= kp.descriptors.shape[0]
