"""Argument types shared by the subcommands."""

import argparse
import math
from collections.abc import Callable


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse `type`: an integer of at least `minimum`, else a clear usage error."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}")
        return value

    return parse


def float_at_least(
    minimum: float, strict: bool = False, maximum: float | None = None
) -> Callable[[str], float]:
    """An argparse `type`: a finite number of at least `minimum` (above it, with
    `strict`) and, when given, at most `maximum`, else a clear usage error."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = None
        ok = value is not None and math.isfinite(value)
        ok = ok and (value > minimum if strict else value >= minimum)
        ok = ok and (maximum is None or value <= maximum)
        if not ok:
            if maximum is not None:
                bracket = "(" if strict else "["
                expected = f"in {bracket}{minimum:g}, {maximum:g}]"
            else:
                expected = f"{'>' if strict else '>='} {minimum:g}"
            raise argparse.ArgumentTypeError(f"expected a number {expected}, got {text!r}")
        return value

    return parse


# The detection settings the commands take as flags: DetectConfig field -> option.
DETECT_OPTIONS = {
    "threshold": "--threshold",
    "max_side": "--max-side",
    "upscale": "--upscale",
    "min_support": "--min-support",
    "keypoint_box_weight": "--keypoint-box",
    "rotation_voting": "--rotation-voting",
}


def add_detect_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    """The detection-settings flags (`DETECT_OPTIONS`), each defaulting to None (not given);
    `what` says what a given flag does (e.g. "overrides the model's looks")."""
    group = parser.add_argument_group(
        "detection settings", f"DetectConfig fields; each given flag {what}"
    )
    group.add_argument(
        "--threshold",
        type=float_at_least(0.0),
        default=None,
        metavar="T",
        help="score threshold >= 0 (DetectConfig's default 1.0)",
    )
    group.add_argument(
        "--max-side",
        type=int_at_least(1),
        default=None,
        metavar="PIXELS",
        help="working image size (longer side; default 800)",
    )
    group.add_argument(
        "--upscale",
        type=float_at_least(1.0),
        default=None,
        metavar="F",
        help="enlarge the working image by F >= 1 (small objects; train the model with "
        "--object-size times F); default 1",
    )
    group.add_argument(
        "--min-support",
        type=int_at_least(1),
        default=None,
        metavar="N",
        help="keep only detections supported by at least N distinct keypoints (default 1)",
    )
    group.add_argument(
        "--keypoint-box",
        type=float_at_least(0.0, maximum=1.0),
        default=None,
        metavar="W",
        help="move each box the fraction W in [0, 1] of the way towards the extent of its "
        "supporting keypoints (thin or slanted views); default 0",
    )
    group.add_argument(
        "--rotation-voting",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="rotation-aware voting: votes also carry the object's in-plane rotation and "
        "boxes come from the training outline turned by it (for objects at any rotation "
        "trained on upright crops only); --no-rotation-voting: scale-only voting (default)",
    )


def detect_overrides(args: argparse.Namespace) -> dict:
    """The DetectConfig fields given as flags (`add_detect_arguments`)."""
    given = {k: getattr(args, o[2:].replace("-", "_")) for k, o in DETECT_OPTIONS.items()}
    return {k: v for k, v in given.items() if v is not None}
