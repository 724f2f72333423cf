"""Argument types shared by the subcommands."""

import argparse
import math
from collections.abc import Callable


def int_at_least(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse `type`: an integer of at least `minimum` (and, when given, at most
    `maximum`), else a clear usage error."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum or (maximum is not None and value > maximum):
            expected = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
            raise argparse.ArgumentTypeError(f"expected an integer {expected}, got {text!r}")
        return value

    return parse


SEED = int_at_least(0, 2**32 - 1)
"""An argparse `type`: a random seed, an integer in [0, 2**32 - 1]."""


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


def finite_float(text: str) -> float:
    """An argparse `type`: any finite number, else a clear usage error."""
    try:
        value = float(text)
    except ValueError:
        value = None
    if value is None or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


MAX_UPSCALE = 16.0
"""The largest `--upscale`: a working image 16 times the image's size already holds 256
times its pixels."""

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
        type=float_at_least(1.0, maximum=MAX_UPSCALE),
        default=None,
        metavar="F",
        help=f"enlarge the working image by F in [1, {MAX_UPSCALE:g}] (small objects; train "
        "the model with --object-size times F); default 1",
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


def flag_error(error: ValueError) -> ValueError:
    """A DetectConfig error (`"<field>: ..."`) as a `UsageError` naming the field's flag
    (`DETECT_OPTIONS`); other errors unchanged."""
    from ._checks import UsageError

    field, _, rest = str(error).partition(": ")
    if field in DETECT_OPTIONS and rest:
        return UsageError(DETECT_OPTIONS[field], rest)
    return error


def scale_notes(model, shape: tuple[int, ...], point, config) -> list[str]:
    """Notes on a detection outside the model's working scale: a flag that moves the
    working scale of the model's looks (`--upscale`, `--max-side`) away from the one its
    thresholds were calibrated at, and objects at the model's size that would not fit in
    the working image (`shape`: the image's; `point`: the operating point with the flags
    applied, else `config`: the one look)."""
    looks = point.looks if point is not None else (config,)
    base = model.operating_point.looks if model.operating_point is not None else None
    notes = []
    if base is not None:
        for field, option in (("upscale", "--upscale"), ("max_side", "--max-side")):
            before = sorted({getattr(look, field) for look in base}, key=str)
            after = sorted({getattr(look, field) for look in looks}, key=str)
            if before != after:
                notes.append(
                    f"note: {option} {', '.join(map(str, after))} moves the model's looks "
                    f"off their working scale ({field} {', '.join(map(str, before))}, where "
                    "their thresholds were calibrated): expect other scores and false alarms"
                )
    longer, shorter = max(shape[:2]), min(shape[:2])
    for look in looks:
        shrink = 1.0 if look.max_side is None else min(1.0, look.max_side / longer)
        working = shorter * shrink * look.upscale
        if model.object_size > working:
            expected = model.object_size / (shrink * look.upscale)
            notes.append(
                f"note: the model finds objects of about {model.object_size:.0f} px on its "
                f"working scale (about {expected:.0f} px in this image at upscale "
                f"{look.upscale:g}, max side {look.max_side}), larger than the image's "
                f"shorter side ({shorter} px): an object of this image can only be found "
                "at a larger --upscale (a model trained with --object-size times it)"
            )
            break
    return notes
