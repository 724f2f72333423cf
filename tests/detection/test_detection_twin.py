"""Detection and pose estimation on digital-twin renders: reference poses rendered at known
stage angles, "no pose" in a threat-free bag, and a model trained on twin renders of the
threat alone that finds it in a twin bag at a good pose."""

import cv2
import jax
import numpy as np
import pytest

from xrayjax import sim
from xrayjax.detection import (
    POSE_STATES,
    DetectConfig,
    ReferencePoses,
    TrainConfig,
    detect,
    estimate_pose,
    pose_state,
    reference_poses,
    sift,
    train_aism,
)
from xrayjax.evaluation import iou

RIG = sim.Rig()
REFERENCE_DEG = (0.0, 25.0, 45.0, 60.0, 75.0)


def _crop(image, box, margin=0.2):
    x1, y1, x2, y2 = (float(v) for v in box)
    mw, mh = margin * (x2 - x1) + 4, margin * (y2 - y1) + 4
    h, w = image.shape
    return image[
        int(max(y1 - mh, 0)) : int(min(y2 + mh + 1, h)),
        int(max(x1 - mw, 0)) : int(min(x2 + mw + 1, w)),
    ]


@pytest.fixture(scope="module")
def handgun_alone():
    """The procedural handgun alone (face-on at gamma = 0): render(gamma_deg, tilt_deg, key)
    -> (crop around its box, visibility)."""
    scene = sim.make_scene([], threat=sim.procedural_threat("handgun"), threat_name="handgun")

    def render(gamma_deg, tilt_deg=0.0, key=None):
        g, t = np.deg2rad(gamma_deg), np.deg2rad(tilt_deg)
        image = np.asarray(sim.render(scene, RIG, g, key, tilt=t, quantize=True))
        box = np.asarray(sim.threat_box(scene, RIG, g, t))
        return _crop(image, box), float(sim.visibility(scene, RIG, g, t))

    return render


@pytest.fixture(scope="module")
def references(handgun_alone):
    renders = [handgun_alone(g) for g in REFERENCE_DEG]
    return reference_poses(
        [image for image, _ in renders],
        np.deg2rad(np.asarray(REFERENCE_DEG)),
        visibility=np.asarray([v for _, v in renders]),
        max_distance=0.5,
    )


def test_pose_state_hand_computed():
    deg = np.deg2rad
    assert pose_state(deg(10.0), 0.95) == "GP"
    assert pose_state(deg(-40.0), 0.90) == "GP"  # the threshold itself is good
    assert pose_state(deg(50.0), 0.75) == "D1"
    assert pose_state(deg(-50.0), 0.75) == "D2"
    assert pose_state(deg(80.0), 0.30) == "DE1"
    assert pose_state(deg(-80.0), 0.30) == "DE2"
    # Seen from the back: 190 degrees is 10 degrees past face-on, 170 is 10 before it.
    assert pose_state(deg(190.0), 0.75) == "D1"
    assert pose_state(deg(170.0), 0.75) == "D2"
    assert pose_state(deg(100.0), 0.3, good_visibility=0.5, edge_visibility=0.2) == "D2"
    assert set(POSE_STATES) == {"DE1", "D1", "DE2", "D2", "GP", "ND"}
    with pytest.raises(ValueError, match="visibility"):
        pose_state(0.0, float("nan"))
    with pytest.raises(ValueError, match="gamma"):
        pose_state(float("inf"), 1.0)
    with pytest.raises(ValueError, match="edge_visibility"):
        pose_state(0.0, 1.0, good_visibility=0.5, edge_visibility=0.6)


def test_references_carry_angles_visibility_and_states(references):
    assert isinstance(references, ReferencePoses) and len(references) == 5
    rows = references.rows()
    assert [r["index"] for r in rows] == [1, 2, 3, 4, 5]
    np.testing.assert_allclose([r["gamma_deg"] for r in rows], REFERENCE_DEG, atol=1e-9)
    assert all(r["tilt_deg"] == 0.0 for r in rows)
    vis = np.asarray(references.visibility)
    # Face-on sees the whole plate; turning it 75 degrees hides much of it.
    assert vis[0] == pytest.approx(1.0, abs=0.02)
    assert vis[-1] < 0.75 * vis[0]
    assert references.states[0] == "GP"
    assert references.states == tuple(
        pose_state(np.deg2rad(g), v) for g, v in zip(REFERENCE_DEG, vis, strict=True)
    )
    assert references.library.labels == references.states
    assert references.state_of(0) == "ND"
    assert references.state_of(1) == "GP"
    with pytest.raises(ValueError, match="index"):
        references.state_of(6)


@pytest.mark.parametrize("query_deg, want", [(5.0, 1), (30.0, 2), (50.0, 3), (65.0, 4), (80.0, 5)])
def test_pose_of_a_noisy_rerender_is_the_nearest_reference(
    handgun_alone, references, query_deg, want
):
    image, _ = handgun_alone(query_deg, 0.0, jax.random.key(int(query_deg)))
    est, state = references.estimate(sift(image))
    assert est.index == want, est.distances
    assert state == references.states[want - 1]
    # The other references are clearly farther away.
    others = np.delete(est.distances, want - 1)
    assert est.distances[want - 1] < others.min()
    assert est.distance < references.library.max_distance


def test_threat_free_bag_has_no_pose(references):
    bag = sim.make_bag(jax.random.key(1001), threat=None, textures="procedural")
    image = np.asarray(sim.render(bag, RIG, 0.0, jax.random.key(0), quantize=True))
    features = sift(image)
    assert features.n_keypoints > 100
    est, state = references.estimate(features)
    assert est.index == 0 and state == "ND"
    assert est.distances.min() > references.library.max_distance
    # the same through the plain library
    assert estimate_pose(references.library, features).index == 0


def _rectangle(width: int, seed: int) -> np.ndarray:
    """A dark textured rectangle, 60 pixels high, on a flat background of 230."""
    rng = np.random.default_rng(seed)
    image = np.full((120, 40 + width), 230, np.uint8)
    image[30:90, 20 : 20 + width] = 50
    for _ in range(width // 6):
        x, y = int(rng.integers(24, 16 + width)), int(rng.integers(34, 86))
        cv2.circle(image, (x, y), int(rng.integers(2, 5)), int(rng.integers(120, 200)), -1)
    return cv2.GaussianBlur(image, (3, 3), 0.8)


def test_default_visibility_is_the_area_ratio_and_errors():
    images = [_rectangle(120, 0), _rectangle(60, 1), _rectangle(30, 2)]
    refs = reference_poses(images, np.deg2rad([0.0, 60.0, -75.0]))
    # Segmented areas 60 x 120, 60 x 60, 60 x 30 (up to the edge pixels).
    np.testing.assert_allclose(np.asarray(refs.visibility), [1.0, 0.5, 0.25], atol=0.03)
    assert refs.states == ("GP", "DE1", "DE2")
    np.testing.assert_allclose(np.asarray(refs.angles)[:, 1], 0.0)
    tilted = reference_poses(images, np.deg2rad([[0.0, 10.0], [60.0, 0.0], [0.0, -10.0]]))
    np.testing.assert_allclose(np.degrees(np.asarray(tilted.angles))[:, 1], [10.0, 0.0, -10.0])
    named = reference_poses(images, np.zeros(3), states=("GP", "D1", "DE1"), visibility=np.ones(3))
    assert named.states == ("GP", "D1", "DE1")
    with pytest.raises(ValueError, match="images"):
        reference_poses([], np.zeros(0))
    with pytest.raises(ValueError, match="angles"):
        reference_poses(images, np.zeros(2))
    with pytest.raises(ValueError, match="angles"):
        reference_poses(images, np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="visibility"):
        reference_poses(images, np.zeros(3), visibility=np.array([1.0, -1.0, 0.5]))
    with pytest.raises(ValueError, match="states"):
        reference_poses(images, np.zeros(3), states=("GP",))
    with pytest.raises(ValueError, match="masks"):
        reference_poses(images, np.zeros(3), masks=[np.ones((2, 2))] * 3)
    with pytest.raises(ValueError, match=r"images\[1\]"):
        reference_poses([images[0], np.full((50, 50), 200, np.uint8)], np.zeros(2))


def test_model_trained_on_twin_renders_finds_the_handgun_in_a_twin_bag(handgun_alone):
    # Training: the handgun alone, face-on, turned and tilted, with in-plane rotated and
    # mirrored copies.
    crops = [
        handgun_alone(g, t, jax.random.key(i))[0]
        for i, (g, t) in enumerate([(0.0, 0.0), (25.0, 0.0), (0.0, 20.0)])
    ]
    config = TrainConfig(
        object_size=None,
        rotations=tuple(float(a) for a in range(0, 360, 45)),
        flip=True,
        codebook_size=600,
    )
    model = train_aism(crops, config)
    # A development bag of the twin, viewed at a good pose of its handgun.
    bag = sim.make_bag(jax.random.key(2003), threat="handgun", textures="procedural")
    gamma = np.deg2rad(180.0)
    assert float(sim.visibility(bag, RIG, gamma)) > 0.9
    image = np.asarray(sim.render(bag, RIG, gamma, jax.random.key(7), quantize=True))
    truth = np.asarray(sim.threat_box(bag, RIG, gamma))
    found = detect(
        model,
        image,
        DetectConfig(threshold=0.0, scale_range=(0.75, 1.35), bandwidth=0.08, match_distance=0.5),
    )
    assert found.boxes.shape[0] >= 1
    assert float(iou(found.boxes[0], truth)) > 0.3
    # and it stands out from the clutter's modes
    assert found.scores[0] > 2.0 * found.scores[1]
