"""`xrayjax detect`: run a trained AISM detector on one image."""

import argparse

from ._args import add_detect_arguments, detect_overrides

NAME = "detect"
HELP = "detect the trained object in an image; prints {'boxes': ..., 'scores': ...} as JSON"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        f"{HELP}. A model trained with a recipe or with --negatives carries its operating "
        "point (its looks, how they are joined, each look's calibrated threshold): with no "
        "detection flags it is used as it is; a flag overrides that setting in every look."
    )
    parser.add_argument(
        "image", metavar="IMAGE", help="X-ray image (PNG, JPEG, TIFF; gray, RGB or 16-bit)"
    )
    parser.add_argument("--model", required=True, help="model file written by `xrayjax train`")
    parser.add_argument("--out", default=None, help="figure with the boxes and scores drawn (PNG)")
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


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import json
    import pathlib
    import sys

    import cv2
    import numpy as np

    from xrayjax.detection import (
        DetectConfig,
        detect,
        detect_looks,
        load,
        model_header,
        to_gray8,
    )

    path = pathlib.Path(args.image)
    if not path.is_file():
        raise FileNotFoundError(f"IMAGE {str(path)!r} does not exist")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"IMAGE {str(path)!r} could not be read as an image")
    if image.ndim == 3:
        image = cv2.cvtColor(
            image, cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB
        )
    model = load(args.model)
    given = detect_overrides(args)
    point = model.operating_point
    if point is None:
        if not given:
            print(_without_point(args.model, model_header(args.model)), file=sys.stderr)
        # Options left out keep DetectConfig's defaults.
        dets = detect(model, image, DetectConfig(**given))
        boxes, scores = dets.boxes, dets.scores
    else:
        looks = tuple(dataclasses.replace(look, **given) for look in point.looks)
        found = detect_looks(model, image, dataclasses.replace(point, looks=looks))
        boxes, scores = found.boxes, found.scores
    result = {
        "boxes": [[round(float(v), 1) for v in b] for b in boxes],
        "scores": [round(float(s), 4) for s in scores],
    }
    print(json.dumps(result))
    if args.out:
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
        if not cv2.imwrite(str(args.out), figure):
            raise ValueError(f"--out {args.out!r}: could not write the figure")
        del np
    return 0
