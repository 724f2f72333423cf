"""`xrayjax detect`: run a trained AISM detector on one image."""

import argparse

from ._args import add_detect_arguments, detect_overrides, flag_error, scale_notes
from ._checks import UsageError, image_argument, input_file, output_file

NAME = "detect"
HELP = "detect the trained object in an image; prints {'boxes': ..., 'scores': ...} as JSON"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        f"{HELP}. A model trained with a recipe or with --negatives carries its operating "
        "point (its looks, how they are joined, each look's calibrated threshold): with no "
        "detection flags it is used as it is; a flag overrides that setting in every look. "
        "A model without one that was trained at a chosen --object-size needs --upscale "
        "(or --max-side) to state its working scale; one trained in its crops' own pixels "
        "is used on the image's own pixels."
    )
    parser.add_argument(
        "image", metavar="IMAGE", help="X-ray image (PNG, JPEG, TIFF; gray, RGB or 16-bit)"
    )
    parser.add_argument("--model", required=True, help="model file written by `xrayjax train`")
    parser.add_argument(
        "--out",
        default=None,
        help="figure with the boxes and scores drawn (PNG, JPEG, ...; replaced if it exists, "
        "never the IMAGE or the model)",
    )
    add_detect_arguments(
        parser, "overrides that setting in every look of the model's operating point"
    )


def _without_point(path, header) -> str:
    """Why a model file carries no operating point, and what to do."""
    version = header.get("version")
    why = (
        f"it is a model of format version {version}, before models carried one"
        if isinstance(version, int) and version < 3
        else "it was trained without --recipe or --negatives"
    )
    return (
        f"note: {path} carries no operating point ({why}): detecting with DetectConfig's "
        "defaults (score threshold 1.0) and the flags given. Retrain it with `xrayjax train "
        "--recipe NAME ... --negatives ...` to store the recipe's looks and calibrated "
        "thresholds, or give the settings as flags (--threshold, --min-support, ...)."
    )


def _working_scale(path, model, given: dict) -> tuple[dict, str | None]:
    """The flags `given` with the working scale a model without an operating point implies,
    and a note saying so (or None); a `UsageError` where it implies none and no flag gives it.

    Such a model holds no `upscale` / `max_side`, but its `TrainConfig.object_size` says at
    what size it finds objects: trained in its crops' own pixels (`object_size` None), it
    finds them at the image's own pixels (no shrinking, no enlargement); trained at another
    size than the default's, only the user knows how large the objects are in the image.
    """
    from xrayjax.detection import DetectConfig, TrainConfig

    if model.operating_point is not None or {"upscale", "max_side"} & set(given):
        return given, None
    size = model.config.object_size
    if size is None:
        note = (
            f"note: {path} was trained in its crops' own pixels (object size none) and carries "
            "no working scale: detecting on the image's own pixels (not shrunk, upscale 1); "
            "give --max-side or --upscale to use another"
        )
        return {**given, "max_side": None, "upscale": 1.0}, note
    if size != TrainConfig.object_size:
        raise UsageError(
            "--upscale",
            f"{path} was trained at object size {size:g} px (train --object-size) and carries "
            f"no working scale: give --upscale F, F = {size:g} px / the objects' size in the "
            f"working image (the image shrunk to --max-side, default "
            f"{DetectConfig.max_side}); --upscale 1 for objects of about {size:g} px there",
        )
    return given, None


def _model_argument(text):
    """The `--model` file loaded (finite arrays, a known format version), or a
    `UsageError`."""
    from xrayjax.detection import load

    path = input_file(text, "--model")
    try:
        return path, load(path)
    except ValueError as error:
        raise UsageError("--model", str(error)) from None


def check_arguments(args: argparse.Namespace):
    """Every argument checked before any work: `(image, model path, model, out path or
    None)`."""
    from xrayjax.data import WRITE_SUFFIXES

    image_path = input_file(args.image, "IMAGE")
    model_path = input_file(args.model, "--model")
    out = None
    if args.out is not None:
        out = output_file(
            args.out, "--out", inputs=(image_path, model_path), suffixes=WRITE_SUFFIXES
        )
    image = image_argument(image_path, "IMAGE")
    model_path, model = _model_argument(model_path)
    return image, model_path, model, out


def _looks(model, given):
    """The detection settings of each look, with the flags `given` (DetectConfig fields)
    applied; a setting the flags make invalid is a `UsageError` naming the flag."""
    import dataclasses

    from xrayjax.detection import DetectConfig

    point = model.operating_point
    try:
        if point is None:
            return None, DetectConfig(**given)
        looks = tuple(dataclasses.replace(look, **given) for look in point.looks)
        return dataclasses.replace(point, looks=looks), None
    except ValueError as error:
        raise flag_error(error) from None


def _figure(image, boxes, scores):
    import cv2

    from xrayjax.detection import to_gray8

    figure = cv2.cvtColor(to_gray8(image), cv2.COLOR_GRAY2BGR)
    thick = max(2, round(max(figure.shape) / 400))
    for b, s in zip(boxes, scores, strict=True):
        x1, y1, x2, y2 = (int(round(v)) for v in b)
        cv2.rectangle(figure, (x1, y1), (x2, y2), (0, 0, 255), thick)
        cv2.putText(
            figure,
            f"{s:.2f}",
            (x1 + 3, max(y1 - 5, 12)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4 * thick,
            (0, 0, 255),
            max(1, thick // 2),
        )
    return figure


def run(args: argparse.Namespace) -> int:
    import json
    import sys

    from xrayjax.data import write_image
    from xrayjax.detection import detect, detect_looks, model_header

    image, model_path, model, out = check_arguments(args)
    flags = detect_overrides(args)
    given, scale_note = _working_scale(args.model, model, flags)
    point, config = _looks(model, given)
    notes = scale_notes(model, image.shape, point, config)
    for note in ([scale_note] if scale_note else []) + notes:
        print(note, file=sys.stderr)
    if point is None:
        if not set(flags) - {"upscale", "max_side"}:
            print(_without_point(args.model, model_header(model_path)), file=sys.stderr)
        # Options left out keep DetectConfig's defaults.
        dets = detect(model, image, config)
        boxes, scores = dets.boxes, dets.scores
    else:
        found = detect_looks(model, image, point)
        boxes, scores = found.boxes, found.scores
    result = {
        "boxes": [[round(float(v), 1) for v in b] for b in boxes],
        "scores": [round(float(s), 4) for s in scores],
    }
    print(json.dumps(result))
    if out is not None:
        write_image(out, _figure(image, boxes, scores))
    return 0
