"""Detector recipes: how an AISM detector of one object is trained, the looks of its operating
point and their join, and how their thresholds are calibrated (`recipes/gdxray-*.toml`)."""

import dataclasses
import os
import pathlib
import types
import typing
from typing import Any

from xrayjax.detection import DetectConfig, OperatingPoint, TrainConfig

from ._recipes import load_recipe

# Top-level keys of a detector recipe: what `detector_recipe` reads, and the record of how
# the settings were chosen (kept in `DetectorRecipe.data`, not read).
_READ = ("name", "kind", "train", "looks", "join", "calibration")
_RECORD = ("chosen_by", "protocol", "split", "development", "path")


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


def _fail(name: str, key: str, expected: str, value: Any):
    raise ValueError(f"recipe {name}: {key}: expected {expected}, got {value!r}")


def _from_toml(hint: Any, value: Any) -> Any:
    """A TOML value as a field of type `hint` takes it: "none" for None, a list for a tuple,
    an integer for a float."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        if value == "none" and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _from_toml(inner[0], value) if len(inner) == 1 else value
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if typing.get_origin(hint) is tuple and isinstance(value, list):
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_from_toml(args[0], v) for v in value)
        if len(args) == len(value):
            return tuple(_from_toml(a, v) for a, v in zip(args, value, strict=True))
        return tuple(value)
    return value


def config_from_table(cls: type, table: Any, where: str = "") -> Any:
    """`cls(**table)` for a TOML table of `TrainConfig` or `DetectConfig` fields: lists for
    tuples, the string "none" for `None` (TOML has no null); an unknown field or a bad value
    is a `ValueError` naming `where` and the field."""
    prefix = f"{where} " if where else ""
    if not isinstance(table, dict):
        raise ValueError(f"{prefix}expected a table of {cls.__name__} fields, got {table!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    values = {}
    for key, value in table.items():
        if key not in fields:
            raise ValueError(
                f"{prefix}{key}: not a {cls.__name__} field (known: {', '.join(sorted(fields))})"
            )
        value = _from_toml(hints[key], value)
        values[key] = value
    try:
        return cls(**values)
    except ValueError as error:
        raise ValueError(f"{prefix}{error}") from None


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
    name = pathlib.Path(data["path"]).name
    for key in data:
        if key not in _READ + _RECORD:
            raise ValueError(
                f"recipe {name}: {key}: not a detector recipe key "
                f"(known: {', '.join(_READ + _RECORD[:-1])})"
            )
    missing = [key for key in _READ if key not in data]
    if missing:
        raise ValueError(f"recipe {name}: missing {', '.join(missing)}")
    for key in ("name", "kind"):
        if not isinstance(data[key], str) or not data[key]:
            _fail(name, key, "a non-empty string", data[key])
    stem = pathlib.Path(data["path"]).stem
    if data["name"] != stem:
        _fail(name, "name", f"{stem!r} (the file's stem, by which --recipe finds it)", data["name"])
    train = config_from_table(TrainConfig, data["train"], f"recipe {name}: [train]")
    looks = data["looks"]
    if not isinstance(looks, list) or not looks:
        _fail(name, "looks", "one or more [[looks]] tables of DetectConfig fields", looks)
    configs = []
    for i, look in enumerate(looks):
        where = f"recipe {name}: [[looks]] {i + 1}"
        if isinstance(look, dict) and "threshold" in look:
            raise ValueError(
                f"{where} threshold: calibrated on negatives ([calibration]); leave it out"
            )
        configs.append(config_from_table(DetectConfig, look, where))
    join, calibration = data["join"], data["calibration"]
    for key, table, known in (
        ("join", join, {"fuse", "merge_iou"}),
        (
            "calibration",
            calibration,
            {"false_alarms_per_image", "ignore_ground_truth", "max_overlap", "negatives"},
        ),
    ):
        if not isinstance(table, dict):
            _fail(name, f"[{key}]", "a table", table)
        unknown = set(table) - known
        if unknown:
            raise ValueError(
                f"recipe {name}: [{key}] {sorted(unknown)[0]}: not a key of [{key}] "
                f"(known: {', '.join(sorted(known))})"
            )
    if "fuse" not in join:
        raise ValueError(f"recipe {name}: [join] fuse: missing (true or false)")
    if not isinstance(join["fuse"], bool):
        _fail(name, "[join] fuse", "true or false", join["fuse"])
    try:
        point = OperatingPoint(
            looks=tuple(configs),
            fuse=join["fuse"],
            merge_iou=_from_toml(float | None, join.get("merge_iou")),
            recipe=stem,
        )
    except ValueError as error:
        raise ValueError(f"recipe {name}: [join] {error}") from None
    for key in ("false_alarms_per_image", "ignore_ground_truth"):
        if key not in calibration:
            raise ValueError(f"recipe {name}: [calibration] {key}: missing")
    rate = calibration["false_alarms_per_image"]
    if isinstance(rate, bool) or not isinstance(rate, int | float) or not 0 <= rate < float("inf"):
        _fail(name, "[calibration] false_alarms_per_image", "a finite number >= 0", rate)
    ignore = calibration["ignore_ground_truth"]
    if not isinstance(ignore, bool):
        _fail(name, "[calibration] ignore_ground_truth", "true or false", ignore)
    overlap = calibration.get("max_overlap", 0.1)
    if isinstance(overlap, bool) or not isinstance(overlap, int | float) or not 0 <= overlap <= 1:
        _fail(name, "[calibration] max_overlap", "a number in [0, 1]", overlap)
    return DetectorRecipe(
        name=data["name"],
        kind=data["kind"],
        train=train,
        operating_point=point,
        false_alarms_per_image=float(rate),
        ignore_ground_truth=ignore,
        max_overlap=float(overlap),
        data=data,
    )
