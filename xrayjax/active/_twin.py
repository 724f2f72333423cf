"""The active-vision pipeline on the digital twin (`xrayjax demo`, paper_repro/active_twin.py):
a detector trained on twin renders of the threat alone, reference poses, the transition model
from stage scans of the threat, the Q matrix, and inspections of twin bags."""

import dataclasses
import sys
import time

import jax
import numpy as np

from xrayjax import sim
from xrayjax.detection import (
    DetectConfig,
    TrainConfig,
    crop_around,
    detect,
    pose_state,
    reference_poses,
    train_aism,
)

from ._diagram import ACTIONS_DEG, STATES, StateDiagram, state_diagram, transition_counts
from ._inspection import InspectionConfig, InspectionResult, inspect

# Training renders of the threat alone: (stage angle, tilt) in degrees from face-on.
TRAIN_POSES = ((0.0, 0.0), (25.0, 0.0), (45.0, 0.0), (0.0, 20.0), (0.0, -20.0))
# Reference poses (eq. 1): front and back of the threat, face-on to near edge-on.
REFERENCE_GAMMAS = tuple(float(g) for g in (*range(0, 90, 10), *range(180, 270, 10)))
# Stage scans of the threat alone for the transition model: 10 degree steps at these tilts.
SCAN_STEP_DEG = 10.0
SCAN_TILTS_DEG = (-20.0, -10.0, 0.0, 10.0, 20.0)
# Settings and training recipe of paper_repro/aism_twin.py (chosen there on development
# bags): training bags with the threat in clutter (seeds from 5001 / 6001), threat-free
# bags as negatives (seeds from 1001), the support floor per threat. Not its handgun
# boxes moved towards their supporting keypoints (aism_twin's KEYPOINT_BOX): they fit one
# view better but move with the keypoints that support them, so they agree less across
# views (on the development bags of paper_repro/active_twin.py the 90th percentile of d1
# between true detections rose from 30.5 to 38.4 px, and d0 of false alarms on the test
# bags fell from 76.6 to 29.2 px). The score thresholds were chosen on those development
# bags (F1 of the Q-active inspection with validation; handgun among 2, 3, 3.05 and 3.95,
# with F1 100 / 100 / 100 / 88.9, 2 kept; razor blade among 0, 0.3, 0.5, 0.6, 0.75, 1 and
# 1.5, with F1 60.0 / 60.0 / 60.0 / 70.0 / 84.2 / 88.9 / 75.0): the single-view choice
# need not suit an inspection over several views.
DETECT = DetectConfig(threshold=0.0, scale_range=(0.75, 1.35), bandwidth=0.08, match_distance=0.5)
MIN_SUPPORT = {"handgun": 1, "razor_blade": 4}
SCORE_THRESHOLD = {"handgun": 2.0, "razor_blade": 1.0}
TRAIN_SEEDS = {"handgun": 5000, "razor_blade": 6000}
N_TRAIN_BAGS = {"handgun": 4, "razor_blade": 2}
NEGATIVE_SEED = 1000
POSE_MAX_DISTANCE = 0.7


def _detect_config(kind: str) -> DetectConfig:
    """The twin system's detection settings for `kind` (threshold 0: the inspection applies
    the system's score threshold)."""
    return dataclasses.replace(DETECT, min_support=MIN_SUPPORT[kind])


def _log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


@dataclasses.dataclass
class TwinSystem:
    """Everything an inspection on the twin needs: the rig, the AISM model, the reference
    poses (eq. 1), the state diagram and its learned Q matrix, the score threshold and the
    detection settings (threshold 0: the inspection applies `threshold`)."""

    kind: str
    rig: sim.Rig
    model: object
    references: object
    diagram: StateDiagram
    q: np.ndarray
    threshold: float
    detect_config: DetectConfig = DETECT


def _alone(kind: str) -> sim.Scene:
    return sim.make_scene([], threat=sim.procedural_threat(kind), threat_name=kind)


def _render(scene, rig, gamma_deg, tilt_deg=0.0, key=None):
    g, t = np.deg2rad(gamma_deg), np.deg2rad(tilt_deg)
    image = np.asarray(sim.render(scene, rig, g, key, tilt=t, quantize=True))
    box = np.asarray(sim.threat_box(scene, rig, g, t), float)
    return image, box, float(sim.visibility(scene, rig, g, t))


def good_views(
    vis: np.ndarray,
    scan_deg: np.ndarray,
    count: int = 2,
    highest: bool = True,
    separation_deg: float = 60.0,
) -> list[int]:
    """Indices of the `count` scan angles of highest (or lowest) visibility, at least
    `separation_deg` apart on the stage (the good-pose or bad-pose views of a bag)."""
    chosen: list[int] = []
    for i in np.argsort(-vis if highest else vis, kind="stable"):
        if all(
            abs((scan_deg[i] - scan_deg[j] + 180.0) % 360.0 - 180.0) >= separation_deg
            for j in chosen
        ):
            chosen.append(int(i))
        if len(chosen) == count:
            break
    return chosen


def clutter_crops(kind: str, rig, seeds) -> list[np.ndarray]:
    """Training crops of the threat in clutter: the two good-pose views (`good_views`, a
    10 degree stage scan) of the twin bags with the given seeds, cut tightly to the threat's
    box (noise key: the bag seed folded with the view's rank)."""
    scan = np.arange(0.0, 360.0, 10.0)
    crops = []
    for seed in seeds:
        bag = sim.make_bag(jax.random.key(seed), threat=kind, textures="procedural")
        vis = np.array([float(sim.visibility(bag, rig, np.deg2rad(g))) for g in scan])
        for j, i in enumerate(good_views(vis, scan)):
            key = jax.random.fold_in(jax.random.key(seed), j)
            image, box, _ = _render(bag, rig, scan[i], 0.0, key)
            crops.append(crop_around(image, box, margin=0.0))
    return crops


def twin_reference_poses(
    scene, rig, model, gammas_deg=REFERENCE_GAMMAS, max_distance=POSE_MAX_DISTANCE
):
    """Reference poses (eq. 1) from noise-free renders of `scene` (the threat alone,
    face-on at gamma = 0) at `gammas_deg`, keeping those where the model finds keypoints."""
    images, vis, gammas = [], [], []
    for gamma in gammas_deg:
        image, box, v = _render(scene, rig, gamma)
        crop = crop_around(image, box)
        if model.sift(crop).n_keypoints:
            images.append(crop)
            vis.append(v)
            gammas.append(gamma)
    return reference_poses(
        images,
        np.deg2rad(np.asarray(gammas)),
        visibility=np.asarray(vis),
        model=model,
        max_distance=max_distance,
    )


def _negatives(rig, n_bags: int) -> list[np.ndarray]:
    images = []
    for i in range(n_bags):
        bag = sim.make_bag(jax.random.key(NEGATIVE_SEED + i), threat=None, textures="procedural")
        for j, gamma in enumerate((0.0, 60.0, 120.0)):
            key = jax.random.key(100 * i + 2 * j)
            images.append(np.asarray(sim.render(bag, rig, np.deg2rad(gamma), key, quantize=True)))
    return images


def scan_states(scene, rig, states=STATES) -> np.ndarray:
    """`(len(SCAN_TILTS_DEG), G)` state indices of the threat alone over full stage scans."""
    gammas = np.arange(0.0, 360.0, SCAN_STEP_DEG)
    rows = []
    for tilt in SCAN_TILTS_DEG:
        t = np.deg2rad(tilt)
        row = []
        for g in gammas:
            vis = float(sim.visibility(scene, rig, np.deg2rad(g), t))
            row.append(states.index(pose_state(np.deg2rad(g), vis)))
        rows.append(row)
    return np.asarray(rows)


def twin_system(kind: str = "handgun", quick: bool = False, verbose: bool = False) -> TwinSystem:
    """Train the detector on twin renders of the threat alone and in the clutter of training
    bags (threat-free bags as negatives: the recipe and support floor of
    paper_repro/aism_twin.py), render the reference poses, learn the transition model from
    stage scans of the threat and the Q matrix from it.

    **Arguments:**

    - `kind`: "handgun" or "razor_blade".
    - `quick`: fewer training renders, rotations and codebook entries, no training views in
      clutter and no negatives (for demos and tests; a much weaker detector).
    - `verbose`: report the stages and their times on standard error.

    **Returns:** a `TwinSystem`.
    """
    if kind not in SCORE_THRESHOLD:
        raise ValueError(f"kind: expected one of {tuple(SCORE_THRESHOLD)}, got {kind!r}")
    log = _log if verbose else (lambda message: None)
    rig = sim.Rig()
    scene = _alone(kind)
    t0 = time.time()
    crops = []
    key = jax.random.key(7)
    for gamma, tilt in TRAIN_POSES[:3] if quick else TRAIN_POSES:
        key, sub = jax.random.split(key)
        image, box, _ = _render(scene, rig, gamma, tilt, sub)
        crops.append(crop_around(image, box))
    n_alone = len(crops)
    if not quick:
        first = TRAIN_SEEDS[kind] + 1
        crops += clutter_crops(kind, rig, range(first, first + N_TRAIN_BAGS[kind]))
    config = TrainConfig(
        object_size=None,
        rotations=tuple(float(a) for a in range(0, 360, 60 if quick else 30)),
        flip=True,
        codebook_size=500 if quick else 1500,
        contrast_threshold=0.02 if kind == "razor_blade" else 0.04,
        optical_density=kind == "handgun",
    )
    negatives = None if quick else _negatives(rig, 2)
    model = train_aism(crops, config, negatives=negatives)
    log(
        f"detector: {n_alone} twin renders of the {kind} alone and {len(crops) - n_alone} in "
        f"clutter, {0 if negatives is None else len(negatives)} negative views; "
        f"{time.time() - t0:.0f} s"
    )

    t0 = time.time()
    references = twin_reference_poses(scene, rig, model)
    counts = transition_counts(
        scan_states(scene, rig),
        SCAN_STEP_DEG,
        ACTIONS_DEG,
        len(STATES),
        unknown_state=STATES.index("ND"),
    )
    diagram = state_diagram(counts)
    result = diagram.learn()
    log(
        f"references: {len(references)} poses; Q matrix by value iteration in "
        f"{int(result.iterations)} sweeps ({time.time() - t0:.0f} s with the stage scans)"
    )
    return TwinSystem(
        kind,
        rig,
        model,
        references,
        diagram,
        np.asarray(result.q),
        SCORE_THRESHOLD[kind],
        _detect_config(kind),
    )


class BagViews:
    """The views of one twin bag, rendered and scored once per stage angle (so that several
    strategies inspecting the same bag see the same images). The noise key of a view is a
    function of the bag seed and the angle."""

    def __init__(self, system: TwinSystem, bag: sim.Scene, seed: int):
        self.system, self.bag, self.seed = system, bag, seed
        self._views: dict[float, tuple] = {}

    @property
    def angles(self) -> list[float]:
        """The stage angles rendered so far (degrees in [0, 360)), sorted."""
        return sorted(self._views)

    def get(self, gamma_deg: float):
        """(image, P, ground-truth box or None, `Detections`) at a stage angle (degrees)."""
        angle = round(float(gamma_deg) % 360.0, 6)
        if angle not in self._views:
            rig, g = self.system.rig, np.deg2rad(angle)
            key = jax.random.fold_in(jax.random.key(self.seed), int(round(angle * 1000)))
            image = np.asarray(sim.render(self.bag, rig, g, key, quantize=True))
            truth = (
                np.asarray(sim.threat_box(self.bag, rig, g), float)
                if self.bag.threat is not None
                else None
            )
            d = detect(self.system.model, image, self.system.detect_config)
            self._views[angle] = (image, np.asarray(rig.projection(g)), truth, d)
        return self._views[angle]


def inspect_bag(
    system: TwinSystem,
    views: BagViews,
    gamma0_deg: float,
    config: InspectionConfig | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[InspectionResult, list[np.ndarray], list[np.ndarray | None]]:
    """One inspection of a twin bag from `gamma0_deg` with the system's detector, reference
    poses and Q matrix (the score threshold is the system's). Returns the result and, per
    step, the image and the ground-truth box."""
    images, truths = [], []

    def view(gamma_deg):
        image, P, truth, d = views.get(gamma_deg)
        images.append(image)
        truths.append(truth)
        return d, P

    def detector(d):
        return d.boxes, d.scores, d

    def pose(d):
        est, state = system.references.estimate(d.features_of(0))
        return state, est.distance

    config = dataclasses.replace(config or InspectionConfig(), threshold=system.threshold)
    result = inspect(view, detector, pose, system.diagram, system.q, gamma0_deg, config, rng)
    return result, images, truths
