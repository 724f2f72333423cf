"""Timing of AISM detection on a full-size 2688 x 2208 view.

Side by side in one run: OpenCV SIFT alone on the full image (the baseline), the whole
`detect` (which works at its fixed pixel scale) with rotation-aware and with scale-only
voting, and the voting stage of each: `cast_votes` (vmapped, jitted) against the
plain-Python reference `cast_votes_loop` (tests/detection/reference_voting.py) on the
same matches; then `detect` with the settings of the GDXray handgun protocol
(optical-density model, support floor) and of its razor-blade protocol (working image
enlarged twice). Uses GDXray B0044_0001 and models trained on B0049 (handgun) and B0051
(razor blade) crops when `XRAYJAX_GDXRAY` is set; otherwise a procedurally drawn scene of
the same size and a model of its object.

Run: `python benchmarks/detection.py [--small]`.
"""

import argparse
import dataclasses
import os
import pathlib
import statistics
import sys
import time

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from xrayjax.detection import (
    DetectConfig,
    TrainConfig,
    cast_votes,
    detect,
    join_detections,
    match_codebook,
    train_aism,
    working_image,
)

# The loop reference of the voting lives with the tests that check it against `cast_votes`.
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests" / "detection"))
from reference_voting import cast_votes_loop  # noqa: E402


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


def _detect_line(t_detect, t_sift):
    return (
        f"detect (whole), fixed scale    median {t_detect * 1e3:9.1f} ms  "
        f"ratio {t_detect / t_sift:5.2f}x SIFT"
    )


def _synthetic(rng):
    crop = np.full((300, 400), 225, np.uint8)
    pts = np.array([[40, 150], [200, 40], [370, 90], [330, 260], [120, 240]], np.int32)
    cv2.fillPoly(crop, [pts], 50)
    for _ in range(40):
        x, y = int(rng.integers(60, 340)), int(rng.integers(60, 240))
        cv2.circle(crop, (x, y), int(rng.integers(4, 16)), int(rng.integers(90, 200)), -1)
    scene = np.full((2208, 2688), 230, np.uint8)
    for _ in range(300):
        x, y = int(rng.integers(0, 2688)), int(rng.integers(0, 2208))
        cv2.rectangle(
            scene,
            (x, y),
            (x + int(rng.integers(10, 120)), y + int(rng.integers(10, 80))),
            int(rng.integers(60, 200)),
            -1,
        )
    big = cv2.resize(crop, None, fx=3.0, fy=3.0)
    scene[900 : 900 + big.shape[0], 1400 : 1400 + big.shape[1]] = big
    return [crop], scene, "procedural scene (GDXray absent)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--small", action="store_true", help="fewer training crops and repeats")
    args = parser.parse_args()
    repeats = 3 if args.small else 7
    root = os.environ.get("XRAYJAX_GDXRAY")
    rng = np.random.default_rng(0)
    if root and (pathlib.Path(root) / "Baggages" / "B0044" / "B0044_0001.png").is_file():
        from xrayjax.data import GDXray

        data = GDXray(root)
        every = 20 if args.small else 4
        crops = [data.load_image("B0049", k) for k in data.image_numbers("B0049")[::every]]
        razor_crops = [data.load_image("B0051", k) for k in data.image_numbers("B0051")[::every]]
        image = data.load_image("B0044", 1)
        source = f"GDXray B0044_0001, model from {len(crops)} B0049 crops"
    else:
        crops, image, source = _synthetic(rng)
        razor_crops = crops
    # Every model here: four in-plane rotations of each crop, mirrored.
    views = TrainConfig(rotations=(0.0, 90.0, 180.0, 270.0), flip=True)
    model = train_aism(crops, views)
    print(f"image {image.shape[1]}x{image.shape[0]}, {source}; JAX {jax.default_backend()}")

    sift = cv2.SIFT_create()
    t_sift = _median_time(lambda: sift.detectAndCompute(image, None), repeats)
    print(f"OpenCV SIFT, full image        median {t_sift * 1e3:9.1f} ms  (baseline)")
    default = DetectConfig().rotation_voting
    for rotation in (True, False):
        config = DetectConfig(rotation_voting=rotation)
        name = "rotation-aware" if rotation else "scale-only"
        name += " (default)" if rotation == default else ""
        t_detect = _time_detect(model, image, config, repeats)

        small, _ = working_image(image, config.max_side, config.upscale)
        feats = model.sift(small)
        fi, entries, w = match_codebook(model, feats.descriptors, config)
        dtype = model.occurrence_boxes.dtype
        args_v = (
            jnp.asarray(feats.positions[fi], dtype),
            jnp.asarray(feats.scales[fi], dtype),
            jnp.asarray(entries).astype(int),
            jnp.asarray(w, dtype),
            jnp.asarray(feats.orientations[fi], dtype) if rotation else None,
        )
        jax.block_until_ready(cast_votes(model, *args_v))
        t_vmap = _median_time(
            lambda a=args_v: jax.block_until_ready(cast_votes(model, *a)), repeats
        )
        np_args = [None if a is None else np.asarray(a) for a in args_v]
        t_loop = _median_time(lambda a=np_args: cast_votes_loop(model, *a), 1 if args.small else 3)

        print(f"-- {name} voting")
        print(
            f"keypoints at the working scale: {feats.n_keypoints}, matches: {fi.shape[0]}, "
            f"occurrences per word (padded): {model.occurrence_boxes.shape[1]}, "
            f"outline vertices (padded): {model.outlines.shape[1]}"
        )
        print(_detect_line(t_detect, t_sift))
        print(f"voting, vmap + jit             median {t_vmap * 1e3:9.2f} ms")
        print(
            f"voting, Python loop reference  median {t_loop * 1e3:9.1f} ms  "
            f"ratio {t_loop / t_vmap:7.1f}x vmap"
        )

    # The settings of the GDXray handgun protocol (paper_repro/aism_gdxray.py): SIFT on the
    # optical density at contrast threshold 0.08, rotation-aware voting, a support floor of
    # 4 keypoints before the merge, boxes moved towards the supporting keypoints.
    od_model = train_aism(
        crops, dataclasses.replace(views, optical_density=True, contrast_threshold=0.08)
    )
    config = DetectConfig(rotation_voting=True, min_support=4, keypoint_box_weight=0.35)
    t_detect = _time_detect(od_model, image, config, repeats)
    print(
        "-- GDXray protocol settings (optical density, contrast threshold 0.08, "
        "rotation-aware, min_support 4)"
    )
    print(_detect_line(t_detect, t_sift))

    # The aim's operating point of the same protocol: three looks of that model (the main
    # voting, scale-only voting at a floor of 8, the main voting at a floor of 3), joined
    # with the boxes of one object fused by their supporting keypoints.
    looks = (config, DetectConfig(min_support=8), dataclasses.replace(config, min_support=3))

    def aim():
        found = [detect(od_model, image, c) for c in looks]
        b, s, p = found[0].boxes, found[0].scores, found[0].distinct_support()
        for d in found[1:]:
            b, s, _, p = join_detections(
                b, s, d.boxes, d.scores, config.merge_iou, p, d.distinct_support()
            )
        return b

    aim()
    t_aim = _median_time(aim, repeats)
    print("-- GDXray aim's operating point (the three looks above, joined and fused)")
    print(_detect_line(t_aim, t_sift))

    # The razor-blade settings of the same protocol: the working image enlarged twice, a
    # model trained at twice the blades' size, scale-only voting, a floor of 9 keypoints.
    razor_model = train_aism(
        razor_crops, dataclasses.replace(views, object_size=160.0, codebook_size=2000)
    )
    t_detect = _time_detect(razor_model, image, DetectConfig(upscale=2.0, min_support=9), repeats)
    print(
        f"-- GDXray razor-blade settings (upscale 2, scale-only, min_support 9; "
        f"{len(razor_crops)} crops)"
    )
    print(_detect_line(t_detect, t_sift))


if __name__ == "__main__":
    main()
