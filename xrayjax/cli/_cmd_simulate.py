"""`xrayjax simulate`: render a rotation sequence of a bag on the digital twin."""

import argparse

from ._args import SEED, finite_float, float_at_least, int_at_least
from ._checks import UsageError, enough_space, output_folder

NAME = "simulate"
HELP = (
    "render a bag rotating on the digital twin into a GDXray-style series "
    "(PNG images, ground_truth.txt, projections.npz)"
)

MAX_CLUTTER = 200
"""The most clutter items of a bag (`--clutter`); a bag's default is 10 to 26."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        f"{HELP}. Each view is written as soon as it is rendered; the series folder is "
        "marked incomplete (xrayjax_incomplete.txt, which the GDXray reader refuses) until "
        "its last file is written. A folder that already holds files is never written "
        "into, unless it is a series xrayjax wrote and --overwrite is given."
    )
    parser.add_argument(
        "--threat",
        choices=("handgun", "razor_blade", "none"),
        default="handgun",
        help="threat object in the bag (default handgun)",
    )
    parser.add_argument(
        "--views", type=int_at_least(1), default=180, help="number of views (default 180)"
    )
    parser.add_argument(
        "--step-deg",
        type=finite_float,
        default=2.0,
        help="stage rotation between views, degrees (default 2)",
    )
    parser.add_argument(
        "--out",
        required=True,
        help="output folder; the series goes to OUT/<SERIES> (use ROOT/Baggages to make ROOT "
        "readable by xrayjax.data.GDXray)",
    )
    parser.add_argument("--series", default="B9001", help="series name (default B9001)")
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace OUT/<SERIES> when it holds a series written by xrayjax (never any "
        "other folder, such as a GDXray series)",
    )
    parser.add_argument("--seed", type=SEED, default=0, help="random seed of the bag and noise")
    parser.add_argument(
        "--difficulty",
        type=float_at_least(0.0, maximum=1.0),
        default=0.5,
        help="bag difficulty in [0, 1] (default 0.5)",
    )
    parser.add_argument(
        "--clutter",
        type=int_at_least(0, MAX_CLUTTER),
        default=None,
        help=f"number of clutter items in [0, {MAX_CLUTTER}] (default by difficulty)",
    )
    parser.add_argument(
        "--binning",
        type=int_at_least(1),
        default=4,
        help="detector binning (default 4: 552 x 672 images)",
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


def check_arguments(args: argparse.Namespace):
    """Every argument checked before any work: `(series folder, rig)`."""
    import os
    import pathlib
    import re

    from xrayjax.data import check_series_target
    from xrayjax.sim import Rig

    if not re.fullmatch(r"[A-Z]\d{4}", args.series):
        raise UsageError("--series", f"expected a name like B9001, got {args.series!r}")
    if args.views > 1 and args.step_deg % 360.0 == 0.0:
        raise UsageError(
            "--step-deg",
            f"expected a rotation that moves the stage (not a multiple of 360), got "
            f"{args.step_deg:g}",
        )
    try:
        rig = Rig(binning=args.binning)
    except ValueError as error:
        raise UsageError("--binning", str(error).removeprefix("binning: ")) from None
    if args.textures == "gdxray":
        root = os.environ.get("XRAYJAX_GDXRAY")
        if not root or not pathlib.Path(root).is_dir():
            raise UsageError(
                "--textures", "'gdxray' needs XRAYJAX_GDXRAY set to a GDXray root folder"
            )
    out = output_folder(args.out, "--out")
    folder = out / args.series
    try:
        check_series_target(folder, args.overwrite)
    except ValueError as error:
        raise UsageError("--out", str(error)) from None
    from xrayjax.data import series_size_bytes

    rows, cols = rig.image_shape
    enough_space(
        folder,
        series_size_bytes(rows, cols, args.views),
        "--views",
        f"{args.views} views of {cols} x {rows} px",
    )
    return folder, rig


def run(args: argparse.Namespace) -> int:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from tqdm import tqdm

    from xrayjax import __version__
    from xrayjax.data import SeriesWriter
    from xrayjax.sim import make_bag, render, threat_box

    folder, rig = check_arguments(args)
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
    dtype = rig.source_object_mm.dtype
    gammas = np.deg2rad(np.arange(args.views) * args.step_deg)
    print(
        f"digital twin: {args.series}, {args.views} views of {rig.image_shape[1]} x "
        f"{rig.image_shape[0]} px, threat {args.threat}, seed {args.seed}"
    )
    # The views of `xrayjax.sim.sequence` (one noise key per view, split from the same key),
    # each written as soon as it is rendered.
    keys = jax.random.split(noise_key, args.views)
    writer = SeriesWriter(folder, args.series, overwrite=args.overwrite)
    boxes, P = {}, []
    for i in tqdm(range(args.views), desc="rendering", unit="view"):
        gamma = jnp.asarray(gammas[i], dtype)
        writer.add_image(i + 1, np.asarray(render(scene, rig, gamma, keys[i], quantize=True)))
        if threat is not None:
            boxes[i + 1] = np.asarray(threat_box(scene, rig, gamma), np.float64)[None]
        P.append(np.asarray(rig.projection(gamma), np.float64))
    settings = {
        k: getattr(args, k)
        for k in ("threat", "views", "step_deg", "seed", "difficulty", "clutter", "binning")
    }
    settings.update(textures=args.textures, relief=args.relief)
    writer.finish(
        ground_truth=boxes if threat is not None else None,
        arrays={"P": np.stack(P), "gammas": np.asarray(gammas, np.float64)},
        record={"written_by": f"xrayjax {__version__} simulate", "settings": settings},
    )
    print(f"wrote {args.views} images, ground truth and projections to {folder}")
    return 0
