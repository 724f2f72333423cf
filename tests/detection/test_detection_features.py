"""SIFT arrays, RootSIFT, input conversion, k-means and pose estimation (eq. 1)."""

import itertools

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from xrayjax.detection import PoseLibrary, estimate_pose, kmeans, set_distance, sift, to_gray8


def _texture(seed, shape=(160, 200)):
    rng = np.random.default_rng(seed)
    img = np.full(shape, 210, np.uint8)
    for _ in range(25):
        x, y = int(rng.integers(0, shape[1])), int(rng.integers(0, shape[0]))
        if rng.uniform() < 0.5:
            cv2.circle(img, (x, y), int(rng.integers(4, 14)), int(rng.integers(0, 150)), -1)
        else:
            cv2.rectangle(
                img,
                (x, y),
                (x + int(rng.integers(6, 30)), y + int(rng.integers(4, 12))),
                int(rng.integers(0, 150)),
                -1,
            )
    return cv2.GaussianBlur(img, (3, 3), 0.8)


def test_sift_matches_opencv_and_rootsift_definition():
    img = _texture(0)
    plain = sift(img, root=False)
    root = sift(img, root=True)
    kps, desc = cv2.SIFT_create().detectAndCompute(img, None)
    assert plain.n_keypoints == len(kps) > 10
    np.testing.assert_allclose(plain.positions, np.array([k.pt for k in kps]), atol=1e-4)
    np.testing.assert_allclose(plain.scales, [k.size for k in kps], rtol=1e-6)
    np.testing.assert_allclose(np.rad2deg(plain.orientations), [k.angle for k in kps], atol=1e-3)
    np.testing.assert_allclose(
        plain.descriptors, desc / np.linalg.norm(desc, axis=1, keepdims=True), atol=1e-6
    )
    np.testing.assert_allclose(
        root.descriptors, np.sqrt(desc / desc.sum(axis=1, keepdims=True)), atol=1e-6
    )
    np.testing.assert_allclose(np.linalg.norm(root.descriptors, axis=1), 1.0, atol=1e-5)


@pytest.mark.parametrize("angle", [30.0, -75.0, 120.0])
def test_sift_orientation_turns_with_the_content_in_pixel_axes(angle):
    # The image turned about its centre: a point p goes to A p + t. Matched keypoints
    # (same place after the map, same size) have orientations that differ by the content's
    # rotation beta in pixel axes (x right, y down), where A = [[cos b, -sin b], [sin b, cos b]].
    img = cv2.copyMakeBorder(_texture(3), 60, 60, 60, 60, cv2.BORDER_CONSTANT, value=210)
    h, w = img.shape
    r = cv2.getRotationMatrix2D((w / 2, h / 2), angle, 1.0)
    turned = cv2.warpAffine(img, r, (w, h), flags=cv2.INTER_LINEAR, borderValue=210)
    beta = np.arctan2(r[1, 0], r[0, 0])
    assert beta == pytest.approx(np.deg2rad(-angle))
    a, b = sift(img), sift(turned)
    mapped = a.positions @ r[:, :2].T + r[:, 2]
    near = np.linalg.norm(mapped[:, None, :] - b.positions[None, :, :], axis=2) < 0.7
    near &= np.abs(b.scales[None, :] - a.scales[:, None]) < 0.1 * a.scales[:, None]
    rows = near.any(axis=1)
    assert rows.sum() > 15

    def error(hypothesis):
        # OpenCV gives a keypoint one copy per strong orientation: the best copy counts.
        d = b.orientations[None, :] - a.orientations[:, None] - hypothesis
        d = np.abs((d + np.pi) % (2 * np.pi) - np.pi)
        return np.median(np.where(near, d, np.inf)[rows].min(axis=1))

    assert error(beta) < np.deg2rad(3.0)
    assert error(-beta) > np.deg2rad(15.0)


def test_sift_mask_and_empty():
    img = _texture(1)
    mask = np.zeros(img.shape, np.uint8)
    mask[:, :100] = 1
    f = sift(img, mask)
    assert f.n_keypoints > 0 and f.positions[:, 0].max() < 100
    flat = sift(np.full((50, 60), 128, np.uint8))
    assert (
        flat.n_keypoints == 0
        and flat.descriptors.shape == (0, 128)
        and flat.positions.shape == (0, 2)
    )
    with pytest.raises(ValueError, match="mask"):
        sift(img, np.ones((3, 3)))
    with pytest.raises(ValueError, match="empty"):
        sift(np.zeros((0, 0), np.uint8))


def test_to_gray8_input_kinds():
    img = _texture(2)
    np.testing.assert_array_equal(to_gray8(img.astype(np.uint16) * 257), img)
    np.testing.assert_array_equal(to_gray8(np.stack([img] * 3, axis=2)), img)
    np.testing.assert_array_equal(to_gray8(np.dstack([img] * 3 + [np.full_like(img, 255)])), img)
    np.testing.assert_array_equal(to_gray8(img / 255.0), img)
    np.testing.assert_array_equal(to_gray8(jnp.asarray(img)), img)
    rgb = np.zeros((4, 4, 3), np.uint8)
    rgb[..., 0] = 100  # red only: luminance 0.299 * 100
    np.testing.assert_array_equal(to_gray8(rgb), 30)
    with pytest.raises(ValueError, match="unsupported dtype"):
        to_gray8(np.zeros((4, 4), np.complex64))


def _brute_force_kmeans_objective(x, labels, k):
    return sum(
        np.sum((x[labels == j] - x[labels == j].mean(axis=0)) ** 2)
        for j in range(k)
        if np.any(labels == j)
    )


def test_kmeans_against_brute_force_on_small_data():
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0], [5.0, 5.0], [0.0, 6.0]])
    x = np.concatenate([c + rng.normal(0, 0.6, (4, 2)) for c in centres])  # 12 points, 3 blobs
    res = kmeans(jax.random.key(0), jnp.asarray(x), 3)
    labels = np.asarray(res.labels)
    c = np.asarray(res.centres)
    # Labels are the brute-force nearest centres, and centres are the means of their points.
    d = ((x[:, None, :] - c[None, :, :]) ** 2).sum(-1)
    np.testing.assert_array_equal(labels, d.argmin(axis=1))
    for j in range(3):
        np.testing.assert_allclose(c[j], x[labels == j].mean(axis=0), atol=1e-9)
    assert float(res.inertia) == pytest.approx(d.min(axis=1).sum())
    # Brute force over every single-point move: none lowers the objective.
    best = _brute_force_kmeans_objective(x, labels, 3)
    for i, j in itertools.product(range(12), range(3)):
        other = labels.copy()
        other[i] = j
        assert _brute_force_kmeans_objective(x, other, 3) >= best - 1e-9
    # And it recovers the true blobs.
    truth = np.repeat(np.arange(3), 4)
    assert len({(int(a), int(b)) for a, b in zip(labels, truth, strict=True)}) == 3


def test_kmeans_exhaustive_tiny():
    # 7 points in 1-D, k = 2: try every 2-partition.
    x = np.array([[0.0], [0.5], [1.1], [4.0], [4.2], [9.0], [9.5]])
    best = min(
        _brute_force_kmeans_objective(x, np.array(bits), 2)
        for bits in itertools.product(range(2), repeat=7)
        if 0 < sum(bits) < 7
    )
    results = [float(kmeans(jax.random.key(s), jnp.asarray(x), 2).inertia) for s in range(4)]
    assert min(results) == pytest.approx(best)


def test_kmeans_errors_and_chunked_assignment():
    with pytest.raises(ValueError, match="k:"):
        kmeans(jax.random.key(0), jnp.zeros((3, 2)), 5)
    with pytest.raises(ValueError, match="non-finite"):
        kmeans(jax.random.key(0), jnp.full((3, 2), jnp.nan), 2)
    # More points than one assignment chunk: labels still the nearest centres.
    rng = np.random.default_rng(1)
    x = rng.normal(size=(5000, 8)).astype(np.float32)
    res = kmeans(jax.random.key(1), jnp.asarray(x), 7, max_iter=5)
    c = np.asarray(res.centres)
    d = ((x[:, None, :] - c[None, :, :]) ** 2).sum(-1)
    assert np.mean(np.asarray(res.labels) == d.argmin(axis=1)) > 0.999  # float32 ties


def test_set_distance_hand_computed_and_symmetric():
    e = np.eye(128, dtype=np.float64)
    a = jnp.asarray(e[:2])
    b = jnp.asarray(e[[0, 2, 3]])
    va, vb = jnp.ones(2, bool), jnp.ones(3, bool)
    # A->B: 0 and sqrt 2; B->A: 0, sqrt 2, sqrt 2.
    want = 0.5 * (np.sqrt(2) / 2 + 2 * np.sqrt(2) / 3)
    assert float(set_distance(a, va, b, vb)) == pytest.approx(want)
    assert float(set_distance(b, vb, a, va)) == pytest.approx(want)
    # Padding rows are ignored.
    bp = jnp.concatenate([b, jnp.zeros((2, 128))])
    assert float(
        set_distance(a, va, bp, jnp.array([True, True, True, False, False]))
    ) == pytest.approx(want)


def test_pose_picks_right_reference():
    refs = [sift(_texture(s)) for s in (10, 11, 12)]
    library = PoseLibrary.from_features(refs, labels=("DE1", "D1", "GP"), max_distance=0.6)
    # The second reference seen again slightly rotated and noisier.
    img = _texture(11)
    rot = cv2.warpAffine(
        img, cv2.getRotationMatrix2D((100, 80), 8, 1.0), (200, 160), borderValue=210
    )
    noisy = np.clip(rot + np.random.default_rng(0).normal(0, 3, rot.shape), 0, 255).astype(np.uint8)
    est = estimate_pose(library, sift(noisy))
    assert est.index == 2 and library.labels[est.index - 1] == "D1"
    assert est.distance == pytest.approx(est.distances.min())
    assert est.distances[1] < 0.8 * np.delete(est.distances, 1).min()
    # Too far from every reference: no pose (index 0).
    strict = PoseLibrary.from_features(refs, max_distance=0.5 * float(est.distances.min()))
    assert estimate_pose(strict, sift(noisy)).index == 0
    # No keypoint: no pose.
    none = estimate_pose(library, np.zeros((0, 128), np.float32))
    assert none.index == 0 and np.isinf(none.distance)
    with pytest.raises(ValueError, match="references"):
        PoseLibrary.from_features([])
    with pytest.raises(ValueError, match="128"):
        estimate_pose(library, np.zeros((3, 64)))
