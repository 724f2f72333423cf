"""`xrayjax train`: train an AISM detector from crops (and GDXray ground-truth boxes), and
calibrate its operating point on negative images."""

import argparse

from ._args import (
    add_detect_arguments,
    detect_overrides,
    finite_float,
    flag_error,
    float_at_least,
    int_at_least,
)
from ._checks import UsageError, image_argument, input_file, input_folder, output_file

NAME = "train"
HELP = "train an AISM detector from folders of training crops (and GDXray series' ground truth)"

MAX_OBJECT_SIZE = 4096.0
"""The largest `--object-size` (pixels): a crop enlarged beyond it would hold hundreds of
millions of pixels."""

# The command's own training defaults where no recipe is given (TrainConfig's elsewhere).
_DEFAULTS = {"rotations": (0.0, 90.0, 180.0, 270.0), "flip": True, "codebook_size": 2000}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        f"{HELP}. With --recipe NAME|PATH the recipe's training settings are used, and with "
        "--negatives its looks are calibrated there (each look's threshold at the recipe's "
        "false alarms per image) and stored with the model, so that `xrayjax detect IMAGE "
        "--model OUT` reproduces the recipe's detections. Flags override the recipe."
    )
    parser.add_argument(
        "crops", nargs="+", metavar="CROPS_DIR", help="folders of crops, one object each"
    )
    parser.add_argument(
        "--recipe",
        default=None,
        metavar="NAME|PATH",
        help="a detector recipe (e.g. gdxray-handgun, a file of recipes/): its training "
        "settings, looks and calibration",
    )
    parser.add_argument(
        "--object",
        default=None,
        help="name of the target (e.g. handgun, razor_blade); default the recipe's kind",
    )
    parser.add_argument(
        "--scenes",
        nargs="*",
        default=[],
        metavar="SERIES_DIR",
        help="GDXray series folders with ground_truth.txt: their boxes are cut out as further crops, "
        "and the rest of those images serves as negative (background) examples",
    )
    parser.add_argument(
        "--scene-crops",
        nargs="*",
        default=[],
        metavar="SERIES_DIR",
        help="GDXray series folders whose ground-truth boxes are cut out as further crops only "
        "(their backgrounds are not negatives); crops are taken in the order CROPS_DIR, "
        "--scene-crops, --scenes",
    )
    parser.add_argument(
        "--scene-background",
        nargs="*",
        default=[],
        metavar="SERIES_DIR",
        help="GDXray series folders whose images, without their ground-truth boxes, are "
        "negative (background) examples only",
    )
    parser.add_argument(
        "--negatives",
        nargs="*",
        default=[],
        metavar="NEG_DIR_OR_IMAGE",
        help="images (or folders of images) without any other target, on which each look's "
        "score threshold is calibrated (an image in a folder with ground_truth.txt has its "
        "boxes ignored with --ignore-ground-truth)",
    )
    parser.add_argument(
        "--false-alarms-per-image",
        type=float_at_least(0.0),
        default=None,
        metavar="RATE",
        help="mean false alarms per negative image each look's threshold is calibrated at "
        "(default the recipe's; needed with --negatives and no recipe)",
    )
    parser.add_argument(
        "--ignore-ground-truth",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the negatives' ground-truth boxes are the target (not false alarms); default "
        "the recipe's, else no",
    )
    parser.add_argument(
        "--out",
        required=True,
        help="output model file (.npz), written once the model is trained (atomically); an "
        "existing file there is replaced only when it is an xrayjax model, never an input",
    )
    train = parser.add_argument_group(
        "training settings", "TrainConfig fields; each given flag overrides the recipe's"
    )
    train.add_argument(
        "--rotations",
        type=finite_float,
        nargs="*",
        default=None,
        help="in-plane rotations of every crop (degrees; default 0 90 180 270)",
    )
    train.add_argument(
        "--flip",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="also train on mirror images (default yes)",
    )
    train.add_argument(
        "--sift", action="store_true", default=None, help="plain SIFT instead of RootSIFT"
    )
    train.add_argument(
        "--optical-density",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="SIFT on the optical density -ln(I) instead of the gray levels (objects over "
        "clutter keep their edges; stored in the model, used by detect)",
    )
    train.add_argument(
        "--clutter-copies",
        type=int_at_least(0),
        default=None,
        metavar="N",
        help="also train on N copies of every view of a flat-background crop superposed on "
        "the scenes' background (transmissions multiply); default 0",
    )
    train.add_argument(
        "--object-size",
        type=float_at_least(0.0, strict=True, maximum=MAX_OBJECT_SIZE),
        default=None,
        metavar="PIXELS",
        help="each crop is resized so that its object's longer side is this many pixels "
        "(the model's pixel scale; default that of TrainConfig, 200)",
    )
    train.add_argument(
        "--contrast-threshold",
        type=float_at_least(0.0, strict=True, maximum=1.0),
        default=None,
        metavar="T",
        help="SIFT contrast threshold (higher: fewer, stronger keypoints; stored in the "
        "model, used by detect; default that of TrainConfig, OpenCV's 0.04)",
    )
    train.add_argument(
        "--codebook-size", type=int_at_least(1), default=None, help="visual words (default 2000)"
    )
    parser.add_argument(
        "--every",
        type=int_at_least(1),
        default=1,
        help="use every n-th crop of each folder (default 1)",
    )
    add_detect_arguments(
        parser,
        "sets that field of every look stored with the model (without a recipe: of its one look)",
    )


def _images_in(folder, what="CROPS_DIR"):
    from xrayjax.data import IMAGE_SUFFIXES

    path = input_folder(folder, what)
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise UsageError(what, f"{str(path)!r} holds no image ({', '.join(IMAGE_SUFFIXES)})")
    return files


def _image_number(path):
    """The `nnnn` of a GDXray file name `<series>_<nnnn>.<suffix>`, else None."""
    try:
        return int(path.stem.rsplit("_", 1)[-1])
    except ValueError:
        return None


def _ground_truth(folder, option):
    """The boxes of a series folder's ground_truth.txt, per image number."""
    from xrayjax.data import read_ground_truth

    gt_file = folder / "ground_truth.txt"
    if not gt_file.is_file():
        raise UsageError(option, f"{str(folder)!r} has no ground_truth.txt")
    try:
        return read_ground_truth(gt_file)
    except ValueError as error:
        raise UsageError(option, str(error)) from None


def _scene_images(folder, option):
    """`(path, image, boxes)` of every image of a GDXray series folder that its
    ground_truth.txt lists; a box that leaves no pixel of its image is an error."""
    from xrayjax.data import IMAGE_SUFFIXES

    folder = input_folder(folder, option)
    boxes = _ground_truth(folder, option)
    out = []
    for f in sorted(folder.iterdir()):
        k = _image_number(f)
        if f.suffix.lower() in IMAGE_SUFFIXES and k in boxes:
            image = image_argument(f, option)
            h, w = image.shape
            for box in boxes[k]:
                x1, y1, x2, y2 = box
                inside = x1 <= w - 1 and y1 <= h - 1 and x2 >= 0 and y2 >= 0
                if not inside or x2 < x1 or y2 < y1:
                    raise UsageError(
                        option,
                        f"{f}: the ground-truth box {[round(float(v), 1) for v in box]} "
                        f"(x1, y1, x2, y2) of image {k} leaves no pixel of its {w} x {h} image",
                    )
            out.append((f, image, boxes[k]))
    if not out:
        raise UsageError(
            option, f"{str(folder)!r}: ground_truth.txt lists none of the folder's images"
        )
    return out


def _cut(image, boxes):
    """The crops of `boxes` and the background mask of `image` without them."""
    import numpy as np

    crops, background = [], np.ones(image.shape, bool)
    for x1, y1, x2, y2 in np.round(boxes).astype(int):
        x1, y1 = max(x1, 0), max(y1, 0)
        crops.append(image[y1 : y2 + 1, x1 : x2 + 1])
        background[y1 : y2 + 1, x1 : x2 + 1] = False
    return crops, background


def _negatives(paths, ignore_ground_truth):
    """The calibration negatives: their files, images, and per image the boxes to ignore
    (its ground-truth boxes with `ignore_ground_truth`, from its folder's
    ground_truth.txt)."""
    import pathlib

    import numpy as np

    files, images, ignore = [], [], []
    for p in paths:
        p = pathlib.Path(p)
        if p.is_dir():
            found = _images_in(p, "--negatives")
        else:
            found = [input_file(p, "--negatives")]
        for f in found:
            files.append(f)
            images.append(image_argument(f, "--negatives"))
            boxes = np.zeros((0, 4))
            if ignore_ground_truth and (f.parent / "ground_truth.txt").is_file():
                boxes = _ground_truth(f.parent, "--negatives").get(_image_number(f), boxes)
            ignore.append(boxes)
    return files, images, ignore


def _existing_output(path):
    """An existing --out is replaced only when it is an xrayjax model."""
    from xrayjax.detection import model_header

    if not path.exists():
        return
    try:
        model_header(path)
    except (OSError, ValueError):
        raise UsageError(
            "--out",
            f"{str(path)!r} exists and is not an xrayjax model: it is not replaced; choose "
            "another file name",
        ) from None


def _crop_error(error, sources):
    """A training error about `crops[i]` as one naming the crop's file (and box)."""
    import re

    match = re.match(r"crops\[(\d+)\]: (.*)", str(error))
    if match is None or int(match.group(1)) >= len(sources):
        return error
    option, where = sources[int(match.group(1))]
    return UsageError(option, f"{where}: {match.group(2)}")


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import json

    import numpy as np
    from tqdm import tqdm

    from xrayjax.detection import (
        DetectConfig,
        OperatingPoint,
        TrainConfig,
        calibrate_looks,
        save,
        train_aism,
        with_operating_point,
    )
    from xrayjax.pipelines import detector_recipe

    # Every argument is checked, and every image read, before the training.
    try:
        recipe = detector_recipe(args.recipe) if args.recipe is not None else None
    except (FileNotFoundError, ValueError) as error:
        raise UsageError("--recipe", str(error).removeprefix("recipe: ")) from None
    target = args.object if args.object is not None else (recipe.kind if recipe else None)
    if target is None or not str(target).strip():
        raise UsageError("--object", "name the target (or give a --recipe, whose kind it is)")
    if recipe is not None and target != recipe.kind:
        raise UsageError(
            f"--object {target!r}",
            f"the recipe {recipe.name} is for {recipe.kind!r}; leave --object out or give a "
            "recipe for this target",
        )
    detect_given = detect_overrides(args)
    if args.negatives and "threshold" in detect_given:
        raise UsageError(
            "--threshold", "the thresholds are calibrated on --negatives; give one or the other"
        )
    if recipe is not None and not args.negatives:
        raise UsageError(
            "--negatives",
            f"the recipe {recipe.name} calibrates each look's threshold on negative images "
            f"({recipe.data['calibration'].get('negatives', 'images without the target')}); "
            "give them with --negatives",
        )
    rate = args.false_alarms_per_image
    if rate is None and recipe is not None:
        rate = recipe.false_alarms_per_image
    if args.negatives and rate is None:
        raise UsageError(
            "--false-alarms-per-image", "needed with --negatives when no recipe gives it"
        )
    ignore_gt = args.ignore_ground_truth
    if ignore_gt is None:
        ignore_gt = recipe.ignore_ground_truth if recipe is not None else False
    clutter = args.clutter_copies
    if clutter is None and recipe is not None:
        clutter = recipe.train.clutter_copies
    if clutter and not (args.scenes or args.scene_background):
        raise UsageError(
            "--clutter-copies",
            "the copies are drawn over the background of the --scenes images, but no "
            "--scenes were given",
        )
    # Flags left out keep the recipe's settings, else the command's defaults, else TrainConfig's.
    flags = {
        "root": None if args.sift is None else not args.sift,
        "optical_density": args.optical_density,
        "rotations": None if args.rotations is None else tuple(args.rotations) or (0.0,),
        "flip": args.flip,
        "codebook_size": args.codebook_size,
        "clutter_copies": args.clutter_copies,
        "object_size": args.object_size,
        "contrast_threshold": args.contrast_threshold,
    }
    flags = {k: v for k, v in flags.items() if v is not None}
    base = recipe.train if recipe is not None else TrainConfig(**_DEFAULTS)
    try:
        config = dataclasses.replace(base, **flags)
    except ValueError as error:
        raise flag_error(error) from None
    point = None
    if recipe is not None:
        point = recipe.operating_point
    elif args.negatives or detect_given:
        point = OperatingPoint((DetectConfig(),))
    if point is not None and detect_given:
        try:
            looks = tuple(dataclasses.replace(look, **detect_given) for look in point.looks)
        except ValueError as error:
            raise flag_error(error) from None
        point = dataclasses.replace(point, looks=looks)

    crop_files = [f for folder in args.crops for f in _images_in(folder)[:: args.every]]
    negative_files, images, ignore = (
        _negatives(args.negatives, ignore_gt) if args.negatives else ([], [], [])
    )
    scenes = []
    for option, folders, cut, background in (
        ("--scene-crops", args.scene_crops, True, False),
        ("--scenes", args.scenes, True, True),
        ("--scene-background", args.scene_background, False, True),
    ):
        for folder in folders:
            for found in _scene_images(folder, option):
                scenes.append((option, cut, background, *found))
    inputs = [*crop_files, *negative_files, *(s[3] for s in scenes)]
    if recipe is not None:
        inputs.append(recipe.data.get("path", ""))
    out = output_file(args.out, "--out", inputs=[p for p in inputs if p])
    _existing_output(out)

    crops, sources, negatives = [], [], []
    for f in crop_files:
        crops.append(image_argument(f, "CROPS_DIR"))
        sources.append(("CROPS_DIR", str(f)))
    for option, cut, background, f, image, boxes in scenes:
        pieces, mask = _cut(image, boxes)
        if cut:
            crops.extend(pieces)
            sources.extend((option, f"{f} box {i + 1}") for i in range(len(pieces)))
        if background:
            negatives.append((image, mask))

    bar = tqdm(total=len(crops), desc=f"training {target}", unit="crop")

    def progress(done, total):
        bar.update(done - bar.n)

    try:
        model = train_aism(crops, config, negatives=negatives or None, progress=progress)
    except ValueError as error:
        raise _crop_error(error, sources) from None
    finally:
        bar.close()

    if point is not None and args.negatives:
        max_overlap = recipe.max_overlap if recipe is not None else 0.1
        point = calibrate_looks(model, images, point, rate, ignore, max_overlap)
    model = with_operating_point(model, point)
    save(out, model)
    summary = {
        "object": target,
        "model": str(args.out),
        "crops": len(crops),
        "negatives": len(negatives),
        "codebook": int(model.codebook.shape[0]),
        "occurrences": int(np.asarray(model.occurrence_counts).sum()),
    }
    if point is not None:
        summary["operating_point"] = {
            "recipe": point.recipe,
            "looks": len(point.looks),
            "fuse": point.fuse,
            "thresholds": [round(t, 6) for t in point.thresholds],
            "false_alarms_per_image": point.false_alarms_per_image,
        }
    print(json.dumps(summary))
    return 0
