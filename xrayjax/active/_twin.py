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

# Stage scans of the threat alone for the transition model: 10 degree steps at these tilts.
SCAN_STEP_DEG = 10.0
SCAN_TILTS_DEG = (-20.0, -10.0, 0.0, 10.0, 20.0)
# The twin system's score thresholds, chosen on the development bags of
# paper_repro/active_twin.py (F1 of the Q-active inspection with validation; the single-view
# choice need not suit an inspection over several views). Handgun among 2, 2.5, 3, 3.05, 3.5
# and 3.95: F1 90.0 / 100 / 100 / 100 / 100 / 100, and of the tied ones 2.5 keeps the most
# single-view detections (5 of 10 bags, 3 at 3) and random-active with validation at 100
# (88.9 and 82.4 at 3.5 and 3.95); with an earlier run's packages the F1 had been 100 at 2, 3
# and 3.05 and 2 was kept. Razor blade among 0.5, 0.75, 1, 1.25 and 1.5: F1 63.2 / 84.2 /
# 88.9 / 75.0 / 57.1.
SCORE_THRESHOLD = {"handgun": 2.5, "razor_blade": 1.0}
# Reference poses (eq. 1): front and back of the threat, face-on to near edge-on; "no pose"
# above this set distance.
REFERENCE_GAMMAS = tuple(float(g) for g in (*range(0, 90, 10), *range(180, 270, 10)))
POSE_MAX_DISTANCE = 0.7


@dataclasses.dataclass(frozen=True)
class TwinRecipe:
    """How the twin detector of one threat is trained and run (`twin_recipe`).

    - `kind`: "handgun" or "razor_blade".
    - `train_poses`: (stage angle, tilt) in degrees from face-on of the training renders of
      the threat alone.
    - `train`: the training settings (`TrainConfig`); `detect`: the detection settings
      (`DetectConfig`, threshold 0: callers apply their own score threshold).
    - `clutter_seeds`: seeds of the training bags whose good-pose views, cut tightly to the
      threat's box, are further training crops (`clutter_crops`).
    - `negative_seeds`: seeds of the threat-free bags whose views are the negatives.
    - `reference_gammas`: stage angles (degrees) of the reference poses (eq. 1), front and
      back of the threat, face-on to near edge-on; `pose_max_distance`: the set distance
      above which `estimate_pose` says "no pose".
    """

    kind: str
    train_poses: tuple[tuple[float, float], ...]
    train: TrainConfig
    detect: DetectConfig
    clutter_seeds: tuple[int, ...]
    negative_seeds: tuple[int, ...]
    reference_gammas: tuple[float, ...]
    pose_max_distance: float


def twin_recipe(kind: str, quick: bool = False) -> TwinRecipe:
    """The twin detector's recipe for `kind`, as paper_repro/aism_twin.py chose it on its
    development bags (the figures below are from that choice, under an earlier run's
    packages):

    - training renders of the threat alone face-on, turned on the stage to 25 and 45
      degrees and tilted by +-20 degrees, each with in-plane rotations every 30 degrees and
      mirrored, a codebook of 1500 words; the razor blade (a faint sheet of steel) at SIFT
      contrast threshold 0.02, the handgun at 0.04 on the optical density (development F1
      0.67 against 0.55 on the gray levels);
    - training crops of the threat in clutter from 4 (handgun) or 2 (razor blade) training
      bags (razor blade development F1 0.26 / 0.34 / 0.33 / 0.33 with 0 / 2 / 3 / 4), and
      the views of 2 threat-free bags as negatives;
    - a narrow scale range (the twin's magnification varies by less than 10% across a
      bag), a kernel of 0.08 of the object size, match distance 0.5; detections need 1
      (handgun) or 4 (razor blade) distinct supporting keypoints (razor blade development F1
      0.26 / 0.33 / 0.34 / 0.34 at 1 / 3 / 4 / 5; the handgun's the same at 1 and 3);
    - reference poses every 10 degrees over 0-80 (front) and 180-260 degrees (back), "no
      pose" above set distance 0.7.

    The boxes stay the votes' mean: aism_twin's single-view handgun boxes, moved towards
    their supporting keypoints (`DetectConfig.keypoint_box_weight`), fit one view better but
    move with the keypoints that support them, so they agree less across views (on the
    development bags of paper_repro/active_twin.py the 90th percentile of d1 between true
    detections rose from 30.5 to 38.4 px, and d0 of false alarms on the test bags fell from
    76.6 to 29.2 px).

    `quick`: the first three training poses, rotations every 60 degrees, 500 words, no
    training bags and no negatives (for demos and tests; a much weaker detector).
    """
    if kind not in sim.THREATS:
        raise ValueError(f"kind: expected one of {sim.THREATS}, got {kind!r}")
    poses = ((0.0, 0.0), (25.0, 0.0), (45.0, 0.0), (0.0, 20.0), (0.0, -20.0))
    first = {"handgun": 5001, "razor_blade": 6001}[kind]
    n_bags = {"handgun": 4, "razor_blade": 2}[kind]
    return TwinRecipe(
        kind=kind,
        train_poses=poses[:3] if quick else poses,
        train=TrainConfig(
            object_size=None,  # twin renders share the test images' pixel scale
            rotations=tuple(float(a) for a in range(0, 360, 60 if quick else 30)),
            flip=True,
            codebook_size=500 if quick else 1500,
            contrast_threshold=0.02 if kind == "razor_blade" else 0.04,
            optical_density=kind == "handgun",
        ),
        detect=DetectConfig(
            threshold=0.0,
            scale_range=(0.75, 1.35),
            bandwidth=0.08,
            match_distance=0.5,
            min_support={"handgun": 1, "razor_blade": 4}[kind],
        ),
        clutter_seeds=() if quick else tuple(range(first, first + n_bags)),
        negative_seeds=() if quick else (1000, 1001),
        reference_gammas=REFERENCE_GAMMAS,
        pose_max_distance=POSE_MAX_DISTANCE,
    )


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
    detect_config: DetectConfig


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


def _negatives(rig, seeds) -> list[np.ndarray]:
    images = []
    for i, seed in enumerate(seeds):
        bag = sim.make_bag(jax.random.key(seed), threat=None, textures="procedural")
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


def twin_detector(kind: str = "handgun", quick: bool = False, verbose: bool = False):
    """The AISM model of `twin_recipe(kind, quick)`, trained on twin renders of the threat
    alone and in the clutter of training bags (threat-free bags as negatives).

    **Returns:** an `AISMModel`.
    """
    recipe = twin_recipe(kind, quick)
    log = _log if verbose else (lambda message: None)
    rig = sim.Rig()
    scene = _alone(kind)
    t0 = time.time()
    crops = []
    key = jax.random.key(7)
    for gamma, tilt in recipe.train_poses:
        key, sub = jax.random.split(key)
        image, box, _ = _render(scene, rig, gamma, tilt, sub)
        crops.append(crop_around(image, box))
    n_alone = len(crops)
    crops += clutter_crops(kind, rig, recipe.clutter_seeds)
    negatives = _negatives(rig, recipe.negative_seeds) or None
    model = train_aism(crops, recipe.train, negatives=negatives)
    log(
        f"detector: {n_alone} twin renders of the {kind} alone and {len(crops) - n_alone} in "
        f"clutter, {0 if negatives is None else len(negatives)} negative views; "
        f"{time.time() - t0:.0f} s"
    )
    return model


def twin_system(kind: str = "handgun", quick: bool = False, verbose: bool = False) -> TwinSystem:
    """Train the detector of `twin_recipe(kind, quick)` (`twin_detector`), render the
    reference poses, learn the transition model from stage scans of the threat and the Q
    matrix from it.

    **Arguments:**

    - `kind`: "handgun" or "razor_blade".
    - `quick`: the recipe's quick variant: fewer training renders, rotations and codebook
      entries, no training views in clutter and no negatives (for demos and tests; a much
      weaker detector).
    - `verbose`: report the stages and their times on standard error.

    **Returns:** a `TwinSystem`.
    """
    recipe = twin_recipe(kind, quick)
    log = _log if verbose else (lambda message: None)
    rig = sim.Rig()
    scene = _alone(kind)
    model = twin_detector(kind, quick, verbose)
    t0 = time.time()
    references = twin_reference_poses(
        scene, rig, model, recipe.reference_gammas, recipe.pose_max_distance
    )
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
        recipe.detect,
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
