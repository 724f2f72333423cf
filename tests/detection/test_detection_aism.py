"""AISM detector on procedurally drawn objects: voting, training, detection, save/load."""

import dataclasses
import json
import logging

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference_voting import cast_votes_loop

from xrayjax.detection import (
    DetectConfig,
    TrainConfig,
    cast_votes,
    detect,
    load,
    mean_shift,
    outline_polygon,
    save,
    segment_object,
    select_modes,
    strongest_bins,
    train_aism,
)
from xrayjax.evaluation import iou

BACKGROUND = 225


def textured_object(seed: int, size=(150, 200)) -> tuple[np.ndarray, np.ndarray]:
    """A dark textured polygon on a flat bright background; returns (crop, true box)."""
    rng = np.random.default_rng(seed)
    h, w = size
    crop = np.full((h, w), BACKGROUND, np.uint8)
    cx, cy = w / 2, h / 2
    angles = np.sort(rng.uniform(0, 2 * np.pi, 9))
    radii = rng.uniform(0.45, 0.8, 9) * np.array([w, h]).min() / 1.6
    pts = np.stack([cx + 1.5 * radii * np.cos(angles), cy + radii * np.sin(angles)], axis=1)
    pts = np.round(pts).astype(np.int32)
    cv2.fillPoly(crop, [pts], 60)
    inner = np.zeros_like(crop)
    cv2.fillPoly(inner, [pts], 1)
    for _ in range(14):
        x, y = rng.integers(0, w), rng.integers(0, h)
        if inner[y, x]:
            r = int(rng.integers(3, 9))
            cv2.circle(crop, (int(x), int(y)), r, int(rng.integers(100, 200)), -1)
    for _ in range(6):
        x, y = rng.integers(0, w), rng.integers(0, h)
        if inner[y, x]:
            cv2.rectangle(
                crop, (int(x), int(y)), (int(x) + 10, int(y) + 5), int(rng.integers(0, 40)), -1
            )
    crop = cv2.GaussianBlur(crop, (3, 3), 0.8)
    ys, xs = np.nonzero(inner)
    box = np.array([xs.min(), ys.min(), xs.max() + 1.0, ys.max() + 1.0])
    return crop, box


def paste(crop, box, scene_shape, top_left, scale=1.0):
    """Paste a crop scaled by `scale` into a flat scene; returns (scene, box in scene)."""
    c = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    scene = np.full(scene_shape, BACKGROUND, np.uint8)
    x0, y0 = top_left
    scene[y0 : y0 + c.shape[0], x0 : x0 + c.shape[1]] = c
    return scene, box * scale + np.array([x0, y0, x0, y0])


@pytest.fixture(scope="module")
def trained():
    crop, box = textured_object(1)
    config = TrainConfig(object_size=None, rotations=(0.0,), codebook_size=120, max_occurrences=16)
    model = train_aism([crop], config)
    return model, crop, box


def test_segment_object_recovers_the_polygon():
    crop, box = textured_object(3)
    mask = segment_object(crop)
    ys, xs = np.nonzero(mask)
    found = np.array([xs.min(), ys.min(), xs.max() + 1.0, ys.max() + 1.0])
    assert float(iou(found, box)) > 0.9


def test_model_contents(trained):
    model, crop, box = trained
    k, o = model.occurrence_scales.shape
    assert model.codebook.shape == (k, 128)
    counts = np.asarray(model.occurrence_counts)
    assert counts.min() >= 0 and counts.max() <= o and counts.sum() > 20
    # Without negatives every word votes with weight 1.
    np.testing.assert_allclose(np.asarray(model.entry_weights), 1.0)
    # The model's object size is the object's longer side (outline, not the crop's).
    assert model.object_size == pytest.approx(max(box[2] - box[0], box[3] - box[1]), rel=0.03)
    assert model.object_size < 0.95 * max(crop.shape)
    # Boxes are proper and, times the keypoint scale, span the object's size.
    boxes = np.asarray(model.occurrence_boxes)[np.arange(o)[None, :] < counts[:, None]]
    scales = np.asarray(model.occurrence_scales)[np.arange(o)[None, :] < counts[:, None]]
    assert np.all(boxes[:, 2] > boxes[:, 0]) and np.all(boxes[:, 3] > boxes[:, 1])
    longer = np.maximum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]) * scales
    np.testing.assert_allclose(longer, model.object_size, rtol=1e-6)


@pytest.fixture(scope="module")
def rotated_views_model():
    """A model of two crops with rotated and mirrored views (several outlines)."""
    crops = [textured_object(s)[0] for s in (1, 2)]
    config = TrainConfig(
        object_size=None, rotations=(0.0, 35.0), flip=True, codebook_size=100, max_occurrences=12
    )
    return train_aism(crops, config)


@pytest.mark.parametrize("rotation", [False, True])
def test_vmap_votes_equal_python_loop(trained, rotated_views_model, rotation):
    for model in (trained[0], rotated_views_model):
        rng = np.random.default_rng(0)
        m = 37
        k = model.codebook.shape[0]
        positions = rng.uniform(0, 300, (m, 2))
        scales = rng.uniform(2, 20, m)
        entries = rng.integers(0, k, m)
        weights = rng.uniform(0.1, 1, m)
        theta = rng.uniform(-np.pi, np.pi, m) if rotation else None
        got = cast_votes(
            model,
            jnp.asarray(positions),
            jnp.asarray(scales),
            jnp.asarray(entries),
            jnp.asarray(weights),
            None if theta is None else jnp.asarray(theta),
        )
        want = cast_votes_loop(model, positions, scales, entries, weights, theta)
        for g, w_ in zip(got, want, strict=True):
            np.testing.assert_allclose(np.asarray(g), w_, rtol=1e-10, atol=1e-9)
        if not rotation:
            np.testing.assert_array_equal(np.asarray(got[3]), 0.0)


def test_rotated_model_stores_several_outlines(rotated_views_model):
    model = rotated_views_model
    # Two crops, each with its mirror image: four outlines, all indexed by occurrences.
    assert model.outlines.shape[0] == 4
    counts = np.asarray(model.occurrence_counts)
    valid = np.arange(model.occurrence_outlines.shape[1])[None, :] < counts[:, None]
    assert set(np.asarray(model.occurrence_outlines)[valid].tolist()) == {0, 1, 2, 3}
    # A mirror image's outline is the crop's mirrored about the box centre (the padding
    # repeats a vertex, so compare the vertex sets).
    a, b = np.asarray(model.outlines[0]), np.asarray(model.outlines[1])
    mirrored = np.unique(np.round(b * np.array([-1.0, 1.0]), 6), axis=0)
    np.testing.assert_allclose(np.unique(np.round(a, 6), axis=0), mirrored, atol=1e-9)


def test_outline_polygon_box_under_rotation_matches_the_pixels():
    rng = np.random.default_rng(4)
    mask = np.zeros((60, 90), bool)
    for _ in range(5):
        cv2.circle(mask.view(np.uint8), tuple(int(v) for v in rng.integers(15, 55, 2)), 9, 1, -1)
    mask[40:50, 20:80] = True
    poly = outline_polygon(mask, max_vertices=200)
    ys, xs = np.nonzero(mask)
    corners = np.concatenate(
        [np.stack([xs + dx, ys + dy], axis=1) for dx in (0, 1) for dy in (0, 1)]
    ).astype(float)
    for phi in (0.0, 0.3, 1.2, 2.9):
        r = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
        want, got = corners @ r.T, poly @ r.T
        np.testing.assert_allclose(got.min(axis=0), want.min(axis=0), atol=1e-4)
        np.testing.assert_allclose(got.max(axis=0), want.max(axis=0), atol=1e-4)
    # Simplified to a few vertices, the box shrinks by at most a pixel.
    small = outline_polygon(mask, max_vertices=8)
    assert small.shape[0] <= 8
    assert np.all(small.min(axis=0) >= corners.min(axis=0) - 1e-6)
    assert np.all(small.min(axis=0) <= corners.min(axis=0) + 1.5)
    with pytest.raises(ValueError, match="nonzero"):
        outline_polygon(np.zeros((5, 5), bool))


def _rotate_about_centre(image, angle, border):
    """`image` turned by OpenCV's `angle` (degrees) on a canvas that holds it."""
    h, w = image.shape
    r = cv2.getRotationMatrix2D((w / 2, h / 2), angle, 1.0)
    cos, sin = abs(r[0, 0]), abs(r[0, 1])
    nw, nh = int(np.ceil(h * sin + w * cos)), int(np.ceil(h * cos + w * sin))
    r[0, 2] += nw / 2 - w / 2
    r[1, 2] += nh / 2 - h / 2
    flags = cv2.INTER_NEAREST if image.dtype == bool else cv2.INTER_LINEAR
    src = image.astype(np.uint8) if image.dtype == bool else image
    out = cv2.warpAffine(src, r, (nw, nh), flags=flags, borderValue=border)
    return out, r


@pytest.mark.parametrize(("angle", "scale"), [(40.0, 1.0), (90.0, 1.3), (-140.0, 0.8)])
def test_rotation_voting_finds_rotated_object_with_its_box(angle, scale):
    # One elongated upright training crop (aspect about 1.6), no rotated training copies.
    crop, box = textured_object(1, size=(140, 260))
    config = TrainConfig(object_size=None, codebook_size=120, max_occurrences=16)
    model = train_aism([crop], config)
    mask = np.zeros(crop.shape, bool)
    mask[int(box[1]) : int(box[3]), int(box[0]) : int(box[2])] = segment_object(crop)[
        int(box[1]) : int(box[3]), int(box[0]) : int(box[2])
    ]
    c = cv2.resize(crop, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    m = cv2.resize(mask.astype(np.uint8), (c.shape[1], c.shape[0]), interpolation=cv2.INTER_NEAREST)
    rc, r = _rotate_about_centre(c, angle, BACKGROUND)
    rm, _ = _rotate_about_centre(m > 0, angle, 0)
    x0, y0 = 140, 90
    scene = np.full((620, 720), BACKGROUND, np.uint8)
    scene[y0 : y0 + rc.shape[0], x0 : x0 + rc.shape[1]] = rc
    ys, xs = np.nonzero(rm)
    true_box = np.array([xs.min() + x0, ys.min() + y0, xs.max() + 1.0 + x0, ys.max() + 1.0 + y0])
    # The object's centre: the training box centre carried by the same map.
    c0 = 0.5 * (box[:2] + box[2:]) * scale
    centre = r[:, :2] @ c0 + r[:, 2] + np.array([x0, y0])
    dets = detect(model, scene, DetectConfig(threshold=0.5, max_side=None, rotation_voting=True))
    assert dets.boxes.shape[0] >= 1
    assert float(iou(dets.boxes[0], true_box)) > 0.8
    mode = np.asarray(dets.votes.points)[dets.support[0], :2]
    w = np.asarray(dets.votes.weights)[dets.support[0]]
    got_centre = (w[:, None] * mode).sum(axis=0) / w.sum()
    assert np.linalg.norm(got_centre - centre) < 0.05 * model.object_size * scale
    assert dets.scales[0] == pytest.approx(scale, rel=0.1)
    # OpenCV's positive angle turns the content by -angle in pixel axes (y down).
    err = (dets.angles[0] - np.deg2rad(-angle) + np.pi) % (2 * np.pi) - np.pi
    assert abs(np.rad2deg(err)) < 5.0
    # Scale-only voting of the same model gives the upright object's box: far worse.
    plain = detect(model, scene, DetectConfig(threshold=0.5, max_side=None))
    if angle in (90.0,):
        assert plain.boxes.shape[0] == 0 or float(iou(plain.boxes[0], true_box)) < 0.7


def test_mean_shift_4d_wraps_the_rotation():
    # A cluster of rotations around +-pi (the wrap) and one at 0 at the same place.
    rng = np.random.default_rng(1)
    n = 50
    phi = (np.pi + rng.normal(0, 0.05, n) + np.pi) % (2 * np.pi) - np.pi
    xyz = np.column_stack([rng.normal(80, 1, n), rng.normal(60, 1, n), rng.normal(0, 0.02, n)])
    other = np.column_stack([rng.normal(80, 1, 20), rng.normal(60, 1, 20), np.zeros(20)])
    points = np.concatenate([np.column_stack([xyz, phi]), np.column_stack([other, np.zeros(20)])])
    boxes = np.concatenate([points[:, :2] - 5, points[:, :2] + 5], axis=1)
    weights = np.ones(points.shape[0])
    seeds = strongest_bins(points, weights, 10.0, 0.3, 4, angle_radius=0.3)
    assert seeds.shape[1] == 4
    modes = mean_shift(
        jnp.asarray(points),
        jnp.asarray(boxes),
        jnp.asarray(weights),
        jnp.asarray(seeds),
        jnp.asarray(10.0),
        jnp.asarray(0.3),
        iterations=10,
        angle_radius=jnp.asarray(0.3),
    )
    best = int(np.argmax(np.asarray(modes.scores)))
    # Circular mean of the cluster (closed form), not the arithmetic mean (near 0).
    want = np.arctan2(np.sin(phi).mean(), np.cos(phi).mean())
    got = float(modes.points[best, 3])
    assert abs((got - want + np.pi) % (2 * np.pi) - np.pi) < 1e-6
    assert float(modes.scores[best]) == pytest.approx(n)
    np.testing.assert_array_equal(np.asarray(modes.support[best]), np.arange(70) < n)
    with pytest.raises(ValueError, match="angle_radius"):
        strongest_bins(points, weights, 10.0, 0.3, 4)


def test_mean_shift_finds_known_mode():
    # Votes: a tight cluster at (100, 50, log 1.5) with weight 1 each, uniform clutter.
    rng = np.random.default_rng(0)
    cluster = np.column_stack(
        [rng.normal(100, 2, 60), rng.normal(50, 2, 60), rng.normal(np.log(1.5), 0.03, 60)]
    )
    clutter = np.column_stack(
        [rng.uniform(0, 400, 200), rng.uniform(0, 400, 200), rng.uniform(-1, 1, 200)]
    )
    points = np.concatenate([cluster, clutter])
    boxes = np.concatenate([points[:, :2] - 10, points[:, :2] + 10], axis=1)
    weights = np.ones(points.shape[0])
    seeds = strongest_bins(points, weights, 10.0, 0.3, 8)
    modes = mean_shift(
        jnp.asarray(points),
        jnp.asarray(boxes),
        jnp.asarray(weights),
        jnp.asarray(seeds),
        jnp.asarray(10.0),
        jnp.asarray(0.3),
        iterations=15,
    )
    best = int(np.argmax(np.asarray(modes.scores)))
    np.testing.assert_allclose(np.asarray(modes.points[best]), cluster.mean(axis=0), atol=1.0)
    assert float(modes.scores[best]) >= 55
    # The box is the weighted mean of the supporting votes' boxes.
    support = np.asarray(modes.support[best])
    np.testing.assert_allclose(
        np.asarray(modes.boxes[best]), boxes[support].mean(axis=0), atol=1e-9
    )


@pytest.mark.parametrize("scale", [1.0, 1.5])
def test_voting_mode_at_known_place_and_scale(trained, scale):
    model, crop, box = trained
    scene, true_box = paste(crop, box, (420, 520), (150, 120), scale)
    dets = detect(model, scene, DetectConfig(threshold=0.5, max_side=None))
    assert dets.boxes.shape[0] >= 1
    centre = 0.5 * (true_box[:2] + true_box[2:])
    got = 0.5 * (dets.boxes[0, :2] + dets.boxes[0, 2:])
    assert np.linalg.norm(got - centre) < 0.1 * model.object_size * scale
    assert dets.scales[0] == pytest.approx(scale, rel=0.15)
    assert float(iou(dets.boxes[0], true_box)) > 0.6
    # Support: indices into the votes, all inside the image.
    assert dets.support[0].size > 10


def test_trained_model_finds_pasted_crop_above_another_object():
    crops = [textured_object(s) for s in (11, 12)]
    config = TrainConfig(object_size=160.0, rotations=(0.0, 90.0), codebook_size=150)
    model = train_aism([c for c, _ in crops], config)
    scene, true_box = paste(crops[1][0], crops[1][1], (480, 640), (300, 200))
    # A different object elsewhere in the scene must not outscore the target.
    other, _ = textured_object(99)
    scene[20 : 20 + other.shape[0], 20 : 20 + other.shape[1]] = other
    dets = detect(model, scene, DetectConfig(threshold=1.0))
    assert dets.boxes.shape[0] >= 1
    assert float(iou(dets.boxes[0], true_box)) > 0.5


def test_fixed_working_scale_reports_boxes_in_image_pixels(trained):
    model, crop, box = trained
    scene, true_box = paste(crop, box, (420, 520), (150, 120), 1.0)
    big = cv2.resize(scene, None, fx=2.0, fy=2.0, interpolation=cv2.INTER_LINEAR)
    dets = detect(model, big, DetectConfig(threshold=0.5, max_side=520))
    assert dets.boxes.shape[0] >= 1
    assert float(iou(dets.boxes[0], true_box * 2)) > 0.6
    assert dets.features.positions[:, 0].max() > 520  # features reported in image pixels


def test_save_load_round_trip(trained, tmp_path):
    model, crop, box = trained
    path = tmp_path / "model.npz"
    save(path, model)
    back = load(path)
    assert back.config == model.config
    assert back.object_size == model.object_size
    for name in (
        "codebook",
        "entry_weights",
        "occurrence_boxes",
        "occurrence_scales",
        "occurrence_offsets",
        "occurrence_angles",
        "occurrence_outlines",
        "outlines",
        "occurrence_counts",
    ):
        np.testing.assert_array_equal(
            np.asarray(getattr(back, name)), np.asarray(getattr(model, name))
        )
    scene, _ = paste(crop, box, (420, 520), (150, 120))
    for rotation in (False, True):
        config = DetectConfig(threshold=0.5, rotation_voting=rotation)
        a = detect(model, scene, config)
        b = detect(back, scene, config)
        assert a.boxes.shape[0] >= 1
        np.testing.assert_allclose(a.boxes, b.boxes)
        np.testing.assert_allclose(a.scores, b.scores)
        np.testing.assert_allclose(a.angles, b.angles)


def test_load_errors(trained, tmp_path):
    model, _, _ = trained
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load(tmp_path / "missing.npz")
    (tmp_path / "text.npz").write_text("not a model")
    with pytest.raises(ValueError, match="not an .npz model"):
        load(tmp_path / "text.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="no 'meta' header"):
        load(tmp_path / "other.npz")
    save(tmp_path / "m.npz", model)
    data = dict(np.load(tmp_path / "m.npz"))
    meta = json.loads(str(data["meta"]))
    meta["version"] = 999
    data["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "future.npz", **data)
    with pytest.raises(ValueError, match="format version 999"):
        load(tmp_path / "future.npz")
    # A file of format version 1 (before rotation-aware voting: no orientations, no
    # outlines) is refused with the reason and the remedy.
    old = {k: v for k, v in data.items() if k in ("codebook", "entry_weights", "occurrence_counts")}
    old["occurrence_boxes"], old["occurrence_scales"] = (
        data["occurrence_boxes"],
        data["occurrence_scales"],
    )
    meta["version"] = 1
    old["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "v1.npz", **old)
    with pytest.raises(
        ValueError, match="format version 1, this xrayjax reads versions 2, 3.*retrain"
    ):
        load(tmp_path / "v1.npz")
    # A readable-version file missing the arrays of rotation-aware voting is refused too.
    meta["version"] = 2
    old["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "partial.npz", **old)
    with pytest.raises(ValueError, match="lacks the arrays.*occurrence_offsets"):
        load(tmp_path / "partial.npz")
    meta["version"], meta["format"] = 2, "something-else"
    data["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "foreign.npz", **data)
    with pytest.raises(ValueError, match="not an xrayjax AISM model"):
        load(tmp_path / "foreign.npz")


def test_detect_error_paths_and_input_kinds(trained):
    model, crop, box = trained
    with pytest.raises(ValueError, match="empty"):
        detect(model, np.zeros((0, 10), np.uint8))
    with pytest.raises(ValueError, match="2-D gray"):
        detect(model, np.zeros((4, 5, 6, 7), np.uint8))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        detect(model, np.full((20, 20), 3.0))
    with pytest.raises(ValueError, match="non-finite"):
        detect(model, np.full((20, 20), np.nan))
    # No keypoint in a flat image: no detection, no error.
    flat = detect(model, np.full((120, 160), 200, np.uint8))
    assert flat.boxes.shape == (0, 4) and flat.scores.shape == (0,)
    # 16-bit, RGB and float inputs give the detections of the 8-bit gray image.
    scene, _ = paste(crop, box, (420, 520), (150, 120))
    ref = detect(model, scene, DetectConfig(threshold=0.5))
    for variant in (
        scene.astype(np.uint16) * 257,
        np.repeat(scene[:, :, None], 3, axis=2),
        scene.astype(np.float64) / 255.0,
    ):
        got = detect(model, variant, DetectConfig(threshold=0.5))
        np.testing.assert_allclose(got.boxes, ref.boxes)
        np.testing.assert_allclose(got.scores, ref.scores)


def test_train_errors():
    with pytest.raises(ValueError, match="at least one"):
        train_aism([])
    with pytest.raises(ValueError, match="no SIFT keypoint"):
        train_aism([np.full((60, 80), 200, np.uint8)], TrainConfig(object_size=None))
    with pytest.raises(ValueError, match="crops\\[0\\]"):
        train_aism([np.zeros((0, 5), np.uint8)])


def test_negatives_down_weight_background_words():
    crop, _ = textured_object(5)
    # A negative image made of the same texture elements as the object (no polygon outline).
    rng = np.random.default_rng(7)
    neg = np.full((300, 300), BACKGROUND, np.uint8)
    for _ in range(120):
        x, y = (int(v) for v in rng.integers(0, 300, 2))
        cv2.circle(neg, (x, y), int(rng.integers(3, 9)), int(rng.integers(0, 200)), -1)
    neg = cv2.GaussianBlur(neg, (3, 3), 0.8)
    config = TrainConfig(object_size=None, codebook_size=60)
    plain = train_aism([crop], config)
    weighted = train_aism([crop], config, negatives=[neg])
    w = np.asarray(weighted.entry_weights)
    assert np.all((w >= 0) & (w <= 1)) and w.min() < 0.5
    np.testing.assert_allclose(np.asarray(plain.entry_weights), 1.0)
    # Same codebook (same seed), so the weights are the only difference.
    np.testing.assert_array_equal(np.asarray(plain.codebook), np.asarray(weighted.codebook))


def test_detect_jit_entry_points_reused(trained, caplog):
    model, crop, box = trained
    scene, _ = paste(crop, box, (420, 520), (150, 120))
    detect(model, scene, DetectConfig(threshold=0.5))
    scene2, _ = paste(crop, box, (420, 520), (100, 60))
    caplog.set_level(logging.WARNING, logger="jax")
    with jax.log_compiles():
        detect(model, scene2, DetectConfig(threshold=0.5))
    voting = [
        r
        for r in caplog.records
        if r.getMessage().startswith(f"Compiling jit({cast_votes.__name__})")
    ]
    # Padding to power-of-two buckets: a similar image does not recompile the voting.
    assert len(voting) <= 1


def _overlaps(a, b, merge_iou):
    """The merge rule written out: IoU above `merge_iou`, or `a` mostly inside `b`."""
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    area_a = (a[2] - a[0]) * (a[3] - a[1])
    area_b = (b[2] - b[0]) * (b[3] - b[1])
    inter = w * h
    return inter / (area_a + area_b - inter) > merge_iou or inter / area_a > 0.7


def test_min_support_keeps_modes_with_enough_distinct_keypoints(trained):
    model, crop, box = trained
    scene, true_box = paste(crop, box, (420, 520), (150, 120))
    zero = DetectConfig(threshold=0.0, max_side=None)
    every = detect(model, scene, zero)
    # Distinct supporting keypoints of each detection, counted from the votes.
    counts = [np.unique(np.asarray(every.votes.features)[sup]).size for sup in every.support]
    assert max(counts) >= 10
    for k in (2, 5, 10):
        got = detect(model, scene, dataclasses.replace(zero, min_support=k))
        got_counts = [np.unique(np.asarray(got.votes.features)[s]).size for s in got.support]
        assert min(got_counts) >= k
        # Every unfiltered detection with enough support is kept, or absorbed by a
        # stronger kept one (the greedy merge over the supported candidates).
        for b, sc, c in zip(every.boxes, every.scores, counts, strict=True):
            if c >= k:
                kept = np.abs(got.boxes - b).max(axis=1).min() < 1e-9
                absorbed = any(
                    _overlaps(b, g, zero.merge_iou)
                    for g, gs in zip(got.boxes, got.scores, strict=True)
                    if gs >= sc
                )
                assert kept or absorbed
        # What is kept obeys the merge rule among itself.
        for i in range(len(got.scores)):
            for j in range(i):
                assert not _overlaps(got.boxes[i], got.boxes[j], zero.merge_iou)
    # The object itself survives a high support floor.
    strict = detect(model, scene, dataclasses.replace(zero, min_support=10))
    assert float(iou(strict.boxes[0], true_box)) > 0.6
    # No mode can be supported by more keypoints than the image has.
    n = every.features.n_keypoints
    assert detect(model, scene, dataclasses.replace(zero, min_support=n + 1)).boxes.shape[0] == 0


def test_select_modes_drops_unsupported_modes_before_the_merge():
    boxes = np.array(
        [
            [0.0, 0.0, 100.0, 100.0],  # strong, 2 keypoints
            [10.0, 10.0, 110.0, 110.0],  # overlaps it (IoU 0.68), 12 keypoints
            [300.0, 300.0, 350.0, 350.0],  # apart, 6 keypoints
            [305.0, 305.0, 345.0, 345.0],  # inside the one before, 8 keypoints
        ]
    )
    scores = np.array([2.0, 0.5, 0.3, 0.2])
    support = np.array([2, 12, 6, 8])
    config = DetectConfig(threshold=0.0)
    # Without a floor the strong mode absorbs its neighbour, the third the fourth.
    assert select_modes(boxes, scores, support >= 1, config) == [0, 2]
    # With a floor of 5 the strong mode goes first, so its neighbour is kept.
    assert select_modes(boxes, scores, support >= 5, config) == [1, 2]
    # Of 7 only the fourth: the third no longer absorbs it.
    assert select_modes(boxes, scores, support >= 7, config) == [1, 3]
    # The threshold and the count limit apply after the merge.
    assert select_modes(boxes, scores, support >= 5, DetectConfig(threshold=0.4)) == [1]
    one = DetectConfig(threshold=0.0, max_detections=1)
    assert select_modes(boxes, scores, support >= 5, one) == [1]
    assert select_modes(boxes, scores, np.zeros(4, bool), config) == []


@pytest.mark.parametrize("bad", [0, -1, True])
def test_min_support_errors(trained, bad):
    model, crop, box = trained
    with pytest.raises(ValueError, match="DetectConfig.min_support: expected an integer >= 1"):
        detect(model, crop, DetectConfig(min_support=bad))
