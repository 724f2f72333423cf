"""`xrayjax detect`: run a trained AISM detector on one image."""

import argparse

from ._args import float_at_least, int_at_least

NAME = "detect"
HELP = "detect the trained object in an image; prints {'boxes': ..., 'scores': ...} as JSON"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "image", metavar="IMAGE", help="X-ray image (PNG, JPEG, TIFF; gray, RGB or 16-bit)"
    )
    parser.add_argument("--model", required=True, help="model file written by `xrayjax train`")
    parser.add_argument("--out", default=None, help="figure with the boxes and scores drawn (PNG)")
    parser.add_argument("--threshold", type=float, default=None, help="score threshold")
    parser.add_argument(
        "--max-side", type=int, default=None, help="working image size (longer side)"
    )
    parser.add_argument(
        "--upscale",
        type=float_at_least(1.0),
        default=None,
        metavar="F",
        help="enlarge the working image by F >= 1 (small objects; train the model with "
        "--object-size times F); default 1",
    )
    parser.add_argument(
        "--min-support",
        type=int_at_least(1),
        default=None,
        metavar="N",
        help="keep only detections supported by at least N distinct keypoints (default 1)",
    )
    parser.add_argument(
        "--keypoint-box",
        type=float_at_least(0.0, maximum=1.0),
        default=None,
        metavar="W",
        help="move each box the fraction W in [0, 1] of the way towards the extent of its "
        "supporting keypoints (thin or slanted views); default 0",
    )
    parser.add_argument(
        "--rotation-voting",
        action="store_true",
        help="rotation-aware voting: votes also carry the object's in-plane rotation and "
        "boxes come from the training outline turned by it (for objects at any rotation "
        "trained on upright crops only)",
    )


def run(args: argparse.Namespace) -> int:
    import json
    import pathlib

    import cv2
    import numpy as np

    from xrayjax.detection import DetectConfig, detect, load, to_gray8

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
    # Options left out keep DetectConfig's defaults.
    given = {
        "threshold": args.threshold,
        "max_side": args.max_side,
        "upscale": args.upscale,
        "rotation_voting": args.rotation_voting or None,
        "min_support": args.min_support,
        "keypoint_box_weight": args.keypoint_box,
    }
    config = DetectConfig(**{k: v for k, v in given.items() if v is not None})
    dets = detect(model, image, config)
    result = {
        "boxes": [[round(float(v), 1) for v in b] for b in dets.boxes],
        "scores": [round(float(s), 4) for s in dets.scores],
    }
    print(json.dumps(result))
    if args.out:
        figure = cv2.cvtColor(to_gray8(image), cv2.COLOR_GRAY2BGR)
        thick = max(2, round(max(figure.shape) / 400))
        for b, s in zip(dets.boxes, dets.scores, strict=True):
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
