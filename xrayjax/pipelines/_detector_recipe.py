"""Detector recipes: how an AISM detector of one object is trained, the looks of its operating
point and their join, and how their thresholds are calibrated (`recipes/gdxray-*.toml`)."""

import dataclasses
import os
import pathlib
from typing import Any

from xrayjax.detection import DetectConfig, OperatingPoint, TrainConfig

from ._recipes import _Reader, load_recipe

# Top-level keys of a detector recipe: what `detector_recipe` reads, and the record of how
# the settings were chosen (kept in `DetectorRecipe.data`, not read).
_READ = ("name", "kind", "train", "looks", "join", "calibration")
_RECORD = ("chosen_by", "protocol", "split", "development")


@dataclasses.dataclass(frozen=True)
class DetectorRecipe:
    """A detector recipe (`detector_recipe`).

    - `name`: the recipe's name (its file stem); `kind`: the target object.
    - `train`: the training settings (`TrainConfig`).
    - `operating_point`: the looks (`DetectConfig`s, thresholds not yet calibrated) and their
      join (`OperatingPoint`, its `recipe` the name).
    - `false_alarms_per_image`: the rate each look's threshold is calibrated at on negatives
      (`calibrate_looks`); `ignore_ground_truth`: whether the negatives' ground-truth boxes
      are the target (ignored) or count as background; `max_overlap`: the IoU above which a
      detection lies on an ignored box.
    - `data`: the whole file (also its `split`, `development` and any script's `protocol`).
    """

    name: str
    kind: str
    train: TrainConfig
    operating_point: OperatingPoint
    false_alarms_per_image: float
    ignore_ground_truth: bool
    max_overlap: float
    data: dict[str, Any]


def detector_recipe(recipe: str | os.PathLike) -> DetectorRecipe:
    """The detector recipe of a name (e.g. "gdxray-handgun", a file stem in
    `recipe_dirs()`) or a path (`load_recipe`).

    The file's tables: `[train]` (`TrainConfig` fields), `[[looks]]` (one table of
    `DetectConfig` fields per look, in the order joined; no `threshold`: it is calibrated),
    `[join]` (`fuse`, optional `merge_iou`), `[calibration]` (`false_alarms_per_image`,
    `ignore_ground_truth`, optional `max_overlap` 0.1, and `negatives`, which images); also
    `name`, `kind`, and the record `chosen_by`, `split`, `development`, `protocol`.

    **Returns:** a `DetectorRecipe`. A missing or bad value, or an unknown key, is a
    `ValueError` naming the file and the key.
    """
    data = load_recipe(recipe)
    read = _Reader(data["path"])
    settings = {key: value for key, value in data.items() if key != "path"}
    read.keys("", settings, _READ + _RECORD, "a detector recipe key")
    missing = [key for key in _READ if key not in data]
    if missing:
        raise read.error("", f"missing {', '.join(missing)}")
    for key in ("name", "kind"):
        read.text(key, data[key])
    stem = pathlib.Path(data["path"]).stem
    if data["name"] != stem:
        read.fail("name", f"{stem!r} (the file's stem, by which --recipe finds it)", data["name"])
    train = read.config("[train]", TrainConfig, data["train"])
    looks = data["looks"]
    if not isinstance(looks, list) or not looks:
        read.fail("looks", "one or more [[looks]] tables of DetectConfig fields", looks)
    configs = []
    for i, look in enumerate(looks):
        where = f"[[looks]] {i + 1}"
        if isinstance(look, dict) and "threshold" in look:
            raise read.error(
                f"{where} threshold", "calibrated on negatives ([calibration]); leave it out"
            )
        configs.append(read.config(where, DetectConfig, look))
    join = read.table("[join]", data["join"])
    calibration = read.table("[calibration]", data["calibration"])
    read.keys("[join]", join, ("fuse", "merge_iou"), "a key of [join]")
    read.keys(
        "[calibration]",
        calibration,
        ("false_alarms_per_image", "ignore_ground_truth", "max_overlap", "negatives"),
        "a key of [calibration]",
    )
    if "fuse" not in join:
        raise read.error("[join] fuse", "missing (true or false)")
    fuse = read.boolean("[join] fuse", join["fuse"])
    merge_iou = join.get("merge_iou")
    if merge_iou is not None:
        merge_iou = read.field("[join] merge_iou", float | None, merge_iou)
    try:
        point = OperatingPoint(looks=tuple(configs), fuse=fuse, merge_iou=merge_iou, recipe=stem)
    except ValueError as error:
        raise ValueError(f"{read.where('[join]')} {error}") from None
    for key in ("false_alarms_per_image", "ignore_ground_truth"):
        if key not in calibration:
            raise read.error(f"[calibration] {key}", "missing")
    rate = read.number(
        "[calibration] false_alarms_per_image",
        calibration["false_alarms_per_image"],
        0.0,
        finite=True,
    )
    ignore = read.boolean("[calibration] ignore_ground_truth", calibration["ignore_ground_truth"])
    overlap = read.number(
        "[calibration] max_overlap", calibration.get("max_overlap", 0.1), 0.0, 1.0
    )
    return DetectorRecipe(
        name=data["name"],
        kind=data["kind"],
        train=train,
        operating_point=point,
        false_alarms_per_image=rate,
        ignore_ground_truth=ignore,
        max_overlap=overlap,
        data=data,
    )
