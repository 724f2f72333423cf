"""Recorded sequences of digital-twin bags: the paper's protocol of sec. 4 (a bag turned in 180
steps of 2 degrees) rendered by the twin, with exact projection matrices, ground-truth boxes
and the true pose state of the threat in every view."""

from collections.abc import Callable

import jax
import numpy as np

from xrayjax import sim
from xrayjax.detection import DetectConfig, Detections, detect

from ._paper_references import paper_view_state
from ._sequences import RecordedSequence, record_sequence
from ._twin import family_bag


def twin_bag_sequence(
    model,
    references,
    seed: int,
    threat: str | None,
    detect_config: DetectConfig,
    rig: sim.Rig | None = None,
    n_views: int = 180,
    step_deg: float = 2.0,
    max_candidates: int = 5,
    progress: bool = True,
    detector: Callable[[np.ndarray], Detections] | None = None,
    family: bool = False,
) -> RecordedSequence:
    """Render the twin bag of `seed` (procedural textures) at `n_views` stage angles
    `0, step_deg, ...` and record it: detections of `model` with `detect_config`, each
    candidate's nearest reference pose (`references.estimate`, eq. 1) and its distance, the
    ground-truth boxes and the threat's true pose state per view. The noise key of view i is
    the bag's key folded with i.

    **Arguments:**

    - `model`, `references`: an `AISMModel` and `ReferencePoses` (built with no distance
      cut: `max_distance` inf, so that the cut is applied at replay).
    - `seed`: the bag's seed (`sim.make_bag(jax.random.key(seed), threat)`).
    - `threat`: "handgun", "razor_blade" or None (a threat-free bag).
    - `detect_config`: detection settings, threshold 0 (the replay applies thresholds).
    - `n_views`, `step_deg`: the sequence (the paper: 180 views, 2 degrees).
    - `detector`: instead of `detect(model, image, detect_config)`.
    - `family`: the bag's threat is the member of `threat`'s family of the bag's seed
      (`family_bag`: every bag another shape).

    **Returns:** a `RecordedSequence` named `bag <seed>`.
    """
    if n_views < 1 or not step_deg > 0 or n_views * step_deg > 360.0 + 1e-9:
        raise ValueError(
            f"n_views, step_deg: expected n_views >= 1 and 0 < n_views * step_deg <= 360, "
            f"got {n_views} and {step_deg}"
        )
    rig = sim.Rig() if rig is None else rig
    bag = family_bag(seed, threat, family)
    positions = step_deg * np.arange(n_views)
    gammas = np.deg2rad(positions)
    P = np.stack([np.asarray(rig.projection(g)) for g in gammas])
    truth = states = None
    if threat is not None:
        truth = np.stack([np.asarray(sim.threat_box(bag, rig, g), float) for g in gammas])
        states = [paper_view_state(bag, rig, float(g)) for g in gammas]
    key = jax.random.key(seed)

    def image(i):
        k = jax.random.fold_in(key, i)
        return np.asarray(sim.render(bag, rig, gammas[i], k, quantize=True))

    def pose(d, k):
        est, state = references.estimate(d.features_of(k))
        return state, est.distance

    run = detector or (lambda im: detect(model, im, detect_config))
    return record_sequence(
        f"bag {seed}",
        image,
        positions,
        P,
        run,
        pose,
        truth=truth,
        true_states=states,
        max_candidates=max_candidates,
        progress=progress,
    )
