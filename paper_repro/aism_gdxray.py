"""AISM single-view detection on GDXray: handguns (revolver and pistols) and razor blades.

Protocols (every score is on data the scored model did not see):

- Folds: one per bag scene B0009, B0011, B0014, B0016, B0017 (one image each, ground truth
  of that image). Of the four other scenes, one (the next in the list, cyclically) is the
  fold's calibration scene and three are its training negatives (backgrounds, objects cut
  out). The fold's handgun model is trained on the revolver training crops plus the pistol
  crops of the four other scenes (`PISTOL_CROP_ANGLES`), its razor-blade model on the razor
  training crops; both never see the fold's own scene. Everything drawn in a scene (its
  pistol, the composites pasted into it) is scored by its fold's models.
- Revolver: GDXray B0049 and B0079 are one revolver in many poses. Even-numbered crops
  train; odd-numbered crops of B0049 (flat background) are composited into the bag
  scenes in turn (X-ray compositing: the bag's transmission times the crop's, the crop's
  flat background being transmission 1) at random places and sizes, giving scenes with a
  known revolver box. A place must leave the object visible and must not touch the bag's
  pistol; a crop and size that find no such place are drawn again. The bag's own pistol is
  "don't care" there: detections overlapping its box are dropped before scoring.
- Pistols: each scene's pistol, scored by its fold's handgun model (leave one scene out).
- Razor blades: B0051 and B0081 crops, even-numbered train, odd-numbered composited into
  the bags like the revolver (the bag's pistol counts as background: firing there is a
  false alarm).
- B0044_0001 (the revolver in a bad pose, 2688 x 2208, no ground truth here) and B0042
  (a pistol, no ground truth) are only shown, with the first fold's handgun model, in the
  git-ignored results/gdxray/.

Score threshold, per fold model: a false-alarm-rate calibration (`threshold_from_negatives`)
on the fold's calibration scene (its pistol ignored for the handgun models; with one image
the threshold lies just above its strongest false alarms), at `FALSE_ALARMS_PER_IMAGE`.
Every kept detection also needs `MIN_SUPPORT[object]` distinct supporting keypoints
(`DetectConfig.min_support`), and the handgun models take SIFT features of the optical
density (`HANDGUN_OPTICAL_DENSITY`) at a higher contrast threshold
(`HANDGUN_CONTRAST_THRESHOLD`), the razor-blade models an enlarged working image
(`RAZOR_UPSCALE`). These and the razor blade's voting were chosen on
development composites in the folds (seeds 2-4: other places, sizes and crops drawn than
the test composites of the default `--seed 1`); the rate, the codebook size, the merging of
overlapping modes and the handguns' voting before the folds, on `--seed 2` (one model for
all bags, their backgrounds its negatives and its calibration images). The pistols have no
development split. The aim's operating point (at most one false alarm per image) is
reported beside the tables: both votings of the main model joined (`join_detections`: the
main voting's detections, then those of the other voting, with the floor
`SECOND_LOOK_MIN_SUPPORT`, that none of them covers), for the handguns then the main voting
once more at the lower floor `THIRD_LOOK_MIN_SUPPORT`, and for them the boxes of one
object fused, weighted by their supporting keypoints (`AIM_FUSED`); each look calibrated
the same way at the rate `AIM_FALSE_ALARMS_PER_IMAGE` of each object (the looks, the
fusion and the rates chosen on the development composites: the two votings miss
different revolvers, and thin side and top views have few keypoints).

Voting (`VOTING`, chosen on the development composites): rotation-aware
(`DetectConfig.rotation_voting`) for the handguns, scale-only for the razor blade. The
other voting is scored too and listed after the tables: for the razor blade with the same
model, for the handguns (scale-only) with models whose pistol crops also have 45-degree copies
(`PISTOL_CROP_ANGLES`, the recipe that suited scale-only voting). The handguns'
rotation-aware boxes are moved part of the way towards the extent of each detection's
supporting keypoints (`DetectConfig.keypoint_box_weight`, `HANDGUN_KEYPOINT_BOX`, chosen on
the development composites among other box rules: the mean of the votes' boxes is too square
for thin views), and so are the razor blade's scale-only boxes (`RAZOR_KEYPOINT_BOX`).

Writes `paper_repro/results/aism_gdxray.md`, `.csv` and `.json` (numbers only; figures of
GDXray images go to `paper_repro/results/gdxray/`, never into the repository).

Run: `python paper_repro/aism_gdxray.py [--small] [--gdxray ROOT]`.
GDXray: Mery et al. (2015), J Nondestruct Eval 34(4):42; research and education use only.
"""

import argparse
import dataclasses
import json
import pathlib
import sys
import time

import cv2
import numpy as np

import xrayjax
from xrayjax.data import GDXray
from xrayjax.detection import (
    DetectConfig,
    Detections,
    TrainConfig,
    detect,
    join_detections,
    object_transmission,
    segment_object,
    threshold_from_negatives,
    train_aism,
)
from xrayjax.evaluation import evaluate, format_table, iou_matrix

THETAS = (0.3, 0.4, 0.5)
PISTOL_SCENES = {"B0009": 1, "B0011": 1, "B0014": 1, "B0016": 1, "B0017": 3}
RESULTS = pathlib.Path(__file__).resolve().parent / "results"
# Mean false alarms per negative bag image allowed when setting each model's threshold
# (chosen on the development composites).
FALSE_ALARMS_PER_IMAGE = 0.2
# The aim's operating point (at most one false alarm per image): both votings joined, each
# calibrated the same way at this rate, reported beside the tables. Per object (chosen on
# the development composites): at 1 per calibration image the razor blade gave 1.2 false
# alarms per development image (the handguns 0.01); any rate below 1 keeps none of the
# single calibration image's false alarms, hence the razor blade's 0.5.
AIM_FALSE_ALARMS_PER_IMAGE = {"handgun": 1.0, "razor": 0.5}
DEV_SEED = 2
# Voting of each object's tables, chosen on the development composites (the other voting
# is listed after the tables): rotation-aware for the handguns, scale-only for the razor
# blade (in the folds with `MIN_SUPPORT`).
VOTING = {"handgun": "rotation", "razor": "scale"}
# In-plane rotations (degrees) of the pistol crops cut from the scenes, per voting. The
# 45-degree copies (on an edge-replicated canvas, whose whole area the training then takes
# for the object) helped scale-only voting; with rotation-aware voting their outlines give
# far too large boxes, and the model's own rotated views (`TrainConfig.rotations`) suffice.
PISTOL_CROP_ANGLES = {"rotation": (0.0,), "scale": (0.0, 45.0)}
# Handguns, rotation-aware voting: each box moves this far towards the extent of its
# supporting keypoints (`DetectConfig.keypoint_box_weight`; chosen on the development
# composites: same F1 at a_o > 0.3, higher at a_o > 0.5 than the mean box alone).
HANDGUN_KEYPOINT_BOX = 0.35
# Razor blades, scale-only voting: the same rule, further (chosen on the development
# composites among 0.35 to 1: 75 -> 81 of 120 blades at a_o > 0.5, 94 -> 96 at a_o > 0.3,
# the mean box being too square for blades seen at a slant).
RAZOR_KEYPOINT_BOX = 0.55
# Per object, a kept detection needs this many distinct supporting keypoints
# (`DetectConfig.min_support`, applied before the merge; chosen on the development
# composites in the folds, seeds 2-4: without it, the folds' unseen bags give many false
# alarms of one to three keypoints that outscore, and absorb, weak true detections).
MIN_SUPPORT = {"handgun": 4, "razor": 9}
# Razor blades (60-100 pixels long in the bags) are detected on a working image enlarged
# this many times (`DetectConfig.upscale`), by a model trained at this many times their
# size (`TrainConfig.object_size` 80 -> 160; chosen on the development composites: at
# their own resolution too few of a blade's keypoints agree on one mode). Not for the
# handguns, where it did not help.
RAZOR_UPSCALE = 2.0
# The aim's operating point joins to the main voting the other voting of the same model,
# with this support floor (chosen on the development composites for the handguns, among
# 6, 8, 10, 12 and 15: the most revolvers found, then the fewest false alarms; the razor
# blade keeps its floor, the join changed nothing for it there).
SECOND_LOOK_MIN_SUPPORT = {"handgun": 8, "razor": MIN_SUPPORT["razor"]}
# The aim's operating point then joins the handguns' main voting once more, at this lower
# support floor: thin side and top views of the revolver have too few keypoints for the main
# floor (chosen on the development composites: 116 -> 118 of 120 revolvers at a_o > 0.3,
# 0.13 false alarms per image, at most one in any image; at floor 2, 116 and 0.47; a fourth
# look, scale-only at floor 4, found 119 but with two false alarms in one image). Not for
# the razor blade.
THIRD_LOOK_MIN_SUPPORT = {"handgun": 3}
# Whether the aim's looks fuse the boxes of one object, weighted by their distinct
# supporting keypoints (`join_detections` with supports), rather than keep the first look's
# box (chosen on the development composites: the revolver's main voting and second look,
# 114 -> 116 of 120 at a_o > 0.3, 103 -> 102 at a_o > 0.5, false alarms 2 -> 0; the razor
# blade's 105 -> 106 at a_o > 0.3 but 91 -> 79 at a_o > 0.5, so not for it).
AIM_FUSED = {"handgun": True, "razor": False}
# Handgun models: SIFT on the optical density (`TrainConfig.optical_density`; chosen on the
# development composites in the folds: a gun over clutter keeps its edges). Not for the
# razor blade, whose faint blade loses its keypoints there.
HANDGUN_OPTICAL_DENSITY = True
# Handgun models: SIFT contrast threshold (`TrainConfig.contrast_threshold`, OpenCV's
# default 0.04; chosen on the development composites in the folds, among 0.02 to 0.1:
# fewer, stronger keypoints on the optical density match the revolver's words more
# reliably). The razor blade keeps OpenCV's default: its faint blade loses its keypoints
# at 0.06, and 0.03 gave many more false alarms.
HANDGUN_CONTRAST_THRESHOLD = 0.08
RAZOR_CONTRAST_THRESHOLD = 0.04


def composite(bag: np.ndarray, crop: np.ndarray, size: float, rng: np.random.Generator, avoid=None):
    """Paste `crop` (object on flat background) into `bag` so that its object's longer side
    is `size` pixels, multiplying transmissions; returns (image, object box). The place is
    drawn at random among those (up to 200 tries) where the bag is not opaque (median gray
    above 90, so that the object stays visible) and that do not touch the `avoid` boxes;
    `None` when no try gives such a place."""
    mask = segment_object(crop)
    ys, xs = np.nonzero(mask)
    obj = max(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
    f = size / obj
    c = cv2.resize(crop, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    m = (
        cv2.resize(mask.astype(np.uint8), (c.shape[1], c.shape[0]), interpolation=cv2.INTER_NEAREST)
        > 0
    )
    t = object_transmission(c, m)
    h, w = bag.shape
    ch, cw = t.shape
    if ch >= h or cw >= w:
        raise ValueError("crop larger than bag")
    avoid = np.zeros((0, 4)) if avoid is None else np.asarray(avoid, float).reshape(-1, 4)
    for _ in range(200):
        y0 = int(rng.integers(0, h - ch))
        x0 = int(rng.integers(0, w - cw))
        region = np.array([[x0, y0, x0 + cw, y0 + ch]], float)
        clear = avoid.shape[0] == 0 or float(np.asarray(iou_matrix(region, avoid)).max()) == 0.0
        if clear and np.median(bag[y0 : y0 + ch, x0 : x0 + cw][m]) > 90:
            break
    else:
        return None
    out = bag.astype(np.float64)
    out[y0 : y0 + ch, x0 : x0 + cw] *= t
    ys, xs = np.nonzero(m)
    box = np.array([x0 + xs.min(), y0 + ys.min(), x0 + xs.max() + 1.0, y0 + ys.max() + 1.0])
    return np.round(out).astype(np.uint8), box


def drop_dont_care(dets: Detections, ignore: np.ndarray) -> tuple[np.ndarray, ...]:
    """`(boxes, scores, distinct support)` of the detections that do not overlap any
    `ignore` box (IoU > 0.1)."""
    found = dets.boxes, dets.scores, dets.distinct_support()
    if ignore.shape[0] == 0 or dets.boxes.shape[0] == 0:
        return found
    keep = np.asarray(iou_matrix(dets.boxes, ignore)).max(axis=1) <= 0.1
    return tuple(a[keep] for a in found)


def rotated_copies(image: np.ndarray, angles) -> list[np.ndarray]:
    """`image` rotated by each angle (degrees) on a canvas that holds it, edge-replicated."""
    out = []
    h, w = image.shape
    for a in angles:
        r = cv2.getRotationMatrix2D((w / 2, h / 2), float(a), 1.0)
        cos, sin = abs(r[0, 0]), abs(r[0, 1])
        nw, nh = int(np.ceil(h * sin + w * cos)), int(np.ceil(h * cos + w * sin))
        r[0, 2] += nw / 2 - w / 2
        r[1, 2] += nh / 2 - h / 2
        out.append(cv2.warpAffine(image, r, (nw, nh), borderMode=cv2.BORDER_REPLICATE))
    return out


def sweep(dets, gts, thresholds):
    """F1 at a_o > 0.5 (and Pr, Re) for every score threshold."""
    rows = []
    for t in thresholds:
        kept = [(b[s >= t], s[s >= t]) for b, s in dets]
        table = evaluate(kept, gts, THETAS)
        rows.append({"threshold": t, **{k: v for k, v in table.as_dict().items() if k != "thetas"}})
    return rows


def draw(path: pathlib.Path, image: np.ndarray, boxes, scores, gt=()):
    fig = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    th = max(2, round(max(image.shape) / 400))
    for b in gt:
        cv2.rectangle(fig, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), (0, 200, 0), th)
    for b, s in zip(boxes, scores, strict=True):
        cv2.rectangle(fig, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), (0, 0, 255), th)
        cv2.putText(
            fig,
            f"{s:.1f}",
            (int(b[0]) + 3, int(b[1]) + 14 * th),
            0,
            0.45 * th,
            (0, 0, 255),
            th // 2,
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--small", action="store_true", help="fewer crops and test scenes (quick run)"
    )
    parser.add_argument("--gdxray", default=None, help="GDXray root (default: $XRAYJAX_GDXRAY)")
    parser.add_argument(
        "--seed", type=int, default=1, help="seed of the composites' places and sizes"
    )
    args = parser.parse_args(argv)
    try:
        data = GDXray(args.gdxray)
        data.series_path("B0049")
    except (FileNotFoundError, ValueError) as err:
        print(f"GDXray not available ({err}); this script needs GDXray.", file=sys.stderr)
        return 1
    t_start = time.time()
    rng = np.random.default_rng(args.seed)
    every = 8 if args.small else 2
    n_composites = 10 if args.small else 40
    figures = RESULTS / "gdxray"

    def crops_of(series, parity):
        nums = [k for k in data.image_numbers(series) if k % 2 == parity]
        return [data.load_image(series, k) for k in nums[::every]]

    revolver_train = crops_of("B0049", 0) + crops_of("B0079", 0)
    # B0079's crops carry their bag clutter: only B0049's (flat background) are composited.
    revolver_test = crops_of("B0049", 1)
    razor_train = crops_of("B0051", 0) + crops_of("B0081", 0)
    razor_test = crops_of("B0051", 1)

    scenes = {}
    for s, k in PISTOL_SCENES.items():
        if k in data.image_numbers(s):
            scenes[s] = (data.load_image(s, k), data.ground_truth(s)[k])
    # Codebook of 4000 words (chosen on the development composites over 2000).
    train_cfg = TrainConfig(
        rotations=(0.0, 90.0, 180.0, 270.0),
        flip=True,
        codebook_size=4000,
        optical_density=HANDGUN_OPTICAL_DENSITY,
        contrast_threshold=HANDGUN_CONTRAST_THRESHOLD,
    )
    variants = {
        "rotation": DetectConfig(rotation_voting=True),
        "scale": DetectConfig(rotation_voting=False),
    }
    configs = {
        obj: {v: dataclasses.replace(c, min_support=k) for v, c in variants.items()}
        for obj, k in MIN_SUPPORT.items()
    }
    configs["razor"] = {
        v: dataclasses.replace(c, upscale=RAZOR_UPSCALE) for v, c in configs["razor"].items()
    }
    configs["handgun"]["rotation"] = dataclasses.replace(
        configs["handgun"]["rotation"], keypoint_box_weight=HANDGUN_KEYPOINT_BOX
    )
    configs["razor"]["scale"] = dataclasses.replace(
        configs["razor"]["scale"], keypoint_box_weight=RAZOR_KEYPOINT_BOX
    )
    other = {"rotation": "scale", "scale": "rotation"}
    for obj, c in configs.items():
        c["second"] = dataclasses.replace(
            c[other[VOTING[obj]]], min_support=SECOND_LOOK_MIN_SUPPORT[obj]
        )
    for obj, floor in THIRD_LOOK_MIN_SUPPORT.items():
        configs[obj]["third"] = dataclasses.replace(configs[obj][VOTING[obj]], min_support=floor)
    # The aim's looks of each object, in the order they are joined.
    aim_looks = {
        obj: [VOTING[obj], "second", *(["third"] if "third" in c else [])]
        for obj, c in configs.items()
    }
    report: dict = {
        "package_versions": xrayjax.package_versions(),
        "seed": args.seed,
        "voting": VOTING,
        "pistol_crop_angles": PISTOL_CROP_ANGLES,
        "detect_configs": {
            obj: {k: dataclasses.asdict(v) for k, v in c.items()} for obj, c in configs.items()
        },
        "train_config": train_cfg.to_json(),
        "false_alarms_per_image": FALSE_ALARMS_PER_IMAGE,
        "min_support": MIN_SUPPORT,
    }
    tables, sweeps, thresholds_used = {}, {}, {}
    aim_tables, aim_thresholds = {}, {}
    other_tables, other_thresholds = {}, {}
    thresholds = [0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0]

    def background_of(image, boxes):
        mask = np.ones(image.shape, bool)
        for x1, y1, x2, y2 in np.round(boxes).astype(int):
            mask[max(y1, 0) : y2 + 1, max(x1, 0) : x2 + 1] = False
        return image, mask

    def pistol_crops(names, voting):
        out = []
        for s in names:
            image, boxes = scenes[s]
            for x1, y1, x2, y2 in np.round(boxes).astype(int):
                crop = image[max(y1, 0) : y2 + 1, max(x1, 0) : x2 + 1]
                out.extend(rotated_copies(crop, PISTOL_CROP_ANGLES[voting]))
        return out

    def handgun_models(pistol_scenes, negative_scenes):
        """One handgun model per voting (each with its pistol-crop recipe)."""
        return {
            v: train_aism(
                revolver_train + pistol_crops(pistol_scenes, v),
                train_cfg,
                negatives=[background_of(*scenes[s]) for s in negative_scenes],
            )
            for v in variants
        }

    def calibrated(model, names, ignore_pistols, voting, obj="handgun", rate=None):
        """The model's threshold from its false alarms on the bag images `names`, at `rate`
        false alarms per image (default `FALSE_ALARMS_PER_IMAGE`)."""
        return threshold_from_negatives(
            model,
            [scenes[s][0] for s in names],
            configs[obj][voting],
            FALSE_ALARMS_PER_IMAGE if rate is None else rate,
            ignore=[scenes[s][1] for s in names] if ignore_pistols else None,
        ).threshold

    def above(found, t):
        """`(boxes, scores)` of the `(boxes, scores, support)` detections scoring at least
        `t`."""
        b, s = found[:2]
        return b[s >= t], s[s >= t]

    def look_name(obj, look):
        """How the report names an aim look."""
        names = {
            "second": f"{other[VOTING[obj]]} (second look)",
            "third": f"{VOTING[obj]} (third look)",
        }
        return names.get(look, look)

    def at_zero(voting, obj="handgun"):
        return dataclasses.replace(configs[obj][voting], threshold=0.0)

    # Folds, one per bag scene b: the fold's models never see b (neither its pistol crop
    # nor its background); of the four other scenes one (the next, cyclically) is the
    # calibration scene, the other three are the training negatives.
    bags = list(scenes)
    calibration_scenes = {b: bags[(j + 1) % len(bags)] for j, b in enumerate(bags)}
    negatives_of = {b: [s for s in bags if s not in (b, calibration_scenes[b])] for b in bags}

    def fold_thresholds(models, obj, ignore_pistols):
        """Each fold's thresholds from its calibration scene: per voting at
        `FALSE_ALARMS_PER_IMAGE` (`[voting][bag]`), and at the aim's rate the main model's
        with the main voting and with the second look (`[main voting or "second"][bag]`);
        also recorded under `obj` for the report."""
        t = {
            v: {
                b: calibrated(models[b][v], [calibration_scenes[b]], ignore_pistols, v, obj)
                for b in bags
            }
            for v in variants
        }
        main = VOTING[obj]
        aim = {
            look: {
                b: calibrated(
                    models[b][main],
                    [calibration_scenes[b]],
                    ignore_pistols,
                    look,
                    obj,
                    rate=AIM_FALSE_ALARMS_PER_IMAGE[obj],
                )
                for b in bags
            }
            for look in aim_looks[obj]
        }
        thresholds_used[obj], other_thresholds[obj] = t[main], t[other[main]]
        aim_thresholds[obj] = aim
        return t, aim

    def further_looks(models, obj, name, image, dets):
        """The main model's detections on `image` with the aim's further looks
        (`configs[obj]["second"]`, `["third"]`), added to `dets`, those of `models[name]` by
        voting, which are reused where they are the same."""
        main = VOTING[obj]
        for look in aim_looks[obj][1:]:
            same = [
                v
                for v in variants
                if models[name][main] is models[name][v] and configs[obj][look] == configs[obj][v]
            ]
            dets[look] = (
                dets[same[0]] if same else detect(models[name][main], image, at_zero(look, obj))
            )
        return dets

    def joined(found, obj, name, t_aim):
        """The aim's operating point on one image: the main voting's detections at its aim
        threshold, joined by those of each further look of the same model at its own
        (`join_detections`; with `AIM_FUSED[obj]` the boxes of one object fused by their
        support)."""

        def at_aim(look):
            keep = found[look][1] >= t_aim[look][name]
            return tuple(a[keep] for a in found[look])

        b, s, p = at_aim(aim_looks[obj][0])
        for look in aim_looks[obj][1:]:
            b2, s2, p2 = at_aim(look)
            fuse = (p, p2) if AIM_FUSED[obj] else (None, None)
            merge_iou = configs[obj][VOTING[obj]].merge_iou
            b, s, _, p = join_detections(b, s, b2, s2, merge_iou, *fuse)  # p: None unfused
        return b, s

    def score_composites(models, obj, crops, size_range, drop_pistol, n_draw, prefix, t, t_aim):
        """Test crops composited into the bags in turn, each scored by its bag's fold models
        `models[bag][voting]` with every voting: the tables of the main and the other voting
        at the fold thresholds `t[voting][bag]`, the main sweep, and the table of the main
        model's looks joined at the aim's fold thresholds `t_aim[look][bag]`
        (`joined`). A crop and size for which the bag has no place (`composite`) are drawn
        again."""
        main, other_voting = VOTING[obj], other[VOTING[obj]]
        dets = {v: [] for v in variants}
        kept = {"main": [], "other": [], "aim": []}
        gts = []
        for i in range(n_composites):
            name = bags[i % len(bags)]
            bag, pistol = scenes[name]
            for _ in range(50):
                crop = crops[int(rng.integers(len(crops)))]
                placed = composite(bag, crop, float(rng.uniform(*size_range)), rng, pistol)
                if placed is not None:
                    break
            else:
                raise RuntimeError(f"no place found in bag {name} for a test crop")
            image, box = placed
            found = {v: detect(models[name][v], image, at_zero(v, obj)) for v in variants}
            found = further_looks(models, obj, name, image, found)
            found = {
                k: drop_dont_care(d, pistol if drop_pistol else np.zeros((0, 4)))
                for k, d in found.items()
            }
            for v in variants:
                dets[v].append(found[v][:2])
            kept["main"].append(above(found[main], t[main][name]))
            kept["other"].append(above(found[other_voting], t[other_voting][name]))
            kept["aim"].append(joined(found, obj, name, t_aim))
            gts.append(box[None, :])
            if i < n_draw:
                draw(figures / f"{prefix}_composite_{i}.png", image, *kept["main"][-1], gts[-1])
        return (
            evaluate(kept["main"], gts, THETAS),
            evaluate(kept["other"], gts, THETAS),
            sweep(dets[main], gts, thresholds),
            evaluate(kept["aim"], gts, THETAS),
        )

    # Handgun folds: revolver training crops plus the pistol crops of the four other scenes.
    main_v, other_v = VOTING["handgun"], other[VOTING["handgun"]]
    t0 = time.time()
    handgun = {b: handgun_models([s for s in bags if s != b], negatives_of[b]) for b in bags}
    report["handgun_train_s"] = (time.time() - t0) / (len(bags) * len(variants))
    t_hand, t_hand_aim = fold_thresholds(handgun, "handgun", True)
    name = "revolver (held-out crops in bags)"
    tables[name], other_tables[name], sweeps["revolver"], aim_tables[name] = score_composites(
        handgun,
        "handgun",
        revolver_test,
        (150, 230),
        True,
        6,
        "revolver",
        t_hand,
        t_hand_aim,
    )

    # B0044 (bad pose, full size) and B0042 shown, with the first fold's model.
    for s, k in (("B0044", 1), ("B0042", 1)):
        if k in data.image_numbers(s):
            image = data.load_image(s, k)
            cfg = dataclasses.replace(configs["handgun"][main_v], threshold=t_hand[main_v][bags[0]])
            t0 = time.time()
            d = detect(handgun[bags[0]][main_v], image, cfg)
            report[f"{s}_detect_s"] = time.time() - t0
            report[f"{s}_detections"] = {
                "boxes": d.boxes.round(1).tolist(),
                "scores": d.scores.round(3).tolist(),
            }
            draw(figures / f"{s}_{k:04d}.png", image, d.boxes, d.scores)

    # Pistols: each scene scored by its fold's models (leave one scene out).
    raw, gts = [], []
    kept = {v: [] for v in variants}
    aim_kept = []
    for held in bags:
        image, boxes = scenes[held]
        found = {v: detect(handgun[held][v], image, at_zero(v)) for v in variants}
        found = further_looks(handgun, "handgun", held, image, found)
        found = {k: drop_dont_care(d, np.zeros((0, 4))) for k, d in found.items()}
        for v in variants:
            kept[v].append(above(found[v], t_hand[v][held]))
        raw.append(found[main_v][:2])
        aim_kept.append(joined(found, "handgun", held, t_hand_aim))
        gts.append(boxes)
        draw(figures / f"pistol_{held}.png", image, *kept[main_v][-1], boxes)
    report["calibration_scenes"] = calibration_scenes
    name = "pistols (leave one scene out)"
    tables[name] = evaluate(kept[main_v], gts, THETAS)
    other_tables[name] = evaluate(kept[other_v], gts, THETAS)
    aim_tables[name] = evaluate(aim_kept, gts, THETAS)
    sweeps["pistols"] = sweep(raw, gts, thresholds)

    # Razor-blade folds (one model per fold; both votings).
    # 2000 words: the larger codebook did not help the razor blade on the development run.
    razor_cfg = dataclasses.replace(
        train_cfg,
        object_size=80.0 * RAZOR_UPSCALE,
        codebook_size=2000,
        optical_density=False,
        contrast_threshold=RAZOR_CONTRAST_THRESHOLD,
    )
    razor = {}
    for b in bags:
        model = train_aism(
            razor_train,
            razor_cfg,
            negatives=[background_of(*scenes[s]) for s in negatives_of[b]],
        )
        razor[b] = dict.fromkeys(variants, model)
    t_razor, t_razor_aim = fold_thresholds(razor, "razor", False)
    name = "razor blades (held-out crops in bags)"
    tables[name], other_tables[name], sweeps["razor"], aim_tables[name] = score_composites(
        razor,
        "razor",
        razor_test,
        (60, 100),
        False,
        4,
        "razor",
        t_razor,
        t_razor_aim,
    )

    report["thresholds"] = thresholds_used
    report["tables"] = {k: v.as_dict() for k, v in tables.items()}
    report["other_voting_thresholds"] = other_thresholds
    report["other_voting_tables"] = {k: v.as_dict() for k, v in other_tables.items()}
    report["threshold_sweeps"] = sweeps
    report["aim_false_alarms_per_image"] = AIM_FALSE_ALARMS_PER_IMAGE
    report["aim_thresholds"] = aim_thresholds
    report["aim_tables"] = {k: v.as_dict() for k, v in aim_tables.items()}
    report["small"] = bool(args.small)
    report["runtime_s"] = time.time() - t_start
    suffix = ("" if args.seed == 1 else f"_dev{args.seed}") + ("_small" if args.small else "")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"aism_gdxray{suffix}.csv").write_text(
        format_table(tables, fmt="csv", percent=False)
    )
    (RESULTS / f"aism_gdxray{suffix}.json").write_text(json.dumps(report, indent=1))
    split = (
        "test composites (seed 1)"
        if args.seed == 1
        else f"development composites (seed {args.seed}; the pistol folds are the test ones)"
    )

    def fold_line(ts):
        return ", ".join(f"{b} {t:.2f} (from {calibration_scenes[b]})" for b, t in ts.items())

    def threshold_line(ts, sep=", "):
        return sep.join(
            f"{k} {v:.2f}"
            if not isinstance(v, dict)
            else f"{k} " + "/".join(f"{x:.2f}" for x in v.values())
            for k, v in ts.items()
        )

    def fp_line(tabs):
        return "; ".join(
            f"{k.split(' (')[0]} " + "/".join(f"{fp / v.n_images:.2f}" for fp in v.false_positives)
            for k, v in tabs.items()
        )

    lines = [
        "# AISM single-view detection on GDXray (Pr / Re / F1 in %, eq. 8)",
        "",
        f"{split.capitalize()}. Voting: {VOTING['handgun']} for the handguns (revolver, "
        f"pistols), {VOTING['razor']} for the razor blade (`rotation`: rotation-aware, "
        "`scale`: scale only); the handguns' rotation-aware boxes moved "
        f"{HANDGUN_KEYPOINT_BOX:g} of the way towards their supporting keypoints' extent "
        f"(`keypoint_box_weight`), the razor blade's {VOTING['razor']} boxes "
        f"{RAZOR_KEYPOINT_BOX:g} of the way; every detection supported by at least "
        f"{MIN_SUPPORT['handgun']} (handguns) or {MIN_SUPPORT['razor']} (razor blade) "
        "distinct keypoints (`min_support`); the handgun models' SIFT features "
        f"{'of the optical density' if HANDGUN_OPTICAL_DENSITY else 'of the gray levels'} "
        "(`optical_density`) at SIFT contrast threshold "
        f"{HANDGUN_CONTRAST_THRESHOLD:g} (`contrast_threshold`; "
        f"{RAZOR_CONTRAST_THRESHOLD:g} for the razor blade); "
        "the razor blade detected on a working image enlarged "
        f"{RAZOR_UPSCALE:g} times (`upscale`) by models trained at that many times its size. "
        "One fold per bag scene: its composites and its pistol are scored by models that never "
        "saw that scene. Score threshold of each fold's model from its false alarms on the "
        "fold's calibration scene (not one of its training negatives), at "
        f"{FALSE_ALARMS_PER_IMAGE:g} false alarms per image (`threshold_from_negatives`): "
        f"handgun folds {fold_line(thresholds_used['handgun'])}; razor-blade folds "
        f"{fold_line(thresholds_used['razor'])}; "
        f"{'--small run; ' if args.small else ''}runtime {report['runtime_s']:.0f} s.",
        "",
        format_table(tables),
        "False alarms per image (a_o > 0.3 / 0.4 / 0.5): " + fp_line(tables) + ".",
        "",
        f"For comparison, the other voting (handguns: {other[VOTING['handgun']]}, with their "
        f"pistol-crop recipe {PISTOL_CROP_ANGLES[other[VOTING['handgun']]]}; razor blade: "
        f"{other[VOTING['razor']]}, same model), calibrated the same "
        f"way (thresholds of the folds {'/'.join(bags)}: "
        + threshold_line(other_thresholds)
        + "):",
        "",
        format_table(other_tables),
        "False alarms per image: " + fp_line(other_tables) + ".",
        "",
        "At the aim's operating point (at most one false alarm per image): the main voting's "
        "detections joined by those of the other voting with the same model (the main "
        "table's), supported by at least "
        f"{SECOND_LOOK_MIN_SUPPORT['handgun']} (handguns) or "
        f"{SECOND_LOOK_MIN_SUPPORT['razor']} (razor blade) distinct keypoints, that none of "
        "them covers (`join_detections`), then for the handguns by those of the main voting "
        f"again at the floor {THIRD_LOOK_MIN_SUPPORT['handgun']} (third look); the handguns' "
        "boxes of one object fused, weighted by their supporting keypoints; each look's "
        "threshold calibrated the same way at "
        f"{AIM_FALSE_ALARMS_PER_IMAGE['handgun']:g} (handguns) or "
        f"{AIM_FALSE_ALARMS_PER_IMAGE['razor']:g} (razor blade) false alarms per negative "
        f"image (thresholds of the folds {'/'.join(bags)}: "
        + threshold_line(
            {
                f"{obj} {look_name(obj, v)}": ts
                for obj, per_voting in aim_thresholds.items()
                for v, ts in per_voting.items()
            },
            sep="; ",
        )
        + "):",
        "",
        format_table(aim_tables),
        "False alarms per image: " + fp_line(aim_tables) + ".",
        "",
        "F1 at a_o > 0.5 against a fixed score threshold (not used above; this shows how "
        "poorly one absolute threshold suits every object):",
        "",
        "| threshold | " + " | ".join(sweeps) + " |",
        "|---|" + "---|" * len(sweeps),
    ]
    for j, t in enumerate(thresholds):
        lines.append(
            f"| {t:g} | " + " | ".join(f"{100 * sweeps[k][j]['f1'][2]:.1f}" for k in sweeps) + " |"
        )
    (RESULTS / f"aism_gdxray{suffix}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
