"""The paper's pose database on the twin (a subset of its angles) and the true state of a
twin view."""

import dataclasses

import jax
import numpy as np
import pytest
from jaxtyping import TypeCheckError

from xrayjax import pipelines, sim
from xrayjax.active import PAPER_GAMMA_DEG, paper_state_of_gamma
from xrayjax.detection import (
    AISMModel,
    TrainConfig,
    crop_around,
    estimate_pose,
    reference_features,
    train_aism,
)

RIG = sim.Rig(binning=8)  # 276 x 336
ALPHAS, BETAS, GAMMAS = (150.0, 180.0), (0.0, 60.0), (120.0, 180.0, 240.0)


def _alone(kind="handgun"):
    return sim.make_scene([], threat=sim.procedural_threat(kind), threat_name=kind)


def _render(scene, pose, key=None):
    posed = sim.paper_pose_scene(scene, RIG, *pose)
    image = np.asarray(sim.render(posed, RIG, 0.0, key, quantize=True))
    return crop_around(image, np.asarray(sim.threat_box(posed, RIG, 0.0), float))


@pytest.fixture(scope="module")
def model():
    """A small model (its SIFT settings are what the references need): the handgun face-on."""
    crop = _render(_alone(), (180.0, 0.0, 180.0))
    config = TrainConfig(object_size=None, rotations=(0.0,), flip=False, codebook_size=40)
    return train_aism([crop], config)


@pytest.fixture(scope="module")
def references(model):
    return pipelines.paper_reference_poses(
        "handgun", RIG, model, 0.7, alphas=ALPHAS, betas=BETAS, gammas=GAMMAS
    )


def test_paper_poses_grid():
    poses = pipelines.paper_poses()
    assert len(poses) == 100 and len(set(poses)) == 100
    assert poses[:6] == (
        (120.0, 0.0, 120.0),
        (120.0, 0.0, 150.0),
        (120.0, 0.0, 180.0),
        (120.0, 0.0, 210.0),
        (120.0, 0.0, 240.0),
        (120.0, 30.0, 120.0),
    )
    assert {p[2] for p in poses} == set(PAPER_GAMMA_DEG.values())
    assert pipelines.PAPER_BETAS_DEG == (0.0, 30.0, 60.0, 90.0)
    assert pipelines.paper_poses(ALPHAS, BETAS, GAMMAS) == tuple(
        (a, b, g) for a in ALPHAS for b in BETAS for g in GAMMAS
    )


def test_references_hold_every_pose_with_its_gamma_group(references):
    poses = pipelines.paper_poses(ALPHAS, BETAS, GAMMAS)
    assert len(references) == len(poses) == 12
    assert references.angle_names == ("alpha", "beta", "gamma")
    np.testing.assert_allclose(np.degrees(np.asarray(references.angles)), poses, atol=1e-9)
    # the state of each image is its gamma's group: D1 = 120, GP = 180, D2 = 240
    assert references.states == tuple(paper_state_of_gamma(g) for _, _, g in poses)
    assert set(references.states) == {"D1", "GP", "D2"}
    assert references.library.labels == references.states
    assert references.library.max_distance == 0.7
    assert min(references.n_keypoints) > 0
    assert pipelines.paper_poses_skipped(references, ALPHAS, BETAS, GAMMAS) == ()
    # the grid's other poses are the ones missing
    assert pipelines.paper_poses_skipped(references, ALPHAS, BETAS, (150.0, 180.0)) == tuple(
        (a, b, 150.0) for a in ALPHAS for b in BETAS
    )
    vis = {p: v for p, v in zip(poses, np.asarray(references.visibility), strict=True)}
    assert vis[(180.0, 0.0, 180.0)] == pytest.approx(1.0, abs=1e-9)
    assert vis[(180.0, 0.0, 120.0)] < 0.9
    posed = sim.paper_pose_scene(_alone(), RIG, 150.0, 60.0, 240.0)
    assert vis[(150.0, 60.0, 240.0)] == pytest.approx(float(sim.visibility(posed, RIG, 0.0)))


def test_each_reference_holds_the_descriptors_of_its_render(model, references):
    """Reference k's descriptors are those of an independent render at its pose, and eq. 1
    against the database (brute force set distances) gives the same nearest pose."""
    scene = _alone()
    poses = pipelines.paper_poses(ALPHAS, BETAS, GAMMAS)
    for k in (0, 4, 7, 11):
        f = reference_features(_render(scene, poses[k]), model=model)
        n = references.n_keypoints[k]
        assert f.n_keypoints == n
        np.testing.assert_allclose(
            np.asarray(references.library.descriptors[k, :n]), f.descriptors, atol=1e-6
        )
    # a noisy view at a pose between the references' (alpha 170, beta 10)
    query = _render(scene, (170.0, 10.0, 180.0), jax.random.key(3))
    f = model.sift(query)
    est, state = references.estimate(f)
    desc = np.asarray(references.library.descriptors, float)
    valid = np.asarray(references.library.valid)
    brute = []
    for k in range(len(references)):
        ref = desc[k][valid[k]]
        d = np.linalg.norm(f.descriptors[:, None, :] - ref[None, :, :], axis=2)
        brute.append(0.5 * (d.min(axis=1).mean() + d.min(axis=0).mean()))
    np.testing.assert_allclose(est.distances, brute, atol=1e-4)
    k = int(np.argmin(brute))
    want = (k + 1, references.states[k]) if brute[k] <= 0.7 else (0, "ND")
    assert (est.index, state) == want
    # the distance cut: nothing is accepted below the nearest distance
    strict = dataclasses.replace(references.library, max_distance=float(0.5 * brute[k]))
    assert estimate_pose(strict, f).index == 0


def test_renders_without_keypoints_are_skipped(model, monkeypatch):
    """Renders on which the model finds no keypoint are left out and listed."""
    calls = []
    sift = AISMModel.sift

    def none_on_the_first_and_third(self, image, mask=None):
        # the renders are searched in the order of paper_poses: gamma 120, 180, 240
        f = sift(self, image, mask)
        calls.append(f.n_keypoints)
        return f.select(np.zeros(f.n_keypoints, bool)) if len(calls) in (1, 3) else f

    monkeypatch.setattr(AISMModel, "sift", none_on_the_first_and_third)
    refs = pipelines.paper_reference_poses(
        "razor_blade", RIG, model, 0.7, alphas=(180.0,), betas=(0.0,), gammas=GAMMAS
    )
    assert len(calls) >= 3 and all(n > 0 for n in calls) and len(refs) == 1
    np.testing.assert_allclose(np.degrees(np.asarray(refs.angles)), [[180.0, 0.0, 180.0]])
    assert refs.states == ("GP",)
    assert pipelines.paper_poses_skipped(refs, (180.0,), (0.0,), GAMMAS) == (
        (180.0, 0.0, 120.0),
        (180.0, 0.0, 240.0),
    )

    def none(self, image, mask=None):
        f = sift(self, image, mask)
        return f.select(np.zeros(f.n_keypoints, bool))

    monkeypatch.setattr(AISMModel, "sift", none)
    with pytest.raises(ValueError, match="kind: no render of the razor_blade has a keypoint"):
        pipelines.paper_reference_poses(
            "razor_blade", RIG, model, 0.7, alphas=(180.0,), betas=(0.0,), gammas=(180.0,)
        )


@pytest.mark.parametrize(
    ("gamma", "stage_deg", "want"),
    (
        (180.0, 0.0, "GP"),
        (150.0, 0.0, "DE1"),
        (150.0, -30.0, "D1"),  # Table 2: DE1 -(-30)-> D1
        (120.0, 60.0, "GP"),  # D1 -(+60)-> GP
        (210.0, 30.0, "D2"),  # DE2 -(+30)-> D2
        (240.0, -60.0, "GP"),  # D2 -(-60)-> GP
        (180.0, 180.0, "GP"),  # the back of the plate: a replica
        (180.0, 100.0, "D1"),  # 280 folds to 100, nearest to D1's 120
    ),
)
def test_view_state_follows_the_stage(gamma, stage_deg, want):
    posed = sim.paper_pose_scene(_alone("razor_blade"), RIG, 180.0, 30.0, gamma)
    got = pipelines.paper_view_state(posed, RIG, np.deg2rad(stage_deg))
    g = (gamma + stage_deg) % 360.0
    assert got == paper_state_of_gamma(g) == want


def test_errors_name_the_argument(model):
    with pytest.raises(ValueError, match="kind: expected one of"):
        pipelines.paper_reference_poses("knife", RIG, model, 0.7)
    # wrong types: the run-time type checks (on in the tests) or our own checks
    with pytest.raises((TypeError, TypeCheckError), match="rig"):
        pipelines.paper_reference_poses("handgun", None, model, 0.7)
    with pytest.raises((TypeError, TypeCheckError), match="model"):
        pipelines.paper_reference_poses("handgun", RIG, "model", 0.7)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="max_distance: expected a positive"):
            pipelines.paper_reference_poses("handgun", RIG, model, bad)
    with pytest.raises(ValueError, match="alphas: expected at least one angle"):
        pipelines.paper_reference_poses("handgun", RIG, model, 0.7, alphas=())
    with pytest.raises(ValueError, match="betas: expected finite angles"):
        pipelines.paper_reference_poses("handgun", RIG, model, 0.7, betas=(0.0, float("nan")))
    with pytest.raises((ValueError, TypeCheckError), match="gammas"):
        pipelines.paper_reference_poses("handgun", RIG, model, 0.7, gammas=180.0)
    with pytest.raises((TypeError, TypeCheckError), match="references"):
        pipelines.paper_poses_skipped("refs")


def test_family_members_are_rendered_member_by_member(model):
    members = [sim.draw_threat("handgun", 60000), sim.draw_threat("handgun", 60001)]
    grid = {"alphas": (180.0,), "betas": (0.0,), "gammas": (150.0, 180.0)}
    refs = pipelines.paper_reference_poses("handgun", RIG, model, 0.7, **grid, threats=members)
    assert len(refs) == 4
    np.testing.assert_allclose(
        np.degrees(np.asarray(refs.angles)), [[180.0, 0.0, 150.0], [180.0, 0.0, 180.0]] * 2
    )
    assert refs.states == ("DE1", "GP", "DE1", "GP")
    # member by member: the first two are the first member's own database
    first = pipelines.paper_reference_poses("handgun", RIG, model, 0.7, **grid, threats=members[:1])
    assert refs.n_keypoints[:2] == first.n_keypoints
    # a render of the member itself (independently of the database) matches it best
    scene = sim.make_scene([], threat=members[1], threat_name="handgun")
    crop = _render(scene, (180.0, 0.0, 180.0))
    estimate = estimate_pose(refs.library, reference_features(crop, model=model))
    assert int(estimate.index) == 4  # 1-based: the fourth reference
    with pytest.raises(ValueError, match="threats: expected a non-empty sequence"):
        pipelines.paper_reference_poses("handgun", RIG, model, 0.7, **grid, threats=[])
    with pytest.raises(ValueError, match="threats: expected a non-empty sequence"):
        pipelines.paper_reference_poses(
            "handgun", RIG, model, 0.7, **grid, threats=[sim.procedural_threat("handgun")]
        )
