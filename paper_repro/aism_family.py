"""AISM handgun detectors trained on the digital twin's handgun family, scored on real pistols.

Models (each a detector recipe, `xrayjax.pipelines.detector_recipe`; the twin ones read their
training renders from the recipe's `[protocol]` table):

- `twin-family-handgun`: renders of members of the twin's handgun family alone
  (`sim.draw_threat`, pistols and revolvers; no GDXray pixel), each at several poses near
  face-on with the rig's noise and blur, cut around its exact box (`sim.threat_box`); the
  recipe's in-plane rotations and mirror images; views of threat-free twin bags the training
  negatives.
- `twin-family-gdxray-handgun`: the same renders plus GDXray's revolver training crops
  (B0049 and B0079 even-numbered, as `aism_gdxray.py` loads them).
- `gdxray-crops`: the revolver training crops alone with the settings of
  `recipes/gdxray-handgun.toml` and the same negatives: the counterpart without the twin.

Every model's looks (the recipe's `[[looks]]`, joined by `[join]`) are calibrated on views of
further threat-free twin bags (`calibration_seeds`) at the recipe's `false_alarms_per_image`
(`false_alarm_threshold` of each look's scores there). For comparison, the same detections are
also calibrated as `aism_gdxray.py` does on the real scenes: each bag scene's threshold from
the next scene (its pistol ignored).

Scored (no pistol of the bag scenes is used in training):

- the five bag scenes' pistols (B0009, B0011, B0014, B0016, B0017_0003);
- the revolver composites of `aism_gdxray.py` (held-out B0049 crops pasted into the bag scenes,
  their pistols don't care): its test composites (seed 1);
- beside them, the GDXray protocol's own figures (`aism_gdxray.json`: models of revolver crops
  plus the other scenes' pistols, one per scene) where that file exists.

Development split (where the recipes' members and calibration rate were chosen): twin bags
with held-out members, at their view of highest visibility, and `aism_gdxray.py`'s
development composites (seed 2); `--split dev` scores them only, at several calibration rates
(`DEV_RATES`), and `--members N` overrides the recipes' number of members there.

Pr / Re / F1 at a_o > 0.3 / 0.4 / 0.5 (eq. 8: `xrayjax.evaluation.match_detections` per image,
`precision_recall_f1` of the sums, as `evaluate` does), false alarms per image and the most in
one image. Writes `paper_repro/results/aism_family{_dev}{_small}.md` and `.json` (numbers only; no
GDXray image is written).

Run: `python paper_repro/aism_family.py [--small] [--split test|dev] [--members N]
[--gdxray ROOT]`. GDXray: Mery et al. (2015), J Nondestruct Eval 34(4):42.
"""

import argparse
import dataclasses
import importlib.util
import json
import pathlib
import platform
import sys
import time

import jax
import numpy as np
from tqdm import tqdm

import xrayjax
from xrayjax import sim
from xrayjax.detection import (
    DetectConfig,
    crop_around,
    detect,
    false_alarm_threshold,
    join_looks,
    train_aism,
)
from xrayjax.evaluation import iou_matrix, match_detections, precision_recall_f1
from xrayjax.pipelines import DetectorRecipe, clutter_crops, detector_recipe, good_views

HERE = pathlib.Path(__file__).resolve().parent
RESULTS = HERE / "results"
THETAS = (0.3, 0.4, 0.5)
TWIN_RECIPES = ("twin-family-handgun", "twin-family-gdxray-handgun")
GDXRAY_RECIPE = "gdxray-handgun"
# Calibration rates (false alarms per threat-free twin view) scored on the development split.
DEV_RATES = (0.25, 0.5, 1.0, 2.0, 3.0)
# Development twin bags: bag seeds DEV_BAG_SEED + i, their members DEV_MEMBER_SEED + i
# (i = 1, 2, ...), disjoint from every recipe's training members.
DEV_BAG_SEED = 61000
DEV_MEMBER_SEED = 62000
DEV_BAGS = 20
DEV_SCAN_DEG = tuple(float(g) for g in range(0, 360, 30))
TEST_SEED, DEV_SEED = 1, 2  # aism_gdxray.py's test and development composites
N_COMPOSITES = 40
REVOLVER_SIZES = (150, 230)  # aism_gdxray.py's composite sizes (pixels, longer side)
# The quick run (`--small`): at most this many members, poses, threat-free bags (negatives and
# calibration) and their views, development bags, composites per split and GDXray training
# crops; a smaller codebook.
SMALL = {
    "members": 4,
    "poses": 2,
    "negative_bags": 1,
    "calibration_bags": 2,
    "views_per_bag": 3,
    "dev_bags": 2,
    "composites": 5,
    "gdxray_crops": 4,
    "codebook_size": 300,
    "clutter_bags": 1,
}


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def _load_gdxray_protocol():
    """`paper_repro/aism_gdxray.py` as a module (its data loading and composites)."""
    spec = importlib.util.spec_from_file_location("aism_gdxray_protocol", HERE / "aism_gdxray.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


gdx = _load_gdxray_protocol()


# --------------------------------------------------------------------------- settings


@dataclasses.dataclass(frozen=True)
class TwinRenders:
    """The training renders of a twin recipe (its `[protocol]` table)."""

    members: int
    member_seed: int
    poses: tuple[tuple[float, float], ...]
    crop_margin: float
    gdxray_crops: bool
    negative_seeds: tuple[int, ...]
    negative_gammas: tuple[float, ...]
    calibration_seeds: tuple[int, ...]
    clutter_seeds: tuple[int, ...] = ()


# Seeds of the training bags in clutter of a `--clutter-bags N` development run: 63001 ... (each
# holds the member of its seed; disjoint from the training members, the development bags and
# their members).
CLUTTER_SEED = 63000
# Threat-free bags added by `--calibration-bags N` beyond the recipe's calibration bags:
# 64001 ... (disjoint from every other script's bags).
CALIBRATION_SEED = 64000


def twin_renders(recipe: DetectorRecipe) -> TwinRenders:
    """The `[protocol]` table of a twin recipe; a missing or bad value is a `ValueError`
    naming the recipe and the key."""
    table = recipe.data.get("protocol")
    if not isinstance(table, dict):
        raise ValueError(f"recipe {recipe.name}: expected a [protocol] table of training renders")

    def get(key, check, expected):
        if key not in table:
            raise ValueError(f"recipe {recipe.name}: [protocol] {key}: missing")
        value = table[key]
        if not check(value):
            raise ValueError(
                f"recipe {recipe.name}: [protocol] {key}: expected {expected}, got {value!r}"
            )
        return value

    def integer(v):
        return isinstance(v, int) and not isinstance(v, bool)

    def number(v):
        return isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v)

    def seeds(v):
        return isinstance(v, list) and all(integer(s) and s >= 0 for s in v)

    poses = get(
        "poses",
        lambda v: (
            isinstance(v, list)
            and len(v) > 0
            and all(isinstance(p, list) and len(p) == 2 and all(map(number, p)) for p in v)
        ),
        "a non-empty list of [stage angle, tilt] pairs (degrees)",
    )
    return TwinRenders(
        members=get("members", lambda v: integer(v) and v >= 1, "an integer >= 1"),
        member_seed=get("member_seed", lambda v: integer(v) and v >= 0, "an integer >= 0"),
        poses=tuple((float(g), float(t)) for g, t in poses),
        crop_margin=float(get("crop_margin", lambda v: number(v) and v >= 0, "a number >= 0")),
        gdxray_crops=get("gdxray_crops", lambda v: isinstance(v, bool), "true or false"),
        negative_seeds=tuple(get("negative_seeds", seeds, "a list of seeds (integers >= 0)")),
        negative_gammas=tuple(
            float(g)
            for g in get(
                "negative_gammas",
                lambda v: isinstance(v, list) and len(v) > 0 and all(map(number, v)),
                "a non-empty list of stage angles (degrees)",
            )
        ),
        calibration_seeds=tuple(
            get(
                "calibration_seeds",
                lambda v: seeds(v) and len(v) > 0,
                "a non-empty list of seeds (integers >= 0)",
            )
        ),
        clutter_seeds=tuple(
            get("clutter_seeds", seeds, "a list of seeds (integers >= 0)")
            if "clutter_seeds" in table
            else ()
        ),
    )


@dataclasses.dataclass(frozen=True)
class Model:
    """One detector of the comparison: its name, recipe and training renders (`None` for the
    GDXray-crops model, which takes the first twin recipe's negatives and calibration)."""

    name: str
    recipe: DetectorRecipe
    renders: TwinRenders


# Training poses a development run may add (--wide-poses; stage angle, tilt in degrees from
# face-on): turned and tilted twice as far as the recipes' widest, for guns lying at any pose.
WIDE_POSES = ((40.0, 0.0), (-40.0, 0.0), (0.0, 30.0), (0.0, -30.0))


def models_of(
    small: bool,
    members: int | None,
    clutter_bags: int | None = None,
    calibration_bags: int | None = None,
    wide_poses: bool = False,
) -> list[Model]:
    """The compared models from their recipes (`members`, `clutter_bags` and
    `calibration_bags` override the twin recipes': the last keeps the recipe's first
    calibration bags and adds bags of seeds from `CALIBRATION_SEED + 1`; `wide_poses` adds
    `WIDE_POSES` to the recipes' training poses; the quick run takes `SMALL`'s sizes)."""
    out = []
    for name in TWIN_RECIPES:
        recipe = detector_recipe(name)
        renders = twin_renders(recipe)
        if members is not None:
            renders = dataclasses.replace(renders, members=members)
        if clutter_bags is not None:
            seeds = tuple(CLUTTER_SEED + 1 + j for j in range(clutter_bags))
            renders = dataclasses.replace(renders, clutter_seeds=seeds)
        if wide_poses:
            renders = dataclasses.replace(renders, poses=(*renders.poses, *WIDE_POSES))
        if calibration_bags is not None:
            own = renders.calibration_seeds[:calibration_bags]
            extra = range(CALIBRATION_SEED + 1, CALIBRATION_SEED + 1 + calibration_bags - len(own))
            renders = dataclasses.replace(renders, calibration_seeds=(*own, *extra))
        if small:
            renders = dataclasses.replace(
                renders,
                members=min(renders.members, SMALL["members"]),
                poses=renders.poses[: SMALL["poses"]],
                negative_seeds=renders.negative_seeds[: SMALL["negative_bags"]],
                negative_gammas=renders.negative_gammas[: SMALL["views_per_bag"]],
                calibration_seeds=renders.calibration_seeds[: SMALL["calibration_bags"]],
                clutter_seeds=renders.clutter_seeds[: SMALL["clutter_bags"]],
            )
        out.append(Model(name, recipe, renders))
    out.append(Model("gdxray-crops", detector_recipe(GDXRAY_RECIPE), out[0].renders))
    return out


def quick_train(recipe: DetectorRecipe, small: bool):
    """The recipe's training settings (the quick run: `SMALL`'s codebook size)."""
    if not small:
        return recipe.train
    return dataclasses.replace(recipe.train, codebook_size=SMALL["codebook_size"])


# --------------------------------------------------------------------------- twin images


def member_crops(renders: TwinRenders, rig: sim.Rig) -> list[np.ndarray]:
    """Training crops of the family members, each alone at every pose, cut around its box;
    then, of each training bag in clutter (`clutter_seeds`, each holding the member of its
    seed, `pipelines.family_bag`), its two views of highest visibility cut tightly to the
    member's box (`pipelines.clutter_crops`)."""
    crops = []
    bar = tqdm(
        range(renders.members), desc="twin members", unit="member", file=sys.stderr, leave=False
    )
    for i in bar:
        seed = renders.member_seed + i
        scene = sim.make_scene([], threat=sim.draw_threat("handgun", seed))
        for j, (gamma, tilt) in enumerate(renders.poses):
            g, t = np.deg2rad(gamma), np.deg2rad(tilt)
            key = jax.random.fold_in(jax.random.key(seed), j)
            image = np.asarray(sim.render(scene, rig, g, key, tilt=t, quantize=True))
            box = np.asarray(sim.threat_box(scene, rig, g, t), float)
            crops.append(crop_around(image, box, margin=renders.crop_margin))
    if renders.clutter_seeds:
        crops += clutter_crops("handgun", rig, renders.clutter_seeds, progress=True, family=True)
    return crops


def threat_free_views(seeds, gammas, rig: sim.Rig, desc: str) -> list[np.ndarray]:
    """Views (stage angles `gammas`, degrees) of threat-free twin bags (procedural textures);
    noise key: the bag seed folded with the view's index."""
    images = []
    for seed in tqdm(seeds, desc=desc, unit="bag", file=sys.stderr, leave=False):
        bag = sim.make_bag(jax.random.key(seed), threat=None, textures="procedural")
        for j, gamma in enumerate(gammas):
            key = jax.random.fold_in(jax.random.key(seed), j)
            images.append(np.asarray(sim.render(bag, rig, np.deg2rad(gamma), key, quantize=True)))
    return images


def development_bags(n: int, rig: sim.Rig) -> tuple[list[np.ndarray], list[np.ndarray], list]:
    """`n` twin bags, each with a held-out member, at the view of highest visibility on the
    stage scan `DEV_SCAN_DEG`: (images, ground-truth boxes (1, 4), member variants (0 pistol,
    1 revolver))."""
    images, boxes, variants = [], [], []
    scan = np.asarray(DEV_SCAN_DEG)
    for i in tqdm(range(1, n + 1), desc="development bags", unit="bag", file=sys.stderr):
        member = sim.draw_threat("handgun", DEV_MEMBER_SEED + i)
        bag = sim.make_bag(jax.random.key(DEV_BAG_SEED + i), threat=member)
        vis = np.array([float(sim.visibility(bag, rig, np.deg2rad(g))) for g in scan])
        g = np.deg2rad(scan[good_views(vis, scan, 1)[0]])
        key = jax.random.key(DEV_BAG_SEED + i)
        images.append(np.asarray(sim.render(bag, rig, g, key, quantize=True)))
        boxes.append(np.asarray(sim.threat_box(bag, rig, g), float)[None])
        variants.append(int(float(member.parameters[0]) >= 0.5))
    return images, boxes, variants


# --------------------------------------------------------------------------- GDXray images


def composites(data, seed: int, n: int) -> tuple[list[np.ndarray], list[np.ndarray], list]:
    """`aism_gdxray.py`'s revolver composites of `seed` (the same draws in the same order):
    (images, revolver boxes (1, 4), the scene pistol boxes (don't care))."""
    rng = np.random.default_rng(seed)
    bags = list(data.scenes)
    images, boxes, ignore = [], [], []
    for i in range(n):
        name = bags[i % len(bags)]
        bag, pistol = data.scenes[name]
        for _ in range(50):
            crop = data.revolver_test[int(rng.integers(len(data.revolver_test)))]
            placed = gdx.composite(bag, crop, float(rng.uniform(*REVOLVER_SIZES)), rng, pistol)
            if placed is not None:
                break
        else:
            raise RuntimeError(f"no place found in bag {name} for a test crop")
        images.append(placed[0])
        boxes.append(placed[1][None])
        ignore.append(np.asarray(pistol, float).reshape(-1, 4))
    return images, boxes, ignore


# --------------------------------------------------------------------------- detection


@dataclasses.dataclass
class ImageSet:
    """Images to score: ground-truth boxes per image, don't-care boxes, and the scene each
    lies in (for the scene calibration; `None` for twin images)."""

    name: str
    images: list
    gts: list
    ignore: list
    scenes: list


def looks_of(recipe: DetectorRecipe) -> tuple[DetectConfig, ...]:
    return tuple(dataclasses.replace(c, threshold=0.0) for c in recipe.operating_point.looks)


def detections(model, looks, images, ignore, desc) -> list[list[tuple[np.ndarray, ...]]]:
    """Per image, per look: `(boxes, scores, distinct support)` at threshold 0, those on a
    don't-care box dropped (`aism_gdxray.drop_dont_care`)."""
    out = []
    for image, skip in tqdm(
        list(zip(images, ignore, strict=True)), desc=desc, unit="image", file=sys.stderr
    ):
        out.append([gdx.drop_dont_care(detect(model, image, c), skip) for c in looks])
    return out


def look_thresholds(calibration, rate: float) -> list[float]:
    """Each look's threshold from its scores on threat-free images at `rate` false alarms per
    image (`false_alarm_threshold`)."""
    n_looks = len(calibration[0])
    return [false_alarm_threshold([d[k][1] for d in calibration], rate) for k in range(n_looks)]


def kept(found, thresholds, join, single: bool):
    """`(boxes, scores)` on one image: the first look at its threshold (`single`), or every
    look at its own, joined (`join_looks`) with the recipe's join."""
    looks = []
    for k, d in enumerate(found[:1] if single else found):
        keep = d[1] >= thresholds[k]
        looks.append(tuple(a[keep] for a in d))
    if single:
        return looks[0][:2]
    j = join_looks(looks, join.join_iou, join.fuse)
    return j.boxes, j.scores


class Counts:
    """Per image and overlap threshold, the true and false positives of kept detections
    (`match_detections`), remembered by the image and its kept boxes and scores: the many
    thresholds and joins scored keep the same detections on most images."""

    def __init__(self):
        self._seen: dict = {}

    def image(self, index, boxes, scores, gt) -> tuple[tuple[int, int], ...]:
        key = (index, np.asarray(boxes).tobytes(), np.asarray(scores).tobytes())
        if key not in self._seen:
            out = []
            for theta in THETAS:
                m = match_detections(boxes, scores, gt, theta)
                out.append((m.true_positives, m.false_positives))
            self._seen[key] = tuple(out)
        return self._seen[key]


def score(counts, set_name, found, gts, thresholds_per_image, join, single=False) -> dict:
    """Pr / Re / F1 (eq. 8, `precision_recall_f1`) at each a_o of the detections kept at each
    image's thresholds, false alarms per image and the most in one image (at a_o > 0.3)."""
    per_image = [
        counts.image((set_name, i), *kept(f, t, join, single), g)
        for i, (f, t, g) in enumerate(zip(found, thresholds_per_image, gts, strict=True))
    ]
    n_objects = sum(g.shape[0] for g in gts)
    rows = [
        precision_recall_f1(
            sum(c[k][0] for c in per_image), sum(c[k][1] for c in per_image), n_objects
        )
        for k in range(len(THETAS))
    ]
    return {
        "thetas": list(THETAS),
        "precision": [r.precision for r in rows],
        "recall": [r.recall for r in rows],
        "f1": [r.f1 for r in rows],
        "true_positives": [r.true_positives for r in rows],
        "false_positives": [r.false_positives for r in rows],
        "n_objects": n_objects,
        "n_images": len(gts),
        "false_alarms_per_image": [r.false_positives / len(gts) for r in rows],
        "most_false_alarms_in_one_image": max(c[0][1] for c in per_image),
    }


def scene_thresholds(scene_found, scene_gts, names, rate: float) -> dict[str, list[float]]:
    """`aism_gdxray.py`'s calibration: per bag scene, each look's threshold from the next
    scene's detections (its pistol ignored, IoU > 0.1) at `rate`."""
    calibration = gdx.folds(names)[0]
    out = {}
    for b in names:
        c = names.index(calibration[b])
        pistol = scene_gts[c]
        found = [drop_on(d, pistol) for d in scene_found[c]]
        out[b] = [false_alarm_threshold([f[1]], rate) for f in found]
    return out


def drop_on(found, ignore):
    """`(boxes, scores, support)` of the detections not on an `ignore` box (IoU > 0.1)."""
    boxes = found[0]
    if ignore.shape[0] == 0 or boxes.shape[0] == 0:
        return found
    keep = np.asarray(iou_matrix(boxes, ignore)).max(axis=1) <= 0.1
    return tuple(a[keep] for a in found)


# --------------------------------------------------------------------------- report


def fp_text(rec) -> str:
    return "/".join(f"{x:.2f}" for x in rec["false_alarms_per_image"])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--small", action="store_true", help="a quick run (tiny settings)")
    parser.add_argument(
        "--split",
        choices=("test", "dev"),
        default="test",
        help="test: the scenes' pistols and the test composites (and the development split at "
        "the recipes' rates); dev: the development split only, at several rates",
    )
    parser.add_argument(
        "--members", type=int, default=None, help="members per twin model (development runs)"
    )
    parser.add_argument(
        "--clutter-bags",
        type=int,
        default=None,
        help="training bags in clutter per twin model (development runs; seeds from "
        f"{CLUTTER_SEED + 1}, each holding the member of its seed)",
    )
    parser.add_argument(
        "--calibration-bags",
        type=int,
        default=None,
        help="threat-free calibration bags per model (development runs; the recipe's, then "
        f"seeds from {CALIBRATION_SEED + 1})",
    )
    parser.add_argument(
        "--wide-poses",
        action="store_true",
        help="development runs: the twin recipes' training poses and WIDE_POSES",
    )
    parser.add_argument("--gdxray", default=None, help="GDXray root (default: $XRAYJAX_GDXRAY)")
    parser.add_argument("--out", default=str(RESULTS), help="results folder")
    args = parser.parse_args(argv)
    if args.members is not None and args.members < 1:
        parser.error(f"--members: expected an integer >= 1, got {args.members}")
    if args.members is not None and args.split == "test":
        parser.error("--members: only with --split dev (the test run takes the recipes')")
    if args.clutter_bags is not None and (args.clutter_bags < 0 or args.split == "test"):
        parser.error(
            f"--clutter-bags: expected an integer >= 0 with --split dev, got {args.clutter_bags}"
            f"{' with --split test' if args.split == 'test' else ''}"
        )
    if args.wide_poses and args.split == "test":
        parser.error("--wide-poses: only with --split dev (the test run takes the recipes')")
    if args.calibration_bags is not None and (args.calibration_bags < 1 or args.split == "test"):
        parser.error(
            "--calibration-bags: expected an integer >= 1 with --split dev, got "
            f"{args.calibration_bags}{' with --split test' if args.split == 'test' else ''}"
        )
    data = gdx.open_gdxray(args.gdxray)
    if data is None:
        return 1
    t_start = time.time()
    out = pathlib.Path(args.out)
    models = models_of(
        args.small, args.members, args.clutter_bags, args.calibration_bags, args.wide_poses
    )
    rig = sim.Rig()
    n_comp = SMALL["composites"] if args.small else N_COMPOSITES
    n_dev_bags = SMALL["dev_bags"] if args.small else DEV_BAGS
    log(f"split {args.split}; models {', '.join(m.name for m in models)}")

    # Images: GDXray (aism_gdxray.py's loading) and the twin's.
    images = gdx.load_data(data, args.small)
    if args.small:
        images = dataclasses.replace(
            images, revolver_train=images.revolver_train[: SMALL["gdxray_crops"]]
        )
    names = list(images.scenes)
    scene_gts = [np.asarray(images.scenes[s][1], float).reshape(-1, 4) for s in names]
    base = models[0].renders
    t0 = time.time()
    crops = member_crops(base, rig)
    negatives = threat_free_views(base.negative_seeds, base.negative_gammas, rig, "negatives")
    calibration = threat_free_views(
        base.calibration_seeds, base.negative_gammas, rig, "calibration bags"
    )
    dev_images, dev_gts, dev_variants = development_bags(n_dev_bags, rig)
    render_s = time.time() - t0
    log(
        f"twin: {len(crops)} member crops, {len(negatives)} negative views, "
        f"{len(calibration)} calibration views, {len(dev_images)} development bags "
        f"({render_s:.0f} s)"
    )
    sets = []
    if n_dev_bags:
        no_boxes = [np.zeros((0, 4))] * n_dev_bags
        sets.append(
            ImageSet("twin development bags", dev_images, dev_gts, no_boxes, [None] * n_dev_bags)
        )
    comp = {}
    for split, seed in (("dev", DEV_SEED), ("test", TEST_SEED)):
        if split == "test" and args.split == "dev":
            continue
        imgs, gts, ign = composites(images, seed, n_comp)
        comp[split] = seed
        sets.append(
            ImageSet(
                f"revolver composites (seed {seed})",
                imgs,
                gts,
                ign,
                [names[i % len(names)] for i in range(n_comp)],
            )
        )
    scene_set = ImageSet(
        "pistols (bag scenes)",
        [images.scenes[s][0] for s in names],
        scene_gts,
        [np.zeros((0, 4))] * len(names),
        names,
    )
    if args.split == "test":
        sets.append(scene_set)

    report: dict = {
        "package_versions": xrayjax.package_versions(),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "jax_devices": [str(d) for d in jax.devices()],
        },
        "split": args.split,
        "small": bool(args.small),
        "recipes": {m.name: pathlib.Path(m.recipe.data["path"]).name for m in models},
        "renders": dataclasses.asdict(base),
        "members_override": args.members,
        "clutter_bags_override": args.clutter_bags,
        "calibration_bags_override": args.calibration_bags,
        "wide_poses": bool(args.wide_poses),
        "twin_render_s": render_s,
        "n_training_crops": {},
        "train_s": {},
        "detect_s": {},
        "development_bag_variants": dev_variants,
        "composite_seeds": comp,
        "models": {},
    }
    for m in models:
        t0 = time.time()
        positives = []
        if m.name != "gdxray-crops":
            positives += crops
        if m.name == "gdxray-crops" or m.renders.gdxray_crops:
            positives += images.revolver_train
        train = quick_train(m.recipe, args.small)
        log(f"{m.name}: training on {len(positives)} crops, {len(negatives)} negatives")
        model = train_aism(positives, train, negatives=negatives)
        report["n_training_crops"][m.name] = len(positives)
        report["train_s"][m.name] = time.time() - t0
        looks = looks_of(m.recipe)
        t0 = time.time()
        cal_found = detections(
            model,
            looks,
            calibration,
            [np.zeros((0, 4))] * len(calibration),
            f"{m.name}: calibration",
        )
        found = {
            s.name: detections(model, looks, s.images, s.ignore, f"{m.name}: {s.name}")
            for s in sets
        }
        scene_found = (
            found[scene_set.name]
            if args.split == "test"
            else detections(model, looks, scene_set.images, scene_set.ignore, f"{m.name}: scenes")
        )
        report["detect_s"][m.name] = time.time() - t0
        join = m.recipe.operating_point
        rates = DEV_RATES if args.split == "dev" else (m.recipe.false_alarms_per_image,)
        rec: dict = {"twin_calibration": {}, "scene_calibration": {}}
        counts = Counts()
        for rate in rates:
            t_twin = look_thresholds(cal_found, rate)
            t_scene = scene_thresholds(scene_found, scene_gts, names, rate)
            r_twin, r_scene = {"thresholds": t_twin}, {"thresholds": t_scene}
            for s in sets:
                per_twin = [t_twin] * len(s.images)
                per_scene = [t_scene[b] if b is not None else None for b in s.scenes]
                for kind, single in (("aim", False), ("single_look", True)):
                    r_twin.setdefault(kind, {})[s.name] = score(
                        counts, s.name, found[s.name], s.gts, per_twin, join, single
                    )
                    if all(t is not None for t in per_scene):
                        r_scene.setdefault(kind, {})[s.name] = score(
                            counts, s.name, found[s.name], s.gts, per_scene, join, single
                        )
            rec["twin_calibration"][f"{rate:g}"] = r_twin
            rec["scene_calibration"][f"{rate:g}"] = r_scene
        report["models"][m.name] = rec
        log(
            f"{m.name}: trained in {report['train_s'][m.name]:.0f} s, detected in "
            f"{report['detect_s'][m.name]:.0f} s"
        )
    protocol_json = RESULTS / "aism_gdxray.json"
    if args.split == "test" and not args.small and protocol_json.is_file():
        theirs = json.loads(protocol_json.read_text())
        report["gdxray_protocol"] = {
            "file": "aism_gdxray.json",
            "recipes": theirs.get("recipes"),
            "aim_tables": theirs.get("aim_tables"),
            "tables": theirs.get("tables"),
        }
    report["sets"] = [s.name for s in sets]
    report["runtime_s"] = time.time() - t_start
    suffix = (
        ("_dev" if args.split == "dev" else "")
        + (f"_m{args.members}" if args.members is not None else "")
        + (f"_c{args.clutter_bags}" if args.clutter_bags is not None else "")
        + (f"_cal{args.calibration_bags}" if args.calibration_bags is not None else "")
        + ("_wide" if args.wide_poses else "")
        + ("_small" if args.small else "")
    )
    out.mkdir(parents=True, exist_ok=True)
    (out / f"aism_family{suffix}.json").write_text(json.dumps(report, indent=1, default=float))
    lines = report_lines(report, args)
    (out / f"aism_family{suffix}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    log(f"done in {report['runtime_s']:.0f} s")
    return 0


def _counts(key):
    return lambda r: "/".join(str(int(x)) for x in r[key])


# The columns after Pr / Re / F1: this script's (false alarms per image), and those of
# aism_gdxray.json's tables (false positives).
FA_COLUMNS = (
    ("TP", _counts("true_positives")),
    ("FA / image", fp_text),
    ("most FA in an image", lambda r: str(r["most_false_alarms_in_one_image"])),
    ("N_p", lambda r: str(int(r["n_objects"]))),
)
FP_COLUMNS = (
    ("TP", _counts("true_positives")),
    ("FP", _counts("false_positives")),
    ("N_p", lambda r: str(int(r["n_objects"]))),
)


def markdown_table(rows: dict, tail=FA_COLUMNS) -> list[str]:
    """Rows `{name: record}` as a Markdown table of Pr / Re / F1 (%) at a_o > 0.3 / 0.4 / 0.5,
    then the `tail` columns (header, cell of a record): by default the true positives, false
    alarms per image, the most in one image and N_p."""
    head = ["method"]
    for t in THETAS:
        head += [f"Pr (a_o>{t:g})", f"Re (a_o>{t:g})", f"F1 (a_o>{t:g})"]
    head += [h for h, _ in tail]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in rows.items():
        cells = [name]
        for k in range(len(THETAS)):
            cells += [f"{100 * r[x][k]:.1f}" for x in ("precision", "recall", "f1")]
        cells += [cell(r) for _, cell in tail]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _tuples(value):
    """Lists of a JSON record as the tuples of `TwinRenders`."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def summary_lines(report) -> list[str]:
    """The aim, in short: per model and calibration (at each recipe's rate), the pistols' and
    the test composites' recall at a_o > 0.3 / 0.4 / 0.5 and false alarms per image."""
    wanted = ("pistols (bag scenes)", f"revolver composites (seed {TEST_SEED})")
    rows = []
    for name, rec in report["models"].items():
        for calib, label in (("twin_calibration", "twin bags"), ("scene_calibration", "scenes")):
            if len(rec[calib]) != 1:
                return []  # a development run: several rates, no test sets
            tables = next(iter(rec[calib].values()))["aim"]
            cells = [name, f"{label}, {next(iter(rec[calib]))}"]
            for set_name in wanted:
                r = tables.get(set_name)
                if r is None:
                    return []
                cells += [
                    "/".join(f"{100 * x:.0f}" for x in r["recall"]),
                    fp_text(r),
                    str(r["most_false_alarms_in_one_image"]),
                ]
            rows.append("| " + " | ".join(cells) + " |")
    head = ["model", "calibrated on, FA per image", "pistols Re (%)", "pistols FA / image"]
    head += ["pistols most FA", "revolvers Re (%)", "revolvers FA / image", "revolvers most FA"]
    return [
        "## In short: the looks joined, on the test sets",
        "",
        "Recall in % and false alarms per image at a_o > 0.3 / 0.4 / 0.5 (the aim: the "
        "pistols at Re >= 75% with at most one false alarm per image).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
        *rows,
        "",
    ]


def report_lines(report, args) -> list[str]:
    """The Markdown report (from the report's record alone)."""
    base = TwinRenders(**{k: _tuples(v) for k, v in report["renders"].items()})
    sets = report["sets"]
    lines = [
        "# Handgun detectors trained on the twin's handgun family, on real pistols "
        "(Pr / Re / F1 in %)",
        "",
        f"Generated by `paper_repro/aism_family.py{' --small' if args.small else ''}"
        f"{' --split dev' if args.split == 'dev' else ''}"
        f"{f' --members {args.members}' if args.members else ''}"
        f"{f' --clutter-bags {args.clutter_bags}' if args.clutter_bags is not None else ''}"
        f"{f' --calibration-bags {args.calibration_bags}' if args.calibration_bags else ''}"
        f"{' --wide-poses' if args.wide_poses else ''}` "
        "(module docstring: the "
        f"protocol); recipes {', '.join(f'`{r}`' for r in report['recipes'].values())}. "
        f"Twin training renders: {base.members} members of the handgun family "
        f"(seeds from {base.member_seed}), each alone at {len(base.poses)} poses "
        f"(stage angle, tilt in degrees: {', '.join(f'({g:g}, {t:g})' for g, t in base.poses)}), "
        f"cut around their boxes: {len(base.poses) * base.members} crops"
        + (
            f", and the two views of highest visibility of {len(base.clutter_seeds)} training "
            f"bags in clutter (seeds {base.clutter_seeds[0]}-{base.clutter_seeds[-1]}, each "
            "holding the member of its seed), cut to the member's box; "
            if base.clutter_seeds
            else "; "
        )
        + f"{len(base.negative_seeds) * len(base.negative_gammas)} threat-free twin views the "
        f"training negatives, {len(base.calibration_seeds) * len(base.negative_gammas)} others "
        "the calibration images. Training crops: "
        + ", ".join(f"{k} {v}" for k, v in report["n_training_crops"].items())
        + ". Every model's looks are those of its recipe (three looks joined, as "
        "`recipes/gdxray-handgun.toml`'s operating point); `single look`: the first look "
        "alone. No pistol of the bag scenes is used in training. Runtime "
        f"{report['runtime_s']:.0f} s (twin renders {report['twin_render_s']:.0f} s; training "
        + ", ".join(f"{k} {v:.0f} s" for k, v in report["train_s"].items())
        + "; detection "
        + ", ".join(f"{k} {v:.0f} s" for k, v in report["detect_s"].items())
        + f") on {report['machine']['processor']}, {report['machine']['jax_devices'][0]}.",
        "",
        "False alarms (FA) per image at a_o > 0.3 / 0.4 / 0.5; the most FA in one image at "
        "a_o > 0.3. The development twin bags hold "
        f"{len(report['development_bag_variants']) - sum(report['development_bag_variants'])} "
        f"pistols and {sum(report['development_bag_variants'])} revolvers.",
        "",
    ]
    lines += summary_lines(report)
    for calib, what in (
        ("twin_calibration", "each look's threshold from the threat-free twin calibration views"),
        (
            "scene_calibration",
            "each look's threshold, per bag scene, from the next bag scene (its pistol ignored), "
            "as `aism_gdxray.py` calibrates",
        ),
    ):
        own_rate = all(len(rec[calib]) == 1 for rec in report["models"].values())
        if own_rate:  # each model at its recipe's rate
            groups = [{name: next(iter(rec[calib])) for name, rec in report["models"].items()}]
        else:  # the development rates, one section each
            groups = [dict.fromkeys(report["models"], f"{r:g}") for r in DEV_RATES]
        for group in groups:
            rate = "each recipe's rate" if own_rate else f"{next(iter(group.values()))}"
            lines += [
                f"## Calibrated on {'twin bags' if calib == 'twin_calibration' else 'the scenes'}"
                f", {rate}{'' if own_rate else ' false alarms per image'}",
                "",
                f"{what.capitalize()} at {rate}"
                f"{' (in brackets)' if own_rate else ''} false alarms per image.",
                "",
            ]
            for kind in ("aim", "single_look"):
                rows = {}
                for s in sets:
                    for name, rec in report["models"].items():
                        r = rec[calib].get(group[name], {}).get(kind, {}).get(s)
                        if r is not None:
                            label = f" ({group[name]})" if own_rate else ""
                            rows[f"{s}: {name}{label}"] = r
                if rows:
                    lines += [
                        f"{'The looks joined' if kind == 'aim' else 'The first look alone'}:",
                        "",
                        *markdown_table(rows),
                        "",
                    ]
    if "gdxray_protocol" in report:
        g = report["gdxray_protocol"]
        lines += [
            "## Beside: the GDXray protocol (`aism_gdxray.json`)",
            "",
            "Its models are trained on the revolver crops plus the pistols of the other four "
            "scenes, one per scene, their negatives and calibration the other scenes "
            "(`aism_gdxray.py`). The aim's operating point (Pr / Re / F1 in %):",
            "",
        ]
        rows = {k: v for k, v in (g.get("aim_tables") or {}).items() if "razor" not in k}
        lines += markdown_table(rows, FP_COLUMNS)
        lines.append("")
    return lines


if __name__ == "__main__":
    sys.exit(main())
