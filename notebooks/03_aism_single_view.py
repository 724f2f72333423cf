# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # AISM: single-view detection with an implicit shape model
#
# The first step of the paper's loop (Fig. 2) is a single-view detector, the AISM of Riffo
# & Mery (2016): SIFT keypoints of training crops of the threat are clustered into a visual
# codebook; each keypoint becomes an occurrence of its word that remembers where the
# object's centre and box lie relative to it. In a test image every keypoint matches its
# words, each occurrence casts a vote for an object centre, scale and box (Hough voting,
# `jax.vmap` over the matches), and the modes of the votes (mean-shift) are the
# detections. This notebook trains one with `xrayjax.detection`, looks at its codebook and
# occurrences, at the voting space of a scene and its modes, and scores the detections
# against ground truth with the paper's Pr / Re / F1 (eq. 8) at a_o > 0.3, 0.4, 0.5
# (eq. 7).
#
# Data: GDXray's revolver crops (B0049) when `$XRAYJAX_GDXRAY` is set: even-numbered
# crops train, odd-numbered ones are pasted into real bag scenes (X-ray compositing:
# transmissions multiply), which gives scenes with a known revolver box. Without GDXray
# (a message says so), the twin: a detector trained on renders of the twin handgun alone,
# tested on renders of twin bags. `XRAYJAX_SMALL=1` shrinks the work.
# GDXray: Mery et al. (2015), J Nondestruct Eval 34(4):42; research and education only.

# %%
import dataclasses
import os
import pathlib

import cv2
import jax
import matplotlib.pyplot as plt
import numpy as np

from xrayjax import detection as xd, evaluation as xe, pipelines, sim

jax.config.update("jax_enable_x64", True)
SMALL = os.environ.get("XRAYJAX_SMALL") == "1"
THETAS = (0.3, 0.4, 0.5)
rng = np.random.default_rng(1)

root = pathlib.Path(os.environ.get("XRAYJAX_GDXRAY", "~/GDXray")).expanduser()
REAL = (root / "Baggages" / "B0049").is_dir() and (root / "Baggages" / "B0016").is_dir()
if not REAL:
    print(
        f"GDXray Baggages not found under {root} (set XRAYJAX_GDXRAY to a GDXray root): "
        "the notebook trains and tests on digital-twin renders instead"
    )

# %% [markdown]
# ## Training data and the detector's settings
# GDXray: the settings are those of the recipe `gdxray-handgun` (`recipes/`, chosen on
# development composites): SIFT on the optical density at contrast threshold 0.08, the
# crops at four in-plane rotations and mirrored, rotation-aware voting; the small run
# uses a smaller codebook. Two bag scenes (their own pistols masked out) are the training
# negatives, which weigh down words as common in bags as on the revolver; a third
# calibrates the score threshold (at the recipe's rate of false alarms per image); the
# revolvers are pasted into the two remaining bags, whose pistols are "don't care".
# Twin: the quick twin recipe (`twin-handgun`, its `[quick]` table).


# %%
def background(image, boxes):
    """`(image, mask)` with the mask False on `boxes`: a negative without its objects."""
    mask = np.ones(image.shape, bool)
    for x1, y1, x2, y2 in np.round(boxes).astype(int):
        mask[max(y1, 0) : y2 + 1, max(x1, 0) : x2 + 1] = False
    return image, mask


if REAL:
    from xrayjax.data import GDXray

    db = GDXray(root)
    recipe = pipelines.detector_recipe("gdxray-handgun")
    every = 8 if SMALL else 2
    numbers = db.image_numbers("B0049")
    train_crops = [db.load_image("B0049", k) for k in numbers if k % 2 == 0][::every]
    test_crops = [db.load_image("B0049", k) for k in numbers if k % 2 == 1][::every]
    scenes = {
        s: (db.load_image(s, k), db.ground_truth(s)[k])
        for s, k in (("B0009", 1), ("B0011", 1), ("B0014", 1), ("B0016", 1), ("B0017", 3))
    }
    negatives = [background(*scenes[s]) for s in ("B0009", "B0011")]
    train_config = recipe.train
    if SMALL:
        train_config = dataclasses.replace(train_config, codebook_size=1000)
    model = xd.train_aism(train_crops, train_config, negatives=negatives)
    look = xd.threshold_from_negatives(
        model,
        [scenes["B0014"][0]],
        recipe.operating_point.looks[0],
        recipe.false_alarms_per_image,
        ignore=[scenes["B0014"][1]],
    )
    example_crop = train_crops[0]
    print(
        f"{len(train_crops)} training crops, {len(test_crops)} test crops; score threshold "
        f"{look.threshold:.3f} (from B0014 at {recipe.false_alarms_per_image:g} false alarm per image)"
    )
else:
    recipe = pipelines.twin_recipe("handgun", quick=True)
    model = pipelines.twin_detector("handgun", quick=True)
    look = dataclasses.replace(recipe.detect, threshold=recipe.score_threshold)
    alone = sim.make_scene([], threat=sim.procedural_threat("handgun"), threat_name="handgun")
    rig = sim.Rig()
    example_crop = xd.crop_around(
        np.asarray(sim.render(alone, rig, 0.0, quantize=True)),
        np.asarray(sim.threat_box(alone, rig, 0.0)),
    )
    print(f"twin detector (quick recipe); score threshold {look.threshold:g} (the recipe's)")

# %% [markdown]
# ## The codebook and the occurrences
# `model.codebook` holds the visual words (k-means centres of the training descriptors);
# each word has up to `O` occurrences (`occurrence_counts`), each the object's box relative
# to the training keypoint in units of its scale (`occurrence_boxes`); `entry_weights`
# down-weights words that the negatives also hold. The figure shows a training crop's
# keypoints coloured by their word, how many occurrences the words hold, and the words'
# weights.

# %%
counts = np.asarray(model.occurrence_counts)
weights = np.asarray(model.entry_weights)
print(
    f"codebook {model.codebook.shape[0]} words x {model.codebook.shape[1]}; "
    f"{counts.sum()} occurrences (at most {model.occurrence_boxes.shape[1]} per word) from "
    f"{model.n_views} training views; object size {model.object_size:.0f} px"
)
features = model.sift(example_crop)
codebook = np.asarray(model.codebook)
nearest = np.argmin(
    (features.descriptors**2).sum(1)[:, None] - 2 * features.descriptors @ codebook.T, axis=1
)
fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
axes[0].imshow(example_crop, cmap="gray")
axes[0].scatter(*features.positions.T, s=features.scales, c=nearest % 20, cmap="tab20", alpha=0.8)
axes[0].set_title(f"{len(nearest)} keypoints of a training crop, coloured by word", fontsize=9)
axes[0].axis("off")
axes[1].hist(counts, bins=np.arange(counts.max() + 2) - 0.5)
axes[1].set_xlabel("occurrences per word")
axes[2].hist(weights, bins=30)
axes[2].set_xlabel("word weight (negatives down-weight)")
fig.tight_layout()
print(f"the crop's keypoints fall into {len(np.unique(nearest))} distinct words")

# %% [markdown]
# ## Test scenes
# GDXray: each test scene is a bag with a held-out revolver crop pasted in at a random
# place and size (150 to 230 px long, where the bag is not opaque and away from its
# pistol); the revolver's box is the ground truth. Twin: bags with a handgun, each seen
# at the stage angle where the gun faces the source most (`sim.visibility`); the ground
# truth is `sim.threat_box`.


# %%
def composite(bag, crop, size, avoid):
    """`crop`'s object pasted into `bag` (transmissions multiply) with its longer side
    `size` px, at a random place where the bag is not opaque and that misses the `avoid`
    boxes: `(image, box)`, or None when no place is found."""
    mask = xd.segment_object(crop)
    ys, xs = np.nonzero(mask)
    f = size / max(np.ptp(xs) + 1, np.ptp(ys) + 1)
    c = cv2.resize(crop, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    m = cv2.resize(mask.astype(np.uint8), c.shape[::-1], interpolation=cv2.INTER_NEAREST) > 0
    t = xd.object_transmission(c, m)
    (h, w), (ch, cw) = bag.shape, t.shape
    for _ in range(200):
        y0, x0 = int(rng.integers(0, h - ch)), int(rng.integers(0, w - cw))
        touches = (
            (x0 < avoid[:, 2])
            & (avoid[:, 0] < x0 + cw)
            & (y0 < avoid[:, 3])
            & (avoid[:, 1] < y0 + ch)
        )
        clear = not touches.any()
        if clear and np.median(bag[y0 : y0 + ch, x0 : x0 + cw][m]) > 90:
            out = bag.astype(np.float64)
            out[y0 : y0 + ch, x0 : x0 + cw] *= t
            ys, xs = np.nonzero(m)
            box = np.array([x0 + xs.min(), y0 + ys.min(), x0 + xs.max() + 1.0, y0 + ys.max() + 1.0])
            return np.round(out).astype(np.uint8), box
    return None


tests = []  # (image, ground-truth boxes (1, 4), don't-care boxes (k, 4))
if REAL:
    n_scenes = 8 if SMALL else 40
    while len(tests) < n_scenes:
        bag, pistol = scenes[("B0016", "B0017")[len(tests) % 2]]
        crop = test_crops[int(rng.integers(len(test_crops)))]
        placed = composite(bag, crop, float(rng.uniform(150, 230)), pistol)
        if placed is not None:
            tests.append((placed[0], placed[1][None], pistol))
else:
    scan = np.deg2rad(np.arange(0.0, 360.0, 30.0))
    for seed in (2101, 2102, 2103) if SMALL else (2101, 2102, 2103, 2104, 2105, 2106, 2107, 2108):
        bag = sim.make_bag(jax.random.key(seed), threat="handgun", textures="procedural")
        g = scan[int(np.argmax([float(sim.visibility(bag, rig, a)) for a in scan]))]
        image = np.asarray(sim.render(bag, rig, g, jax.random.key(seed), quantize=True))
        tests.append((image, np.asarray(sim.threat_box(bag, rig, g))[None], np.zeros((0, 4))))
print(f"{len(tests)} test scenes")

# %% [markdown]
# ## The voting space of a scene and its modes
# `detect` returns, with the detections, every vote it cast (`Detections.votes`: centre
# `(x, y)`, log relative scale, box, weight) and, per detection, the votes inside its
# mean-shift kernel (`support`). Here the scene is run once with every mode kept
# (threshold 0, `min_support` 1: the candidates) and once with the look's settings. Left:
# the vote weight over the image plane (a smoothed histogram of the voted centres), the
# candidates (yellow) and the detections the look keeps (red), the ground truth green.
# Right: the votes against their log relative scale, those of each mode in colour: a
# strong but small cluster (few distinct keypoints) is not kept.

# %%
image, truth, ignore = tests[0]
candidates = xd.detect(model, image, dataclasses.replace(look, threshold=0.0, min_support=1))
kept = xd.detect(model, image, look)
points, vote_weights = np.asarray(candidates.votes.points), np.asarray(candidates.votes.weights)
print(
    f"{len(candidates.features.positions)} keypoints, {len(points)} votes, "
    f"{len(candidates.boxes)} candidate modes (scores {np.round(candidates.scores, 2).tolist()}); "
    f"the look keeps {len(kept.boxes)}"
)
H, W = image.shape
heat, _, _ = np.histogram2d(
    points[:, 1], points[:, 0], bins=(H // 4, W // 4), range=((0, H), (0, W)), weights=vote_weights
)
heat = cv2.GaussianBlur(heat, (0, 0), 3.0)


def draw_box(ax, box, colour):
    x1, y1, x2, y2 = box
    ax.add_patch(plt.Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, ec=colour, lw=1.2))


fig, axes = plt.subplots(1, 2, figsize=(12, 4))
axes[0].imshow(image, cmap="gray")
axes[0].imshow(heat, cmap="magma", alpha=0.5, extent=(0, W, H, 0))
for box in candidates.boxes:
    draw_box(axes[0], box, "y")
    axes[0].plot((box[0] + box[2]) / 2, (box[1] + box[3]) / 2, "yx")
for box in kept.boxes:
    draw_box(axes[0], box, "r")
draw_box(axes[0], truth[0], "lime")
axes[0].set_title("vote density; yellow: candidate modes, red: kept", fontsize=9)
axes[0].axis("off")
axes[1].scatter(points[:, 0], points[:, 2], s=2, c="gray", alpha=0.3, label="all votes")
for k, support in enumerate(candidates.support):
    axes[1].scatter(
        *points[support][:, [0, 2]].T, s=4, c="y", label="candidates" if k == 0 else None
    )
kept_points = np.asarray(kept.votes.points)
for k, support in enumerate(kept.support):
    axes[1].scatter(
        *kept_points[support][:, [0, 2]].T, s=6, c="r", label="kept" if k == 0 else None
    )
axes[1].set_xlabel("voted centre x (px)")
axes[1].set_ylabel("log relative scale")
axes[1].legend(fontsize=7)
fig.tight_layout()

# %% [markdown]
# ## Detections against the ground truth
# Every test scene at the calibrated threshold; detections on a don't-care box (the
# bag's own pistol, IoU > 0.1) are dropped. `evaluate` matches detections to the ground
# truth one to one (PASCAL rule, a_o > theta) and pools TP, FP and N_p over the scenes.

# %%
detections, truths, overlaps = [], [], []
for image, truth, ignore in tests:
    d = xd.detect(model, image, look)
    keep = np.ones(len(d.boxes), bool)
    if len(d.boxes) and len(ignore):
        keep = np.asarray(xe.iou_matrix(d.boxes, ignore)).max(axis=1) <= 0.1
    detections.append((d.boxes[keep], d.scores[keep]))
    truths.append(truth)
    best = np.asarray(xe.iou_matrix(d.boxes[keep], truth)).max() if keep.any() else 0.0
    overlaps.append(float(best))
table = xe.evaluate(detections, truths, THETAS)
print(xe.format_table({"revolver in bags" if REAL else "twin handgun in bags": table}))

n_shown = min(4, len(tests))
fig, axes = plt.subplots(1, n_shown, figsize=(3.5 * n_shown, 3.2))
for ax, (image, truth, _), (boxes, _), a_o in zip(axes, tests, detections, overlaps, strict=False):
    ax.imshow(image, cmap="gray")
    for box in truth:
        draw_box(ax, box, "lime")
    for box in boxes:
        draw_box(ax, box, "r")
    ax.set_title(f"best a_o {a_o:.2f}", fontsize=9)
    ax.axis("off")
fig.tight_layout()

# %% [markdown]
# ## Pr / Re / F1 at the three overlap thresholds
# The main figure: the paper's eq. 8 at a_o > 0.3, 0.4 and 0.5 (the paper's Tables 3 and 4
# report its own AISM, single view, at these thresholds: F1 0.24 / 0.20 / 0.06 for
# handguns in its bags). The check: F1 at a_o > 0.3 above a floor measured in small mode
# (GDXray revolvers: 0.933 with 8 composites; twin bags: see the printed table), with a
# margin.

# %%
fig, ax = plt.subplots(figsize=(5, 3))
x = np.arange(len(THETAS))
for i, (name, values) in enumerate(
    (("Pr", table.precision), ("Re", table.recall), ("F1", table.f1))
):
    ax.bar(x + (i - 1) * 0.27, values, 0.27, label=name)
ax.set_xticks(x, [f"a_o > {t:g}" for t in THETAS])
ax.set_ylim(0, 1.05)
ax.legend(fontsize=8)
ax.set_title(
    "AISM, single view: " + ("GDXray revolvers in bags" if REAL else "twin bags"), fontsize=9
)
f1 = {t: float(table[t].f1) for t in THETAS}
print("F1:", {t: round(v, 3) for t, v in f1.items()})

# %%
FLOOR = 0.6 if REAL else 0.3
assert f1[0.3] >= f1[0.4] >= f1[0.5]  # a stricter overlap can only lose true positives
assert f1[0.3] > FLOOR, f1
print(f"F1 at a_o > 0.3 is {f1[0.3]:.3f}, above the floor {FLOOR}")
