"""`xrayjax simulate`: render a rotation sequence of a bag on the digital twin."""

import argparse

NAME = "simulate"
HELP = (
    "render a bag rotating on the digital twin into a GDXray-style series "
    "(PNG images, ground_truth.txt, projections.npz)"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--threat",
        choices=("handgun", "razor_blade", "none"),
        default="handgun",
        help="threat object in the bag (default handgun)",
    )
    parser.add_argument("--views", type=int, default=180, help="number of views (default 180)")
    parser.add_argument(
        "--step-deg", type=float, default=2.0, help="stage rotation between views (default 2)"
    )
    parser.add_argument(
        "--out",
        required=True,
        help="output folder; the series goes to OUT/<SERIES> (use ROOT/Baggages to make ROOT "
        "readable by xrayjax.data.GDXray)",
    )
    parser.add_argument("--series", default="B9001", help="series name (default B9001)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the bag and noise")
    parser.add_argument(
        "--difficulty", type=float, default=0.5, help="bag difficulty in [0, 1] (default 0.5)"
    )
    parser.add_argument(
        "--clutter", type=int, default=None, help="number of clutter items (default by difficulty)"
    )
    parser.add_argument(
        "--binning", type=int, default=4, help="detector binning (default 4: 552 x 672 images)"
    )
    parser.add_argument(
        "--textures",
        choices=("procedural", "gdxray"),
        default="procedural",
        help="textures of the threat and clutter: procedural (default) or from GDXray at "
        "XRAYJAX_GDXRAY (the threat from training crops, part of the clutter from baggage "
        "scenes)",
    )
    parser.add_argument(
        "--relief",
        action="store_true",
        help="a handgun of solid steel with its thickness profile (a height field) instead of "
        "a plate of varying fill",
    )


def run(args: argparse.Namespace) -> int:
    import pathlib
    import re

    import cv2
    import jax
    import jax.numpy as jnp
    import numpy as np

    from xrayjax.data import write_ground_truth
    from xrayjax.sim import Rig, make_bag, sequence

    if args.views < 1:
        raise ValueError(f"--views: expected a positive number of views, got {args.views}")
    if not re.fullmatch(r"[A-Z]\d{4}", args.series):
        raise ValueError(f"--series: expected a name like B9001, got {args.series!r}")
    if not np.isfinite(args.step_deg):
        raise ValueError(f"--step-deg: expected a finite angle, got {args.step_deg}")
    folder = pathlib.Path(args.out) / args.series
    folder.mkdir(parents=True, exist_ok=True)
    rig = Rig(binning=args.binning)
    key = jax.random.key(args.seed)
    bag_key, noise_key = jax.random.split(key)
    threat = None if args.threat == "none" else args.threat
    scene = make_bag(
        bag_key,
        threat=threat,
        n_clutter=args.clutter,
        difficulty=args.difficulty,
        rig=rig,
        textures=args.textures,
        relief=args.relief,
    )
    gammas = jnp.asarray(np.deg2rad(np.arange(args.views) * args.step_deg))
    print(
        f"digital twin: {args.series}, {args.views} views of {rig.image_shape[1]} x "
        f"{rig.image_shape[0]} px, threat {args.threat}, seed {args.seed}"
    )
    images, boxes, P = sequence(scene, rig, gammas, noise_key, progress=True)
    for k, image in enumerate(np.asarray(images), start=1):
        path = folder / f"{args.series}_{k:04d}.png"
        if not cv2.imwrite(str(path), image):
            raise OSError(f"could not write {path}")
    if boxes is not None:
        write_ground_truth(
            folder / "ground_truth.txt",
            {k: np.asarray(b, np.float64)[None] for k, b in enumerate(boxes, start=1)},
        )
    np.savez(
        folder / "projections.npz",
        P=np.asarray(P, np.float64),
        gammas=np.asarray(gammas, np.float64),
    )
    print(f"wrote {args.views} images, ground truth and projections to {folder}")
    return 0
