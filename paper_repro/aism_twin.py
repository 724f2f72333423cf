"""AISM single-view detection on digital-twin bags at good and bad poses.

For each threat (handgun, razor blade):

- Training: the threat alone is rendered by the twin (`xrayjax.sim.render` of a scene that
  holds only the threat) face-on and turned on the stage and tilted (`train_poses`); each
  render, cut around the threat's box, is a training crop, with in-plane rotated and
  mirrored copies (`TrainConfig.rotations`, `flip`). Threat-free twin bags are the
  negatives. With procedural textures, further training crops show the threat inside
  clutter (as GDXray's B0079 does): the good-pose views of the training bags (seeds
  disjoint from the development and test bags), cut tightly around the threat's box (a
  crop with cluttered border counts as all object). The threat is the procedural one
  (`procedural_threat`) by default; with `--textures gdxray` (GDXray at
  `$XRAYJAX_GDXRAY`) it is the slab made from real training crops (`gdxray_threat`:
  B0049 for the handgun, B0051 for the razor blade), training on a few of them; test bags
  whose threat comes from a training crop are skipped, so every scored threat comes from
  a held-out crop.
- Score threshold: the one of highest F1 (mean over a_o > 0.3, 0.4, 0.5) on development
  bags (`N_DEV_BAGS`, their good- and bad-pose views, seeds below the test seeds) together
  with further views of threat-free bags (not used as negatives), where every detection is
  a false alarm. The detector's recipe (`RECIPE`, from `xrayjax.pipelines.twin_recipe`:
  recipes/twin-<threat>.toml, shared with the twin system: training settings, clutter
  training bags, detection settings, support floor) and the single-view `KEYPOINT_BOX`
  were chosen on the same development bags.
- Test: twin bags (`make_bag`, seeds disjoint from those above) with the threat at a random
  3D pose. The stage angle is scanned (`STAGE_SCAN`) and a view where the threat's
  visibility (projected area relative to face-on, `xrayjax.sim.visibility`) is highest is
  a good pose, where it is lowest (near edge-on) a bad pose; `VIEWS_PER_CLASS` views of
  each class, `MIN_SEPARATION_DEG` apart on the stage. `detect` runs on each view; Pr / Re
  / F1 at a_o > 0.3, 0.4, 0.5 (`xrayjax.evaluation.evaluate`) per pose class against the
  twin's exact threat box (`threat_box`).
- Pose: reference poses (`xrayjax.detection.reference_poses`) rendered by the twin at
  the recipe's `reference_gammas`; each true detection's pose class (GP / D / DE of
  `pose_state`) is estimated (eq. 1) and compared with the class of its view's true
  visibility.

Writes `paper_repro/results/aism_twin.md`, `.csv`, `.json` and the figure `aism_twin.png`
(procedural textures: twin images only). With GDXray textures the tables go to
`aism_twin_gdxray.*` and the figure (GDXray-derived pixels) to the git-ignored
`results/gdxray/`. `--small`: fewer bags, tables only (file names get `_small`).

Run: `python paper_repro/aism_twin.py [--small] [--textures procedural|gdxray]`.
"""

import argparse
import dataclasses
import json
import os
import pathlib
import sys
import time

import cv2
import jax
import numpy as np

import xrayjax
from xrayjax import sim
from xrayjax.data import GDXray
from xrayjax.detection import (
    DetectConfig,
    crop_around,
    detect,
    pose_state,
    train_aism,
)
from xrayjax.evaluation import evaluate, format_table, iou_matrix
from xrayjax.pipelines import (
    clutter_crops,
    good_views,
    recipe_path,
    twin_recipe,
    twin_reference_poses,
)

THETAS = (0.3, 0.4, 0.5)
RESULTS = pathlib.Path(__file__).resolve().parent / "results"
# Stage scan of every test bag (degrees), and the views kept per pose class.
STAGE_SCAN = tuple(float(g) for g in range(0, 360, 10))
VIEWS_PER_CLASS = 2
MIN_SEPARATION_DEG = 60.0


# The twin detector's recipe per threat (`xrayjax.pipelines.twin_recipe`, from
# recipes/twin-<threat>.toml: training renders and settings, clutter training bags, negatives,
# detection settings and support floor, reference poses), shared with the twin system of
# active_twin.py and `xrayjax demo`; chosen on this script's development bags (the figures are
# in the recipe files' [development] tables).
RECIPE = {kind: twin_recipe(kind) for kind in sim.THREATS}
RECIPE_PATHS = {kind: recipe_path(f"twin-{kind}") for kind in sim.THREATS}
# Boxes moved towards the extent of their supporting keypoints (`keypoint_box_weight`): the
# mean of the votes' boxes mixes the rotated training views and is too square. Mean IoU of
# the handgun's 16 true detections on the development bags' good-pose views: 0.663 / 0.680 /
# 0.694 / 0.704 / 0.714 at 0 / 0.35 / 0.6 / 0.8 / 1 (the same detections at every weight).
# The razor blade's gained nothing from it before. With GDXray textures the handgun's
# development F1 fell from 0.17 to 0.10 at weight 1 (keypoints of the real clutter join its
# modes and widen their extent), so there the boxes stay the votes' mean.
KEYPOINT_BOX = {
    "procedural": {"handgun": 1.0, "razor_blade": 0.0},
    "gdxray": {"handgun": 0.0, "razor_blade": 0.0},
}


def detect_config(kind: str, source: str) -> DetectConfig:
    """The recipe's detection settings for a threat with the given textures, with the
    single-view keypoint box (`KEYPOINT_BOX`)."""
    return dataclasses.replace(RECIPE[kind].detect, keypoint_box_weight=KEYPOINT_BOX[source][kind])


GDXRAY_SERIES = {"handgun": "B0049", "razor_blade": "B0051"}
# Bag seeds: development bags (settings and score threshold chosen on them) from 2001 /
# 3001; test bags from 2101 / 3101. Training bags (threat in clutter, procedural textures
# only): the recipe's `clutter_seeds`.
SEEDS = {"handgun": 2100, "razor_blade": 3100}
DEV_SEEDS = {"handgun": 2000, "razor_blade": 3000}
N_DEV_BAGS = 8
# Threat-free bags: those of the recipe's `negative_seeds` (the same for both threats) give
# training negatives and calibration views; CALIBRATION_BAGS further bags (the next seeds)
# only calibration views (three each).
NEGATIVE_SEEDS = RECIPE["handgun"].negative_seeds
CALIBRATION_BAGS = 3


def clutter_seeds(kind: str, small: bool) -> tuple[int, ...]:
    """Seeds of the threat's training bags in clutter (the recipe's; at most 2 in the quick
    run)."""
    seeds = RECIPE[kind].clutter_seeds
    return seeds[:2] if small else seeds


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def threat_alone(slab, kind: str) -> sim.Scene:
    return sim.make_scene([], threat=slab, threat_name=kind)


def render_alone(scene, rig, gamma_deg, tilt_deg, key):
    g, t = np.deg2rad(gamma_deg), np.deg2rad(tilt_deg)
    image = np.asarray(sim.render(scene, rig, g, key, tilt=t, quantize=True))
    box = np.asarray(sim.threat_box(scene, rig, g, t), float)
    vis = float(sim.visibility(scene, rig, g, t))
    return image, box, vis


def prototypes(kind: str, source: str, rig, small: bool):
    """Training threats: the procedural one, or slabs of a few real crops (names, slabs)."""
    if source == "procedural":
        return ["procedural"], [sim.procedural_threat(kind)]
    data = GDXray(os.environ["XRAYJAX_GDXRAY"])
    series = GDXRAY_SERIES[kind]
    numbers = data.image_numbers(series)
    step = max(1, len(numbers) // (3 if small else 6))
    chosen = [data.image_path(series, k) for k in numbers[::step]]
    return [p.name for p in chosen], [sim.gdxray_threat(p, kind, rig) for p in chosen]


def pick_views(vis: np.ndarray, highest: bool) -> list[int]:
    """`VIEWS_PER_CLASS` scan indices of the highest (or lowest) visibility, at least
    `MIN_SEPARATION_DEG` apart on the stage."""
    return good_views(vis, np.asarray(STAGE_SCAN), VIEWS_PER_CLASS, highest, MIN_SEPARATION_DEG)


def per_threat(value) -> str:
    """`value(kind)` of each threat, named: "4 (handgun) and 2 (razor blade)"."""
    return " and ".join(f"{value(k)} ({k.replace('_', ' ')})" for k in sim.THREATS)


def detections_above(d, threshold):
    keep = d.scores >= threshold
    return d.boxes[keep], d.scores[keep]


def draw(image, boxes, scores, gt, title):
    fig = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    x1, y1, x2, y2 = np.round(gt).astype(int)
    cv2.rectangle(fig, (x1, y1), (x2, y2), (0, 170, 0), 2)
    for b, s in zip(boxes, scores, strict=True):
        x1, y1, x2, y2 = np.round(b).astype(int)
        cv2.rectangle(fig, (x1, y1), (x2, y2), (0, 0, 230), 2)
        cv2.putText(fig, f"{s:.2f}", (x1 + 3, y1 + 16), 0, 0.5, (0, 0, 230), 1, cv2.LINE_AA)
    cv2.putText(fig, title, (8, 22), 0, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    return fig


def bag_views(model, kind, source, rig, first_seed, n_bags, proto_textures):
    """Detections (threshold 0) on the good- and bad-pose views of `n_bags` twin bags with
    seeds from `first_seed + 1`; returns (views, bags skipped for holding a training threat).
    Each view: seed, pose, stage angle, visibility, image, ground-truth box, `Detections`."""
    scan = np.deg2rad(np.asarray(STAGE_SCAN))
    config = detect_config(kind, source)
    views, skipped, bags, seed = [], 0, 0, first_seed
    t0 = time.time()
    while bags < n_bags:
        seed += 1
        bag = sim.make_bag(jax.random.key(seed), threat=kind, textures=source)
        if source == "gdxray":
            texture = np.asarray(bag.threat.texture[0])
            if any(t.shape == texture.shape and np.array_equal(t, texture) for t in proto_textures):
                skipped += 1
                continue
        bags += 1
        vis = np.array([float(sim.visibility(bag, rig, g)) for g in scan])
        chosen = [("good", i) for i in pick_views(vis, highest=True)]
        chosen += [("bad", i) for i in pick_views(vis, highest=False)]
        for j, (pose, i) in enumerate(chosen):
            gamma = float(scan[i])
            key = jax.random.fold_in(jax.random.key(seed), j)
            image = np.asarray(sim.render(bag, rig, gamma, key, quantize=True))
            gt = np.asarray(sim.threat_box(bag, rig, gamma), float)
            views.append(
                {
                    "seed": seed,
                    "pose": pose,
                    "gamma_deg": float(STAGE_SCAN[i]),
                    "visibility": float(vis[i]),
                    "image": image,
                    "gt": gt,
                    "detections": detect(model, image, config),
                }
            )
        log(f"{kind}: bag {seed}: {time.time() - t0:.0f} s")
    return views, skipped


def choose_threshold(dev_views, calibration_detections) -> tuple[float, float]:
    """The score threshold (on a 0.05 grid) of highest F1 (mean over THETAS) on the
    development views and the threat-free calibration views (where every detection is a
    false alarm); of equal F1 the highest."""
    dets = [(v["detections"].boxes, v["detections"].scores) for v in dev_views]
    dets += [(d.boxes, d.scores) for d in calibration_detections]
    gts = [v["gt"][None] for v in dev_views] + [np.zeros((0, 4))] * len(calibration_detections)
    top = max([float(s.max()) for _, s in dets if s.size] + [0.0])
    candidates = np.arange(0.0, top + 0.05, 0.05)
    best, best_f1 = 0.0, -1.0
    for t in candidates:
        kept = [(b[s >= t], s[s >= t]) for b, s in dets]
        f1 = float(np.mean(evaluate(kept, gts, THETAS).f1))
        if f1 >= best_f1 - 1e-12:  # ties: the higher threshold (fewer false alarms)
            best, best_f1 = float(t), f1
    return best, best_f1


def run_kind(kind, source, rig, negatives, calibration, args, report, figures):
    t_kind = time.time()
    names, slabs = prototypes(kind, source, rig, args.small)
    crops = []
    key = jax.random.key(10 + SEEDS[kind])
    for slab in slabs:
        scene = threat_alone(slab, kind)
        for gamma, tilt in RECIPE[kind].train_poses:
            key, sub = jax.random.split(key)
            image, box, _ = render_alone(scene, rig, gamma, tilt, sub)
            crops.append(crop_around(image, box))
    if source == "procedural":
        crops += clutter_crops(kind, rig, clutter_seeds(kind, args.small))
    train_cfg = RECIPE[kind].train
    t0 = time.time()
    model = train_aism(crops, train_cfg, negatives=negatives)
    train_s = time.time() - t0
    log(f"{kind}: {len(crops)} training crops, trained in {train_s:.0f} s")
    proto_textures = [np.asarray(s.texture[0]) for s in slabs]

    # Score threshold, chosen on development bags and threat-free calibration views.
    n_dev = 1 if args.small else N_DEV_BAGS
    dev, dev_skipped = bag_views(model, kind, source, rig, DEV_SEEDS[kind], n_dev, proto_textures)
    calib = [detect(model, image, detect_config(kind, source)) for image in calibration]
    threshold, dev_f1 = choose_threshold(dev, calib)
    log(f"{kind}: threshold {threshold:.2f} (development F1 {dev_f1:.2f})")

    # Reference poses: the most face-on training threat alone at the recipe's
    # `reference_gammas` (those where it shows SIFT keypoints).
    ref_scene = max(
        (threat_alone(slab, kind) for slab in slabs),
        key=lambda sc: float(np.sum(sim.line_integrals(sc, rig, 0.0, only_threat=True) > 0.05)),
    )
    recipe = RECIPE[kind]
    refs = twin_reference_poses(
        ref_scene, rig, model, recipe.reference_gammas, recipe.pose_max_distance
    )

    # Set distance of the strongest detection on each threat-free calibration view: what
    # "no pose" has to tell apart.
    free_distances = [
        refs.estimate(c.features_of(0))[0].distance for c in calib if c.boxes.shape[0]
    ]

    # Test bags.
    n_bags = args.bags or (2 if args.small else 8)
    t0 = time.time()
    test, skipped = bag_views(model, kind, source, rig, SEEDS[kind], n_bags, proto_textures)
    test_s = time.time() - t0
    per_class = {"good": ([], []), "bad": ([], [])}
    rows, pose_rows = [], []
    shown: dict = {"good": [], "bad": []}
    for n, v in enumerate(test):
        d = v["detections"]
        boxes, scores = detections_above(d, threshold)
        per_class[v["pose"]][0].append((boxes, scores))
        per_class[v["pose"]][1].append(v["gt"][None])
        row = {k: v[k] for k in ("seed", "pose", "gamma_deg", "visibility")}
        row.update(
            gt=v["gt"].round(1).tolist(),
            boxes=boxes.round(1).tolist(),
            scores=scores.round(3).tolist(),
        )
        # Pose of the strongest detection overlapping the threat (a_o > 0.3); the kept
        # detections are the strongest ones, so their indices are those of `d`.
        if boxes.shape[0]:
            ious = np.asarray(iou_matrix(boxes, v["gt"][None]))[:, 0]
            hit = np.nonzero(ious > 0.3)[0]
            if hit.size:
                est, state = refs.estimate(d.features_of(int(hit[0])))
                true_class = pose_state(0.0, v["visibility"]).rstrip("12")
                pose_rows.append(
                    {"pose": v["pose"], "true": true_class, "estimated": state.rstrip("12")}
                )
                row["pose_estimate"] = {
                    "index": est.index,
                    "state": state,
                    "distance": est.distance,
                    "nearest": int(np.argmin(est.distances)) + 1,
                }
        rows.append(row)
        hit_05 = (
            bool(boxes.shape[0]) and float(np.asarray(iou_matrix(boxes, v["gt"][None])).max()) > 0.5
        )
        shown[v["pose"]].append((not hit_05, n, boxes, scores))
    # Figure: per pose class the first test view with a true detection (a_o > 0.5), else
    # the first view.
    for pose in ("good", "bad"):
        _, n, boxes, scores = min(shown[pose], key=lambda item: item[:2])
        v = test[n]
        title = (
            f"{kind.replace('_', ' ')}, {pose} pose (bag {v['seed']}, "
            f"visibility {v['visibility']:.2f})"
        )
        figures.append(draw(v["image"], boxes, scores, v["gt"], title))
    tables = {
        f"{kind.replace('_', ' ')}, {pose} pose": evaluate(dets, gts, THETAS)
        for pose, (dets, gts) in per_class.items()
    }
    vis_of = {p: [v["visibility"] for v in test if v["pose"] == p] for p in per_class}
    report[kind] = {
        "training_threats": names,
        "train_poses_deg": [list(p) for p in RECIPE[kind].train_poses],
        "train_config": train_cfg.to_json(),
        "n_training_crops": len(crops),
        "train_s": train_s,
        "threshold": threshold,
        "development_f1": dev_f1,
        "n_development_bags": n_dev,
        "development_seeds": sorted({v["seed"] for v in dev}),
        "references": refs.rows(),
        "pose_max_distance": RECIPE[kind].pose_max_distance,
        "pose_distance_threat_free": free_distances,
        "n_bags": n_bags,
        "test_seeds": sorted({v["seed"] for v in test}),
        "views_per_class_per_bag": VIEWS_PER_CLASS,
        "skipped_bags_with_training_threat": skipped + dev_skipped,
        "visibility_mean": {p: float(np.mean(v)) for p, v in vis_of.items()},
        "visibility_range": {p: [float(min(v)), float(max(v))] for p, v in vis_of.items()},
        "pose_estimates": pose_rows,
        "views": rows,
        "test_s": test_s,
        "runtime_s": time.time() - t_kind,
        "tables": {k: v.as_dict() for k, v in tables.items()},
    }
    return tables


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--small", action="store_true", help="fewer bags (quick run)")
    parser.add_argument(
        "--textures",
        choices=("procedural", "gdxray"),
        default="procedural",
        help="threats and clutter: procedural (default), or from the GDXray crops and "
        "scenes at $XRAYJAX_GDXRAY",
    )
    parser.add_argument("--bags", type=int, default=None, help="test bags per threat")
    args = parser.parse_args(argv)
    root = os.environ.get("XRAYJAX_GDXRAY")
    found = root is not None and pathlib.Path(root).is_dir()
    if args.textures == "gdxray" and not found:
        print("--textures gdxray needs XRAYJAX_GDXRAY set to a GDXray root", file=sys.stderr)
        return 1
    source = args.textures
    t_start = time.time()
    rig = sim.Rig()
    # Threat-free bags: three views each as negatives, three further views for the threshold;
    # then bags with three views each for the threshold alone.
    n_neg = 1 if args.small else len(NEGATIVE_SEEDS)
    n_calib = 0 if args.small else CALIBRATION_BAGS
    last = NEGATIVE_SEEDS[-1]
    bag_seeds = NEGATIVE_SEEDS[:n_neg] + tuple(range(last + 1, last + 1 + n_calib))
    negatives, calibration = [], []
    for i, seed in enumerate(bag_seeds):
        bag = sim.make_bag(jax.random.key(seed), threat=None, textures=source)
        gammas = (0.0, 30.0, 60.0, 90.0, 120.0, 150.0) if i < n_neg else (15.0, 75.0, 135.0)
        for j, gamma in enumerate(gammas):
            image = np.asarray(
                sim.render(bag, rig, np.deg2rad(gamma), jax.random.key(100 * i + j), quantize=True)
            )
            (negatives if i < n_neg and j % 2 == 0 else calibration).append(image)
    log(f"{len(negatives)} negative and {len(calibration)} calibration views")
    report: dict = {
        "package_versions": xrayjax.package_versions(),
        "recipes": {k: f"recipes/{pathlib.Path(RECIPE_PATHS[k]).name}" for k in sim.THREATS},
        "textures": source,
        "small": bool(args.small),
        "rig": {"image_shape": list(rig.image_shape), "binning": rig.binning},
        "detect_config": {k: dataclasses.asdict(detect_config(k, source)) for k in sim.THREATS},
        "n_negative_views": len(negatives),
        "n_calibration_views": len(calibration),
    }
    figures: list = []
    tables = {}
    for kind in sim.THREATS:
        tables.update(run_kind(kind, source, rig, negatives, calibration, args, report, figures))
    report["runtime_s"] = time.time() - t_start

    stem = (
        "aism_twin" + ("_gdxray" if source == "gdxray" else "") + ("_small" if args.small else "")
    )
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{stem}.csv").write_text(format_table(tables, fmt="csv", percent=False))
    (RESULTS / f"{stem}.json").write_text(json.dumps(report, indent=1))
    texture_note = (
        "threats from GDXray training crops, clutter partly from GDXray scenes"
        if source == "gdxray"
        else "procedural threats and clutter, no GDXray"
    )
    lines = [
        "# AISM single-view detection on digital-twin bags at good and bad poses "
        "(Pr / Re / F1 in %, eq. 8)",
        "",
        f"Textures: {source} ({texture_note}). "
        f"{report['handgun']['n_bags']} test bags per threat; of each bag's stage scan (10 degree "
        f"steps) the {VIEWS_PER_CLASS} views of highest threat visibility (good pose) and the "
        f"{VIEWS_PER_CLASS} of lowest (bad pose, near edge-on), at least "
        f"{MIN_SEPARATION_DEG:.0f} degrees apart, are scored; score threshold: the one of best "
        "F1 on development bags and threat-free views; "
        f"{'--small run; ' if args.small else ''}runtime {report['runtime_s']:.0f} s. Recipes: "
        + ", ".join(f"`{r}`" for r in report["recipes"].values())
        + ".",
        "",
        format_table(tables),
        "| threat | score threshold | visibility good (mean, range) | visibility bad (mean, range) "
        "| pose class of true detections (estimated = true / all) |",
        "|---|---|---|---|---|",
    ]
    for kind in sim.THREATS:
        r = report[kind]
        rows = r["pose_estimates"]
        right = sum(p["true"] == p["estimated"] for p in rows)
        vm, vr = r["visibility_mean"], r["visibility_range"]
        lines.append(
            f"| {kind.replace('_', ' ')} | {r['threshold']:.2f} | {vm['good']:.2f} "
            f"({vr['good'][0]:.2f}-{vr['good'][1]:.2f}) | {vm['bad']:.2f} "
            f"({vr['bad'][0]:.2f}-{vr['bad'][1]:.2f}) | {right}/{len(rows)} (of good-pose "
            f"views {sum(p['pose'] == 'good' for p in rows)}, of bad-pose views "
            f"{sum(p['pose'] == 'bad' for p in rows)}) |"
        )
    lines += [
        "",
        "Training: the threat alone rendered at (stage angle, tilt) "
        + ", ".join(f"({g:g}, {t:g})" for g, t in RECIPE["handgun"].train_poses)
        + " degrees"
        + (
            ", and the threat in clutter: the good-pose views of "
            + per_threat(lambda k: f"{len(clutter_seeds(k, args.small))} training bags")
            + " cut tightly to its box"
            if source == "procedural"
            else ""
        )
        + "; each with in-plane rotations every 30 degrees and mirrored; threat-free "
        "bags as negatives. Detections need "
        + per_threat(lambda k: RECIPE[k].detect.min_support)
        + " distinct supporting keypoints; boxes moved "
        + per_threat(lambda k: f"{KEYPOINT_BOX[source][k]:g}")
        + " of the way towards their supporting keypoints' extent. Pose classes: GP "
        "(visibility >= 0.9), D, DE (< 0.6) of `pose_state`; the estimate is that of the "
        "nearest reference pose (eq. 1, set distance <= "
        f"{RECIPE['handgun'].pose_max_distance}, else ND) among the twin renders of the "
        "threat alone at the stage angles of the recipes' `reference_gammas` ("
        + per_threat(lambda k: ", ".join(f"{g:g}" for g in RECIPE[k].reference_gammas))
        + " degrees), whose states are:",
        "",
    ]
    for kind in sim.THREATS:
        r = report[kind]
        states = [row["state"] for row in r["references"]]
        counts = ", ".join(f"{s} x{states.count(s)}" for s in dict.fromkeys(states))
        true_d = [v["pose_estimate"]["distance"] for v in r["views"] if "pose_estimate" in v]
        free_d = r["pose_distance_threat_free"]
        span = lambda d: f"{min(d):.2f}-{max(d):.2f}" if d else "none"  # noqa: E731
        lines.append(
            f"- {kind.replace('_', ' ')}: {counts}; set distance of the true detections "
            f"{span(true_d)}, of the strongest detection on threat-free views {span(free_d)}"
        )
    (RESULTS / f"{stem}.md").write_text("\n".join(lines) + "\n")
    if figures and not args.small:
        h = max(f.shape[0] for f in figures)
        row = [
            np.pad(f, ((0, h - f.shape[0]), (0, 0), (0, 0)), constant_values=255) for f in figures
        ]
        mosaic = np.vstack([np.hstack(row[i : i + 2]) for i in range(0, len(row) - 1, 2)])
        mosaic = cv2.resize(mosaic, None, fx=0.6, fy=0.6, interpolation=cv2.INTER_AREA)
        out = RESULTS / "gdxray" / f"{stem}.png" if source == "gdxray" else RESULTS / f"{stem}.png"
        out.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(out), mosaic, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
