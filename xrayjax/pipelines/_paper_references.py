"""The paper's pose database on the twin (PAPER.md, Method 2-3): the threat alone rendered at
alpha, gamma in {120, ..., 240} and beta in {0, 30, 60, 90} degrees, each image's state given
by its gamma group, and the true state of a twin view."""

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from xrayjax import sim
from xrayjax.active import paper_state_of_gamma
from xrayjax.detection import (
    AISMModel,
    ReferencePoses,
    crop_around,
    reference_features,
    reference_poses,
    segment_object,
)

PAPER_ALPHAS_DEG = (120.0, 150.0, 180.0, 210.0, 240.0)
"""The paper's rotations alpha (degrees) of the reference poses."""
PAPER_BETAS_DEG = (0.0, 30.0, 60.0, 90.0)
"""The paper's rotations beta (degrees): the main quadrant (other quadrants are replicas)."""
PAPER_GAMMAS_DEG = (120.0, 150.0, 180.0, 210.0, 240.0)
"""The paper's rotations gamma (degrees) about the stage axis; one state per gamma."""


def _angles(values, name) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"{name}: expected a sequence of angles in degrees, got {values!r}"
        ) from err
    if not out:
        raise ValueError(f"{name}: expected at least one angle")
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name}: expected finite angles in degrees, got {out}")
    return out


def paper_poses(
    alphas: Sequence[float] = PAPER_ALPHAS_DEG,
    betas: Sequence[float] = PAPER_BETAS_DEG,
    gammas: Sequence[float] = PAPER_GAMMAS_DEG,
) -> tuple[tuple[float, float, float], ...]:
    """Every pose (alpha, beta, gamma) in degrees of the grid, alpha slowest, gamma fastest
    (by default the paper's 100 poses)."""
    alphas = _angles(alphas, "alphas")
    betas = _angles(betas, "betas")
    gammas = _angles(gammas, "gammas")
    return tuple((a, b, g) for a in alphas for b in betas for g in gammas)


def paper_poses_skipped(
    references: ReferencePoses,
    alphas: Sequence[float] = PAPER_ALPHAS_DEG,
    betas: Sequence[float] = PAPER_BETAS_DEG,
    gammas: Sequence[float] = PAPER_GAMMAS_DEG,
) -> tuple[tuple[float, float, float], ...]:
    """The poses of the grid (`paper_poses`) that `paper_reference_poses` left out (no
    object standing out, or no keypoint on it): those with no reference within 1e-3 degrees
    (the references' angles may be float32 radians). For a database of several family
    members (`threats`), the poses that no member kept.
    """
    if not isinstance(references, ReferencePoses):
        raise TypeError(f"references: expected ReferencePoses, got {type(references).__name__}")
    if references.angle_names != ("alpha", "beta", "gamma"):
        raise ValueError(
            "references: expected the paper's angles ('alpha', 'beta', 'gamma'), got "
            f"{references.angle_names}"
        )
    kept = np.degrees(np.asarray(references.angles, float))
    return tuple(
        pose
        for pose in paper_poses(alphas, betas, gammas)
        if not np.any(np.all(np.abs(kept - np.asarray(pose)) < 1e-3, axis=1))
    )


def paper_reference_poses(
    kind: str,
    rig: sim.Rig,
    model: AISMModel,
    max_distance: float,
    alphas: Sequence[float] = PAPER_ALPHAS_DEG,
    betas: Sequence[float] = PAPER_BETAS_DEG,
    gammas: Sequence[float] = PAPER_GAMMAS_DEG,
    threats: Sequence[Any] | None = None,
) -> ReferencePoses:
    """The paper's pose database (eq. 1's f_k) on the twin: the procedural threat `kind`
    alone, noise-free, at every paper pose (alpha, beta, gamma) (`sim.paper_pose_scene`, our
    convention; stage angle 0), cut out around its box (`crop_around`); each reference's
    state is its gamma's group (`xrayjax.active.paper_state_of_gamma`: D1 = 120, DE1 = 150,
    GP = 180, DE2 = 210, D2 = 240 degrees). Renders whose object does not stand out or has no
    keypoint (with the model's SIFT settings) are left out (`paper_poses_skipped` lists
    them).

    Host code around the jitted renderer (about 0.5 s per pose on a CPU).

    **Arguments:**

    - `kind`: a threat of `sim.THREATS`.
    - `rig`: the twin rig.
    - `model`: the `AISMModel` whose detections' poses are estimated (its SIFT settings).
    - `max_distance`: the set distance above which eq. 1 gives no pose (state ND).
    - `alphas`, `betas`, `gammas`: the angles in degrees (by default the paper's: 100 poses).
    - `threats`: instead of the procedural threat, these members of `kind`'s threat family
      (`sim.draw_threat`), each at every pose (member by member), so that the poses of a
      family's detections are estimated against several of its shapes.

    **Returns:** the `ReferencePoses` in the order of `paper_poses` (gamma fastest): angles
    `(R, 3)` (alpha, beta, gamma) in radians with `angle_names` ("alpha", "beta", "gamma"),
    states the gamma groups, visibility `sim.visibility` of each render.
    """
    if kind not in sim.THREATS:
        raise ValueError(f"kind: expected one of {sim.THREATS}, got {kind!r}")
    if not isinstance(rig, sim.Rig):
        raise TypeError(f"rig: expected a sim.Rig, got {type(rig).__name__}")
    if not isinstance(model, AISMModel):
        raise TypeError(f"model: expected an AISMModel, got {type(model).__name__}")
    max_distance = float(max_distance)
    if not max_distance > 0:  # inf accepts every pose
        raise ValueError(f"max_distance: expected a positive set distance, got {max_distance}")
    if threats is None:
        threats = [sim.procedural_threat(kind)]
    else:
        threats = list(threats)
        if not threats or not all(isinstance(t, sim.Assembly) for t in threats):
            raise ValueError(
                "threats: expected a non-empty sequence of family members (sim.draw_threat), "
                f"got {[type(t).__name__ for t in threats]}"
            )
    images, masks, angles, states, vis = [], [], [], [], []
    poses = [(threat, pose) for threat in threats for pose in paper_poses(alphas, betas, gammas)]
    for threat, (alpha, beta, gamma) in poses:
        alone = sim.make_scene([], threat=threat, threat_name=kind)
        scene = sim.paper_pose_scene(alone, rig, alpha, beta, gamma)
        image = np.asarray(sim.render(scene, rig, 0.0, None, quantize=True))
        crop = crop_around(image, np.asarray(sim.threat_box(scene, rig, 0.0), float))
        mask = segment_object(crop)
        if (
            not mask.any()
            or mask.all()
            or reference_features(crop, mask, model=model).n_keypoints == 0
        ):
            continue
        images.append(crop)
        masks.append(mask)
        angles.append((alpha, beta, gamma))
        states.append(paper_state_of_gamma(gamma))
        vis.append(float(sim.visibility(scene, rig, 0.0)))
    if not images:
        raise ValueError(f"kind: no render of the {kind} has a keypoint with the model's settings")
    references = reference_poses(
        images,
        np.deg2rad(np.asarray(angles, float)),
        visibility=np.asarray(vis),
        states=states,
        masks=masks,
        model=model,
        max_distance=max_distance,
        angle_names=("alpha", "beta", "gamma"),
    )
    return references


def paper_view_state(scene: sim.Scene, rig: sim.Rig, stage_gamma: Any, tilt: Any = 0.0) -> str:
    """The true state of a twin view of a scene's threat: the group of the gamma of its paper
    pose (`xrayjax.active.paper_state_of_gamma` of `sim.paper_pose_angles`' gamma).

    **Arguments:** `scene` (with a threat), `rig`, `stage_gamma` and `tilt` in radians.

    **Returns:** one of "D1", "DE1", "GP", "DE2", "D2".
    """
    gamma = float(sim.paper_pose_angles(scene, rig, stage_gamma, tilt)[2])
    return paper_state_of_gamma(gamma)
