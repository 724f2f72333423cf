"""Timing of AISM detection on a full-size 2688 x 2208 view.

Side by side in one run: OpenCV SIFT alone on the full image (the baseline), then for each
detector recipe (`--recipe`, default `gdxray-handgun` and `gdxray-razor_blade`) a model trained
with the recipe's `[train]` settings and timed with `DetectConfig`'s plain settings, with each
of the recipe's looks alone and at its operating point (`detect_looks`: the looks joined), and
the voting stage of each of its votings: `cast_votes` (vmapped, jitted) against the
plain-Python reference `cast_votes_loop` (tests/detection/reference_voting.py) on the same
matches.

Data: with `XRAYJAX_GDXRAY` set, GDXray B0044_0001 and crops of the recipe's object (B0049
handguns, B0051 razor blades); without it the GDXray part is skipped and the same timings run
on twin images: the threat alone rendered at several poses (training crops) and a full-size
view of a twin bag with a handgun.

Writes its section of benchmarks/README.md and benchmarks/results/detection.json
(`--no-write`: print only).

Run: `python benchmarks/detection.py [--small] [--recipe NAME|PATH ...]`.
"""

import argparse
import dataclasses
import os
import pathlib
import statistics
import sys
import time

import _report
import cv2
import jax
import jax.numpy as jnp
import numpy as np

from xrayjax import sim
from xrayjax.data import GDXray
from xrayjax.detection import (
    DetectConfig,
    OperatingPoint,
    cast_votes,
    crop_around,
    detect,
    detect_looks,
    match_codebook,
    to_gray8,
    train_aism,
    working_features,
)
from xrayjax.pipelines import detector_recipe

# The loop reference of the voting lives with the tests that check it against `cast_votes`.
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests" / "detection"))
from reference_voting import cast_votes_loop  # noqa: E402

RECIPES = ("gdxray-handgun", "gdxray-razor_blade")
# The GDXray series of single objects (training crops) of each recipe kind, and the test image.
CROP_SERIES = {"handgun": "B0049", "razor_blade": "B0051", "shuriken": "B0050"}
IMAGE = ("B0044", 1)


def _median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _time_detect(model, image, config, repeats):
    """Median time of the whole `detect`, after one call that compiles."""
    detect(model, image, config)
    return _median_time(lambda: detect(model, image, config), repeats)


def _changed(config: DetectConfig) -> str:
    """The fields of `config` that differ from `DetectConfig()` (threshold and voting aside)."""
    plain = DetectConfig()
    parts = []
    for field in dataclasses.fields(DetectConfig):
        value = getattr(config, field.name)
        skip = field.name in ("threshold", "rotation_voting")
        if not skip and value != getattr(plain, field.name):
            parts.append(f"{field.name} {value}")
    return ", ".join(parts) or "plain settings"


def _voting(config: DetectConfig) -> str:
    return "rotation-aware" if config.rotation_voting else "scale-only"


def _relative(path) -> str:
    path = pathlib.Path(path).resolve()
    try:
        return path.relative_to(_report.ROOT).as_posix()
    except ValueError:
        return path.name


def gdxray_data(root, kinds, small):
    """`((image, {kind: crops}, description), "")` from GDXray, or `(None, reason)`."""
    if not root:
        return None, "XRAYJAX_GDXRAY is not set"
    data = GDXray(root)
    series, number = IMAGE
    if not (pathlib.Path(root) / "Baggages" / series).is_dir():
        return None, f"XRAYJAX_GDXRAY holds no Baggages/{series}"
    every = 20 if small else 4
    crops, parts = {}, []
    for kind in kinds:
        name = CROP_SERIES.get(kind)
        if name is None:
            raise ValueError(
                f"recipe kind {kind!r}: no GDXray series of its crops (known: "
                f"{', '.join(CROP_SERIES)})"
            )
        crops[kind] = [data.load_image(name, k) for k in data.image_numbers(name)[::every]]
        parts.append(f"{len(crops[kind])} {name} crops ({kind}, every {every}th image)")
    image = data.load_image(series, number)
    h, w = image.shape[:2]
    text = f"GDXray (`XRAYJAX_GDXRAY`): image {series}_{number:04d} ({w} x {h}); " + ", ".join(
        parts
    )
    return (image, crops, text), ""


def twin_data(kinds, small):
    """`(image, {kind: crops}, description)` rendered by the twin (no GDXray)."""
    rig = sim.Rig()
    gammas = np.arange(-60.0, 61.0, 40.0 if small else 10.0)
    key = jax.random.key(7)
    crops = {}
    for kind in kinds:
        scene = sim.make_scene([], threat=sim.procedural_threat(kind), threat_name=kind)
        crops[kind] = []
        for gamma in gammas:
            key, sub = jax.random.split(key)
            g = np.deg2rad(gamma)
            image = np.asarray(sim.render(scene, rig, g, sub, quantize=True))
            crops[kind].append(crop_around(image, np.asarray(sim.threat_box(scene, rig, g))))
    full = sim.Rig(binning=1)
    bag = sim.make_bag(jax.random.key(0), threat="handgun", textures="procedural")
    image = np.asarray(sim.render(bag, full, 0.0, jax.random.key(1), quantize=True))
    h, w = image.shape[:2]
    text = (
        f"twin images (GDXray part skipped): a {w} x {h} view of the twin bag "
        f'`make_bag(key(0), threat="handgun")` at stage angle 0; training crops of each '
        f"recipe's threat alone at {len(gammas)} stage angles ({gammas[0]:.0f} to "
        f"{gammas[-1]:.0f} degrees, 552 x 672 renders)"
    )
    return image, crops, text


def voting_times(model, image, config, repeats, loop_repeats):
    """`(vmap s, loop s, matches, keypoints)` of the voting stage of `detect` with `config`
    (keypoints at the working scale)."""
    features, _ = working_features(model, to_gray8(image), config)
    feat_idx, entries, weights = match_codebook(model, features.descriptors, config)
    dtype = model.occurrence_boxes.dtype
    args = (
        jnp.asarray(features.positions[feat_idx], dtype),
        jnp.asarray(features.scales[feat_idx], dtype),
        jnp.asarray(entries).astype(int),
        jnp.asarray(weights, dtype),
        jnp.asarray(features.orientations[feat_idx], dtype) if config.rotation_voting else None,
    )
    jax.block_until_ready(cast_votes(model, *args))
    t_vmap = _median_time(lambda: jax.block_until_ready(cast_votes(model, *args)), repeats)
    np_args = [None if a is None else np.asarray(a) for a in args]
    t_loop = _median_time(lambda: cast_votes_loop(model, *np_args), loop_repeats)
    return t_vmap, t_loop, int(feat_idx.shape[0]), int(features.n_keypoints)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--small", action="store_true", help="fewer training crops and repeats")
    parser.add_argument(
        "--recipe",
        action="append",
        metavar="NAME|PATH",
        help=f"a detector recipe (repeatable; default {', '.join(RECIPES)})",
    )
    _report.add_arguments(parser)
    args = parser.parse_args(argv)
    repeats = 3 if args.small else 7
    loop_repeats = 1 if args.small else 3
    recipes = [detector_recipe(r) for r in (args.recipe or RECIPES)]
    kinds = list(dict.fromkeys(r.kind for r in recipes))

    root = os.environ.get("XRAYJAX_GDXRAY")
    found, reason = gdxray_data(root, kinds, args.small)
    if found is None:
        print(f"detection benchmark: {reason}: the GDXray part is skipped, twin images instead")
        image, crops, data_text = twin_data(kinds, args.small)
    else:
        image, crops, data_text = found
    h, w = image.shape[:2]
    report = _report.Report(
        "detection",
        "Detection (`benchmarks/detection.py`)",
        f"AISM detection on a full-size {w} x {h} view. The baseline is OpenCV SIFT alone "
        "(`cv2.SIFT_create().detectAndCompute`) on the full image; `detect` works at its fixed "
        "working scale (longer side `max_side`, then `upscale`). For each recipe a model is "
        "trained with the recipe's `[train]` settings, then timed with `DetectConfig`'s plain "
        "settings, with each of the recipe's looks alone and at its operating point "
        "(`detect_looks`: the looks joined as `[join]` says). The looks keep `DetectConfig`'s "
        "default score threshold (the recipes' thresholds are calibrated on negatives, which "
        "this timing does not need). The voting stage of each voting the recipe uses: "
        "`cast_votes` (vmap + jit) against the plain-Python reference `cast_votes_loop` on the "
        f"same matches. Medians of {repeats} runs after one that compiles (Python-loop voting: "
        f"{loop_repeats}).",
        args.small,
        argv=None if argv is None else ["benchmarks/detection.py", *argv],
    )
    report.settings["Data"] = data_text
    report.settings["Recipes"] = ", ".join(
        f"`{_relative(r.data['path'])}` ({r.kind})" for r in recipes
    )

    sift = cv2.SIFT_create()
    t_sift = _median_time(lambda: sift.detectAndCompute(image, None), repeats)
    rows = [["", "OpenCV SIFT on the full image (baseline)", f"{t_sift * 1e3:.0f} ms", "1"]]
    report.figures["sift_s"] = t_sift
    voting_rows = []
    worst = 0.0
    for recipe in recipes:
        name = recipe.name
        model = train_aism(crops[recipe.kind], recipe.train)
        figures = report.figures.setdefault(name, {"looks": []})
        figures["training_crops"] = len(crops[recipe.kind])

        def row(stage, seconds, name=name):
            nonlocal worst
            worst = max(worst, seconds / t_sift)
            rows.append([name, stage, f"{seconds * 1e3:.0f} ms", f"{seconds / t_sift:.2f}x SIFT"])

        t = _time_detect(model, image, DetectConfig(), repeats)
        row("`detect`, `DetectConfig()` (plain settings, scale-only)", t)
        figures["plain_s"] = t
        for i, look in enumerate(recipe.operating_point.looks, 1):
            t = _time_detect(model, image, look, repeats)
            row(f"`detect`, look {i} ({_voting(look)}; {_changed(look)})", t)
            figures["looks"].append({"config": _changed(look), "s": t, "vs_sift": t / t_sift})
        point: OperatingPoint = recipe.operating_point
        detect_looks(model, image, point)
        t = _median_time(
            lambda model=model, point=point: detect_looks(model, image, point), repeats
        )
        fuse = "fused" if point.fuse else "not fused"
        row(f"operating point: the {len(point.looks)} looks joined ({fuse})", t)
        figures["operating_point_s"] = t

        seen = set()
        for look in point.looks:
            key = (look.rotation_voting, look.max_side, look.upscale)
            if key in seen:
                continue
            seen.add(key)
            t_vmap, t_loop, matches, keypoints = voting_times(
                model, image, look, repeats, loop_repeats
            )
            label = f"{_voting(look)}" + (f", upscale {look.upscale}" if look.upscale != 1 else "")
            voting_rows.append(
                [
                    name,
                    label,
                    f"{keypoints} / {matches}",
                    f"{t_vmap * 1e3:.2f} ms",
                    f"{t_loop * 1e3:.1f} ms",
                    f"{t_loop / t_vmap:.0f}x",
                ]
            )
            figures.setdefault("voting", []).append(
                {
                    "voting": label,
                    "keypoints": keypoints,
                    "matches": matches,
                    "vmap_s": t_vmap,
                    "loop_s": t_loop,
                    "ratio": t_loop / t_vmap,
                }
            )
    report.table(None, ["recipe", "stage", "median", "ratio"], rows)
    report.table(
        "Voting stage (`cast_votes` against the Python loop, same matches):",
        [
            "recipe",
            "voting",
            "keypoints / matches",
            "`cast_votes` (vmap + jit)",
            "`cast_votes_loop`",
            "loop / vmap",
        ],
        voting_rows,
    )
    report.note(
        f"Target: every `detect` and operating point at most 2x SIFT on the full image: "
        f"{'met' if worst <= 2 else 'not met'} (slowest {worst:.2f}x)."
    )
    report.write(not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
