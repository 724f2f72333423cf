"""`xrayjax train`: train an AISM detector from crops (and GDXray ground-truth boxes)."""

import argparse

from ._args import float_at_least, int_at_least

NAME = "train"
HELP = "train an AISM detector from folders of training crops (and GDXray series' ground truth)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "crops", nargs="+", metavar="CROPS_DIR", help="folders of crops, one object each"
    )
    parser.add_argument(
        "--object", required=True, help="name of the target (e.g. handgun, razor_blade)"
    )
    parser.add_argument(
        "--scenes",
        nargs="*",
        default=[],
        metavar="SERIES_DIR",
        help="GDXray series folders with ground_truth.txt: their boxes are cut out as further crops, "
        "and the rest of those images serves as negative (background) examples",
    )
    parser.add_argument("--out", required=True, help="output model file (.npz)")
    parser.add_argument("--rotations", type=float, nargs="*", default=[0.0, 90.0, 180.0, 270.0])
    parser.add_argument("--flip", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument("--sift", action="store_true", help="plain SIFT instead of RootSIFT")
    parser.add_argument(
        "--optical-density",
        action="store_true",
        help="SIFT on the optical density -ln(I) instead of the gray levels (objects over "
        "clutter keep their edges; stored in the model, used by detect)",
    )
    parser.add_argument(
        "--clutter-copies",
        type=int_at_least(0),
        default=0,
        metavar="N",
        help="also train on N copies of every view of a flat-background crop superposed on "
        "the --scenes' background (transmissions multiply); default 0",
    )
    parser.add_argument(
        "--object-size",
        type=float_at_least(0.0, strict=True),
        default=None,
        metavar="PIXELS",
        help="each crop is resized so that its object's longer side is this many pixels "
        "(the model's pixel scale; default that of TrainConfig, 200)",
    )
    parser.add_argument(
        "--contrast-threshold",
        type=float_at_least(0.0, strict=True),
        default=None,
        metavar="T",
        help="SIFT contrast threshold (higher: fewer, stronger keypoints; stored in the "
        "model, used by detect; default that of TrainConfig, OpenCV's 0.04)",
    )
    parser.add_argument("--codebook-size", type=int, default=2000)
    parser.add_argument("--every", type=int, default=1, help="use every n-th crop of each folder")


def _images_in(folder):
    import pathlib

    from xrayjax.data import IMAGE_SUFFIXES

    path = pathlib.Path(folder)
    if not path.is_dir():
        raise FileNotFoundError(f"CROPS_DIR {str(path)!r} is not a folder")
    files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise FileNotFoundError(
            f"CROPS_DIR {str(path)!r} holds no image ({', '.join(IMAGE_SUFFIXES)})"
        )
    return files


def run(args: argparse.Namespace) -> int:
    import json
    import pathlib

    import numpy as np
    from tqdm import tqdm

    from xrayjax.data import IMAGE_SUFFIXES, read_ground_truth, read_image
    from xrayjax.detection import TrainConfig, save, train_aism

    crops, negatives = [], []
    for folder in args.crops:
        files = _images_in(folder)[:: max(1, args.every)]
        crops.extend(read_image(f) for f in files)
    for folder in args.scenes:
        folder = pathlib.Path(folder)
        gt_file = folder / "ground_truth.txt"
        if not gt_file.is_file():
            raise FileNotFoundError(f"--scenes {str(folder)!r} has no ground_truth.txt")
        boxes = read_ground_truth(gt_file)
        for f in sorted(folder.iterdir()):
            if f.suffix.lower() not in IMAGE_SUFFIXES:
                continue
            try:
                k = int(f.stem.rsplit("_", 1)[-1])
            except ValueError:
                continue
            if k not in boxes:
                continue
            image = read_image(f)
            background = np.ones(image.shape, bool)
            for x1, y1, x2, y2 in np.round(boxes[k]).astype(int):
                x1, y1 = max(x1, 0), max(y1, 0)
                crops.append(image[y1 : y2 + 1, x1 : x2 + 1])
                background[y1 : y2 + 1, x1 : x2 + 1] = False
            negatives.append((image, background))
    if not crops:
        raise ValueError("no training crop found")
    if args.clutter_copies > 0 and not negatives:
        raise ValueError(
            "--clutter-copies: the copies are drawn over the background of the --scenes "
            "images, but no --scenes were given"
        )
    # Options without a command-line default keep TrainConfig's.
    given = {"object_size": args.object_size, "contrast_threshold": args.contrast_threshold}
    config = TrainConfig(
        root=not args.sift,
        optical_density=args.optical_density,
        rotations=tuple(args.rotations) or (0.0,),
        flip=args.flip,
        codebook_size=args.codebook_size,
        clutter_copies=args.clutter_copies,
        **{k: v for k, v in given.items() if v is not None},
    )
    bar = tqdm(total=len(crops), desc=f"training {args.object}", unit="crop")

    def progress(done, total):
        bar.update(done - bar.n)

    model = train_aism(crops, config, negatives=negatives or None, progress=progress)
    bar.close()
    save(args.out, model)
    print(
        json.dumps(
            {
                "object": args.object,
                "model": str(args.out),
                "crops": len(crops),
                "negatives": len(negatives),
                "codebook": int(model.codebook.shape[0]),
                "occurrences": int(np.asarray(model.occurrence_counts).sum()),
            }
        )
    )
    return 0
