"""Reference poses with named angles (the paper's alpha, beta, gamma) and the descriptor set
of one reference image, on synthetic images."""

import cv2
import numpy as np
import pytest

from xrayjax.detection import (
    ReferencePoses,
    estimate_pose,
    reference_features,
    reference_poses,
    segment_object,
    sift,
)


def _rectangle(width: int, seed: int) -> np.ndarray:
    """A dark textured rectangle, 60 pixels high, on a flat background of 230."""
    rng = np.random.default_rng(seed)
    image = np.full((120, 40 + width), 230, np.uint8)
    image[30:90, 20 : 20 + width] = 50
    for _ in range(width // 6):
        x, y = int(rng.integers(24, 16 + width)), int(rng.integers(34, 86))
        cv2.circle(image, (x, y), int(rng.integers(2, 5)), int(rng.integers(120, 200)), -1)
    return cv2.GaussianBlur(image, (3, 3), 0.8)


IMAGES = [_rectangle(120, 0), _rectangle(60, 1), _rectangle(30, 2)]
PAPER_DEG = np.array([[180.0, 0.0, 180.0], [150.0, 30.0, 120.0], [240.0, 90.0, 210.0]])


def test_named_angles_are_kept_and_listed():
    refs = reference_poses(
        IMAGES,
        np.deg2rad(PAPER_DEG),
        states=("GP", "D1", "DE2"),
        angle_names=("alpha", "beta", "gamma"),
    )
    assert isinstance(refs, ReferencePoses) and len(refs) == 3
    assert refs.angle_names == ("alpha", "beta", "gamma")
    assert refs.states == refs.library.labels == ("GP", "D1", "DE2")
    np.testing.assert_allclose(np.degrees(np.asarray(refs.angles)), PAPER_DEG, atol=1e-12)
    rows = refs.rows()
    assert [(r["alpha_deg"], r["beta_deg"], r["gamma_deg"]) for r in rows] == [
        pytest.approx(tuple(p)) for p in PAPER_DEG
    ]
    assert all("tilt_deg" not in r for r in rows)
    assert [r["state"] for r in rows] == ["GP", "D1", "DE2"]
    # a single named angle from a 1D array
    one = reference_poses(IMAGES, np.zeros(3), states=("GP",) * 3, angle_names=("gamma",))
    assert np.asarray(one.angles).shape == (3, 1) and "gamma_deg" in one.rows()[0]


def test_default_angles_are_unchanged():
    refs = reference_poses(IMAGES, np.deg2rad([0.0, 60.0, -75.0]))
    assert refs.angle_names == ("gamma", "tilt")
    assert np.asarray(refs.angles).shape == (3, 2)
    assert set(refs.rows()[0]) == {
        "index",
        "gamma_deg",
        "tilt_deg",
        "visibility",
        "state",
        "n_keypoints",
    }
    assert refs.states == ("GP", "DE1", "DE2")


def test_reference_features_are_what_the_references_hold():
    """Each reference's descriptors are `reference_features` of its image: the SIFT keypoints
    of the whole image that lie on or near the object (an independent selection by
    position from the mask grown by 4% of the object's size)."""
    refs = reference_poses(IMAGES, np.zeros(3))
    for k, image in enumerate(IMAGES):
        f = reference_features(image)
        n = refs.n_keypoints[k]
        assert f.n_keypoints == n > 0
        np.testing.assert_allclose(
            np.asarray(refs.library.descriptors[k, :n]), f.descriptors, atol=1e-6
        )
        assert not np.any(np.asarray(refs.library.valid[k, n:]))
        # brute force: the keypoints of the whole image inside the grown mask
        mask = segment_object(image)
        ys, xs = np.nonzero(mask)
        size = max(np.ptp(xs) + 1, np.ptp(ys) + 1)
        grow = max(3, int(0.04 * size)) | 1
        near = cv2.dilate(mask.astype(np.uint8), np.ones((grow, grow), np.uint8)) > 0
        every = sift(image)
        every = every.select(every.scales >= 3.0)  # reference_poses' min_keypoint_scale
        pts = np.rint(every.positions).astype(int)
        inside = near[
            np.clip(pts[:, 1], 0, near.shape[0] - 1), np.clip(pts[:, 0], 0, near.shape[1] - 1)
        ]
        assert abs(int(inside.sum()) - f.n_keypoints) <= max(2, f.n_keypoints // 10)
        # the reference's own descriptors are nearest to it (eq. 1, distance 0 up to
        # float32 cancellation in |a|^2 + |b|^2 - 2 a.b)
        est = estimate_pose(refs.library, f)
        assert est.index == k + 1 and est.distance < 1e-3
    # a given mask is used as it is
    mask = np.zeros(IMAGES[0].shape, bool)
    mask[30:90, 20:80] = True
    assert 0 < reference_features(IMAGES[0], mask).n_keypoints < refs.n_keypoints[0]


def test_errors_name_the_argument():
    with pytest.raises(ValueError, match="states: expected 3 names .* angle_names"):
        reference_poses(IMAGES, np.zeros((3, 3)), angle_names=("alpha", "beta", "gamma"))
    with pytest.raises(ValueError, match=r"angles: expected shape \(3, 3\)"):
        reference_poses(
            IMAGES, np.zeros((3, 2)), states=("GP",) * 3, angle_names=("alpha", "beta", "gamma")
        )
    with pytest.raises(ValueError, match=r"angles: expected shape \(3,\) or \(3, 2\)"):
        reference_poses(IMAGES, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="angle_names: expected distinct names"):
        reference_poses(IMAGES, np.zeros((3, 2)), states=("GP",) * 3, angle_names=("a", "a"))
    with pytest.raises(ValueError, match="angle_names: expected distinct names"):
        reference_poses(IMAGES, np.zeros((3, 0)), states=("GP",) * 3, angle_names=())
    with pytest.raises(ValueError, match="mask: expected shape"):
        reference_features(IMAGES[0], np.ones((2, 2)))
    with pytest.raises(ValueError, match="image: no object stands out"):
        reference_features(np.full((50, 50), 200, np.uint8))
