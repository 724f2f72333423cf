"""AISM single-view detection on GDXray: handguns (revolver and pistols) and razor blades.

Protocols (every score is on data the scored model did not see):

- Folds: one per bag scene B0009, B0011, B0014, B0016, B0017 (one image each, ground truth
  of that image). Of the four other scenes, one (the next in the list, cyclically) is the
  fold's calibration scene and three are its training negatives (backgrounds, objects cut
  out). The fold's handgun model is trained on the revolver training crops plus the pistol
  crops of the four other scenes, its razor-blade model on the razor training crops; both
  never see the fold's own scene. Everything drawn in a scene (its pistol, the composites
  pasted into it) is scored by its fold's models.
- Revolver: GDXray B0049 and B0079 are one revolver in many poses. Even-numbered crops
  train; odd-numbered crops of B0049 (flat background) are composited into the bag
  scenes in turn (X-ray compositing: the bag's transmission times the crop's, the crop's
  flat background being transmission 1) at random places and sizes, giving scenes with a
  known revolver box. A place must leave the object visible and must not touch the bag's
  pistol; a crop and size that find no such place are drawn again. The bag's own pistol is
  "don't care" there: detections overlapping its box are dropped before scoring.
- Pistols: each scene's pistol, scored by its fold's handgun model (leave one scene out).
- Razor blades: B0051 and B0081 crops, even-numbered train, odd-numbered composited into
  the bags like the revolver (the bag's pistol counts as background: firing there is a
  false alarm).
- B0044_0001 (the revolver in a bad pose, 2688 x 2208, no ground truth here) and B0042
  (a pistol, no ground truth) are only shown, with the first fold's handgun model, in the
  git-ignored results/gdxray/.

The settings of each object are its recipe's (`--recipe`; default `recipes/gdxray-handgun.toml`
and `recipes/gdxray-razor_blade.toml`, read with `xrayjax.pipelines.detector_recipe`): the
training settings, the looks of the operating point and their join, the calibration rate, and
its `[protocol]` table (the main tables' rate, the other voting compared). The recipes also
say on which split each setting was chosen and what it reached there.

Reported per object, each fold model's score thresholds calibrated on the fold's calibration
scene (`threshold_from_negatives`; its pistol ignored for the handgun models; with one image
the threshold lies just above its strongest false alarms):

- the main tables: the first look of the recipe alone, at the recipe's
  `single_look_false_alarms_per_image`;
- the other voting (`[protocol.other_voting]`), calibrated the same way: for the razor
  blade with the same model, for the handguns with models whose pistol crops also have the
  recipe's rotated copies (`scene_crop_angles`);
- the aim's operating point (at most one false alarm per image): the recipe's looks of the
  main model joined (`join_looks`), each calibrated at the recipe's
  `false_alarms_per_image`;
- a sweep of one fixed score threshold for every object, for contrast.

Writes `paper_repro/results/aism_gdxray.md`, `.csv` and `.json` (numbers only; figures of
GDXray images go to `paper_repro/results/gdxray/`, never into the repository).

Run: `python paper_repro/aism_gdxray.py [--small] [--gdxray ROOT] [--seed N] [--recipe NAME]`.
GDXray: Mery et al. (2015), J Nondestruct Eval 34(4):42; research and education use only.
"""

import argparse
import dataclasses
import json
import pathlib
import sys
import time

import cv2
import numpy as np

import xrayjax
from xrayjax.data import GDXray
from xrayjax.detection import (
    AISMModel,
    DetectConfig,
    Detections,
    TrainConfig,
    detect,
    join_looks,
    object_transmission,
    segment_object,
    threshold_from_negatives,
    train_aism,
)
from xrayjax.evaluation import evaluate, format_table, iou_matrix
from xrayjax.pipelines import DetectorRecipe, config_from_table, detector_recipe

THETAS = (0.3, 0.4, 0.5)
PISTOL_SCENES = {"B0009": 1, "B0011": 1, "B0014": 1, "B0016": 1, "B0017": 3}
RESULTS = pathlib.Path(__file__).resolve().parent / "results"
# The report's name of each object, and its recipe's kind and default recipe.
OBJECTS = {"handgun": "handgun", "razor": "razor_blade"}
RECIPES = {"handgun": "gdxray-handgun", "razor": "gdxray-razor_blade"}
VOTINGS = ("rotation", "scale")
OTHER = {"rotation": "scale", "scale": "rotation"}
# How the report names the looks after the first.
ORDINALS = ("second", "third", "fourth", "fifth", "sixth")
# Fixed score thresholds of the sweep.
SWEEP = [0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0]


def voting_of(config: DetectConfig) -> str:
    """The voting of a look: "rotation" (rotation-aware) or "scale" (scale only)."""
    return "rotation" if config.rotation_voting else "scale"


@dataclasses.dataclass(frozen=True)
class Settings:
    """One object's settings in the protocol, from its recipe (`object_settings`).

    - `recipe`: the `DetectorRecipe`; `train`: its training settings.
    - `main`: the voting of its first look; `configs`: the detection settings by voting
      (`"rotation"`, `"scale"`: the first look and `[protocol.other_voting]`'s), then by
      further look (`"second"`, `"third"`, ...); `looks`: the aim's looks in join order.
    - `crop_angles`: per voting, the in-plane rotations of the crops cut from the scenes
      (handguns; empty for an object without scene crops).
    - `rate`: the main tables' calibration rate; `aim_rate`: the operating point's.
    - `fuse`, `join_iou`: the join of the looks.
    """

    recipe: DetectorRecipe
    train: TrainConfig
    main: str
    configs: dict[str, DetectConfig]
    looks: tuple[str, ...]
    crop_angles: dict[str, tuple[float, ...]]
    rate: float
    aim_rate: float
    fuse: bool
    join_iou: float


def object_settings(recipe: DetectorRecipe) -> Settings:
    """The protocol's settings of one object from its recipe; a recipe without the
    `[protocol]` table this script needs is a `ValueError` naming the key."""
    name = pathlib.Path(recipe.data["path"]).name
    point = recipe.operating_point
    main = voting_of(point.looks[0])
    protocol = recipe.data.get("protocol")
    if not isinstance(protocol, dict) or not isinstance(protocol.get("other_voting"), dict):
        raise ValueError(f"recipe {name}: expected [protocol] and [protocol.other_voting] tables")
    other = protocol["other_voting"]
    other_look = config_from_table(
        DetectConfig, other.get("look", {}), f"recipe {name}: [protocol.other_voting] look"
    )
    if voting_of(other_look) == main:
        raise ValueError(
            f"recipe {name}: [protocol.other_voting] look: expected the other voting than "
            f"the first look's ({main})"
        )
    if len(point.looks) > len(ORDINALS) + 1:
        raise ValueError(f"recipe {name}: looks: at most {len(ORDINALS) + 1} looks")
    by_voting = {main: point.looks[0], OTHER[main]: other_look}
    configs = {v: by_voting[v] for v in VOTINGS}
    looks = [main]
    for ordinal, look in zip(ORDINALS, point.looks[1:], strict=False):
        configs[ordinal] = look
        looks.append(ordinal)
    crop_angles = {}
    if "scene_crop_angles" in protocol:
        angles = {
            main: protocol["scene_crop_angles"],
            OTHER[main]: other.get("scene_crop_angles"),
        }
        for v in VOTINGS:
            if not isinstance(angles[v], list) or not angles[v]:
                raise ValueError(
                    f"recipe {name}: scene_crop_angles: expected a list of angles for both "
                    f"votings ([protocol] and [protocol.other_voting])"
                )
            crop_angles[v] = tuple(float(a) for a in angles[v])
    rate = protocol.get("single_look_false_alarms_per_image")
    if isinstance(rate, bool) or not isinstance(rate, int | float) or not rate >= 0:
        raise ValueError(
            f"recipe {name}: [protocol] single_look_false_alarms_per_image: expected a "
            f"number >= 0, got {rate!r}"
        )
    return Settings(
        recipe=recipe,
        train=recipe.train,
        main=main,
        configs=configs,
        looks=tuple(looks),
        crop_angles=crop_angles,
        rate=float(rate),
        aim_rate=recipe.false_alarms_per_image,
        fuse=point.fuse,
        join_iou=point.join_iou,
    )


def protocol_settings(recipes=()) -> dict[str, Settings]:
    """Each object's `Settings` ("handgun", "razor"), from the given recipe names or paths
    (each replaces the default recipe of its kind) and the default recipes."""
    chosen = {}
    for r in recipes:
        recipe = detector_recipe(r)
        objects = [obj for obj, kind in OBJECTS.items() if kind == recipe.kind]
        if not objects:
            raise ValueError(
                f"recipe {recipe.name}: kind {recipe.kind!r}: expected one of "
                f"{', '.join(OBJECTS.values())}"
            )
        chosen[objects[0]] = recipe
    for obj, name in RECIPES.items():
        if obj not in chosen:
            chosen[obj] = detector_recipe(name)
        if chosen[obj].ignore_ground_truth != (obj == "handgun"):
            raise ValueError(
                f"recipe {chosen[obj].name}: [calibration] ignore_ground_truth: the protocol's "
                f"ground truth is the handguns: expected {obj == 'handgun'}"
            )
    return {obj: object_settings(chosen[obj]) for obj in OBJECTS}


@dataclasses.dataclass(frozen=True)
class Data:
    """The protocol's images: training and composited crops, and the bag scenes
    (`name: (image, pistol boxes)`)."""

    revolver_train: list
    revolver_test: list
    razor_train: list
    razor_test: list
    scenes: dict


def load_data(data: GDXray, small: bool) -> Data:
    """The crops (every second one of each parity; every eighth with `small`) and the bag
    scenes of `PISTOL_SCENES` present in `data`."""
    every = 8 if small else 2

    def crops_of(series, parity):
        nums = [k for k in data.image_numbers(series) if k % 2 == parity]
        return [data.load_image(series, k) for k in nums[::every]]

    scenes = {}
    for s, k in PISTOL_SCENES.items():
        if k in data.image_numbers(s):
            scenes[s] = (data.load_image(s, k), data.ground_truth(s)[k])
    return Data(
        revolver_train=crops_of("B0049", 0) + crops_of("B0079", 0),
        # B0079's crops carry their bag clutter: only B0049's (flat background) are composited.
        revolver_test=crops_of("B0049", 1),
        razor_train=crops_of("B0051", 0) + crops_of("B0081", 0),
        razor_test=crops_of("B0051", 1),
        scenes=scenes,
    )


def folds(bags: list[str]) -> tuple[dict[str, str], dict[str, list[str]]]:
    """Per fold (bag scene) b: its calibration scene (the next, cyclically) and its training
    negatives (the other three); the fold's models never see b."""
    calibration = {b: bags[(j + 1) % len(bags)] for j, b in enumerate(bags)}
    negatives = {b: [s for s in bags if s not in (b, calibration[b])] for b in bags}
    return calibration, negatives


def background_of(image: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`(image, mask)` with the mask False on the `boxes` (a negative without its objects)."""
    mask = np.ones(image.shape, bool)
    for x1, y1, x2, y2 in np.round(boxes).astype(int):
        mask[max(y1, 0) : y2 + 1, max(x1, 0) : x2 + 1] = False
    return image, mask


def pistol_crops(scenes: dict, names: list[str], angles) -> list[np.ndarray]:
    """The pistols of the scenes `names`, cut by their boxes, each at the in-plane
    rotations `angles`."""
    out = []
    for s in names:
        image, boxes = scenes[s]
        for x1, y1, x2, y2 in np.round(boxes).astype(int):
            crop = image[max(y1, 0) : y2 + 1, max(x1, 0) : x2 + 1]
            out.extend(rotated_copies(crop, angles))
    return out


def handgun_models(
    data: Data, settings: Settings, fold: str, votings=VOTINGS
) -> dict[str, AISMModel]:
    """The handgun models of one fold, one per voting of `votings` (each with its
    pistol-crop angles): the revolver training crops plus the pistols of the four other
    scenes, the fold's training negatives' backgrounds."""
    bags = list(data.scenes)
    negatives = folds(bags)[1][fold]
    others = [s for s in bags if s != fold]
    return {
        v: train_aism(
            data.revolver_train + pistol_crops(data.scenes, others, settings.crop_angles[v]),
            settings.train,
            negatives=[background_of(*data.scenes[s]) for s in negatives],
        )
        for v in votings
    }


def razor_models(data: Data, settings: Settings, fold: str) -> dict[str, AISMModel]:
    """The razor-blade model of one fold (the same for both votings): the razor training
    crops, the fold's training negatives' backgrounds."""
    negatives = folds(list(data.scenes))[1][fold]
    model = train_aism(
        data.razor_train,
        settings.train,
        negatives=[background_of(*data.scenes[s]) for s in negatives],
    )
    return dict.fromkeys(VOTINGS, model)


def calibrated(
    model: AISMModel, data: Data, names, config: DetectConfig, rate: float, ignore_pistols: bool
) -> float:
    """The model's threshold with `config` from its false alarms on the bag scenes `names`,
    at `rate` false alarms per image (their pistols ignored with `ignore_pistols`)."""
    return threshold_from_negatives(
        model,
        [data.scenes[s][0] for s in names],
        config,
        rate,
        ignore=[data.scenes[s][1] for s in names] if ignore_pistols else None,
    ).threshold


def aim_thresholds_of(
    models: dict[str, AISMModel], data: Data, settings: Settings, fold: str, ignore_pistols: bool
) -> dict[str, float]:
    """The aim's threshold of each look (`settings.looks`) of one fold's main model, from its
    calibration scene at `settings.aim_rate`."""
    scene = folds(list(data.scenes))[0][fold]
    return {
        look: calibrated(
            models[settings.main],
            data,
            [scene],
            settings.configs[look],
            settings.aim_rate,
            ignore_pistols,
        )
        for look in settings.looks
    }


def at_zero(config: DetectConfig) -> DetectConfig:
    return dataclasses.replace(config, threshold=0.0)


def look_detections(
    models: dict[str, AISMModel], settings: Settings, image: np.ndarray, ignore: np.ndarray
) -> dict[str, tuple[np.ndarray, ...]]:
    """`(boxes, scores, distinct support)` at threshold 0 on `image` of one fold's models
    (`{voting: model}`, at least the main voting's): per voting (its own model) and per
    further look of the aim (the main model; the detections of a voting are reused where
    model and settings are the same), those overlapping an `ignore` box dropped
    (`drop_dont_care`)."""
    found = {v: detect(models[v], image, at_zero(settings.configs[v])) for v in models}
    main = models[settings.main]
    for look in settings.looks[1:]:
        same = [
            v for v in models if main is models[v] and settings.configs[look] == settings.configs[v]
        ]
        found[look] = (
            found[same[0]] if same else detect(main, image, at_zero(settings.configs[look]))
        )
    return {k: drop_dont_care(d, ignore) for k, d in found.items()}


def above(found, t):
    """`(boxes, scores)` of the `(boxes, scores, support)` detections scoring at least `t`."""
    b, s = found[:2]
    return b[s >= t], s[s >= t]


def joined(found: dict, settings: Settings, thresholds: dict[str, float]):
    """The aim's operating point on one image: each look's detections (`look_detections`) at
    its threshold (`thresholds[look]`), joined in order (`join_looks`, fused with
    `settings.fuse`); `(boxes, scores)`."""
    kept = []
    for look in settings.looks:
        keep = found[look][1] >= thresholds[look]
        kept.append(tuple(a[keep] for a in found[look]))
    j = join_looks(kept, settings.join_iou, settings.fuse)
    return j.boxes, j.scores


def composite(bag: np.ndarray, crop: np.ndarray, size: float, rng: np.random.Generator, avoid=None):
    """Paste `crop` (object on flat background) into `bag` so that its object's longer side
    is `size` pixels, multiplying transmissions; returns (image, object box). The place is
    drawn at random among those (up to 200 tries) where the bag is not opaque (median gray
    above 90, so that the object stays visible) and that do not touch the `avoid` boxes;
    `None` when no try gives such a place."""
    mask = segment_object(crop)
    ys, xs = np.nonzero(mask)
    obj = max(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
    f = size / obj
    c = cv2.resize(crop, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    m = (
        cv2.resize(mask.astype(np.uint8), (c.shape[1], c.shape[0]), interpolation=cv2.INTER_NEAREST)
        > 0
    )
    t = object_transmission(c, m)
    h, w = bag.shape
    ch, cw = t.shape
    if ch >= h or cw >= w:
        raise ValueError("crop larger than bag")
    avoid = np.zeros((0, 4)) if avoid is None else np.asarray(avoid, float).reshape(-1, 4)
    for _ in range(200):
        y0 = int(rng.integers(0, h - ch))
        x0 = int(rng.integers(0, w - cw))
        region = np.array([[x0, y0, x0 + cw, y0 + ch]], float)
        clear = avoid.shape[0] == 0 or float(np.asarray(iou_matrix(region, avoid)).max()) == 0.0
        if clear and np.median(bag[y0 : y0 + ch, x0 : x0 + cw][m]) > 90:
            break
    else:
        return None
    out = bag.astype(np.float64)
    out[y0 : y0 + ch, x0 : x0 + cw] *= t
    ys, xs = np.nonzero(m)
    box = np.array([x0 + xs.min(), y0 + ys.min(), x0 + xs.max() + 1.0, y0 + ys.max() + 1.0])
    return np.round(out).astype(np.uint8), box


def drop_dont_care(dets: Detections, ignore: np.ndarray) -> tuple[np.ndarray, ...]:
    """`(boxes, scores, distinct support)` of the detections that do not overlap any
    `ignore` box (IoU > 0.1)."""
    found = dets.boxes, dets.scores, dets.distinct_support()
    if ignore.shape[0] == 0 or dets.boxes.shape[0] == 0:
        return found
    keep = np.asarray(iou_matrix(dets.boxes, ignore)).max(axis=1) <= 0.1
    return tuple(a[keep] for a in found)


def rotated_copies(image: np.ndarray, angles) -> list[np.ndarray]:
    """`image` rotated by each angle (degrees) on a canvas that holds it, edge-replicated."""
    out = []
    h, w = image.shape
    for a in angles:
        r = cv2.getRotationMatrix2D((w / 2, h / 2), float(a), 1.0)
        cos, sin = abs(r[0, 0]), abs(r[0, 1])
        nw, nh = int(np.ceil(h * sin + w * cos)), int(np.ceil(h * cos + w * sin))
        r[0, 2] += nw / 2 - w / 2
        r[1, 2] += nh / 2 - h / 2
        out.append(cv2.warpAffine(image, r, (nw, nh), borderMode=cv2.BORDER_REPLICATE))
    return out


def sweep(dets, gts, thresholds):
    """F1 at a_o > 0.5 (and Pr, Re) for every score threshold."""
    rows = []
    for t in thresholds:
        kept = [(b[s >= t], s[s >= t]) for b, s in dets]
        table = evaluate(kept, gts, THETAS)
        rows.append({"threshold": t, **{k: v for k, v in table.as_dict().items() if k != "thetas"}})
    return rows


def draw(path: pathlib.Path, image: np.ndarray, boxes, scores, gt=()):
    fig = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    th = max(2, round(max(image.shape) / 400))
    for b in gt:
        cv2.rectangle(fig, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), (0, 200, 0), th)
    for b, s in zip(boxes, scores, strict=True):
        cv2.rectangle(fig, (int(b[0]), int(b[1])), (int(b[2]), int(b[3])), (0, 0, 255), th)
        cv2.putText(
            fig,
            f"{s:.1f}",
            (int(b[0]) + 3, int(b[1]) + 14 * th),
            0,
            0.45 * th,
            (0, 0, 255),
            th // 2,
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), fig)


def fold_thresholds(models: dict, data: Data, settings: Settings, ignore_pistols: bool):
    """Each fold's thresholds from its calibration scene: per voting at `settings.rate`
    (`[voting][bag]`), and at the aim's rate the main model's with each look
    (`[look][bag]`, `aim_thresholds_of`)."""
    bags = list(data.scenes)
    calibration = folds(bags)[0]
    t = {
        v: {
            b: calibrated(
                models[b][v],
                data,
                [calibration[b]],
                settings.configs[v],
                settings.rate,
                ignore_pistols,
            )
            for b in bags
        }
        for v in VOTINGS
    }
    per_fold = {b: aim_thresholds_of(models[b], data, settings, b, ignore_pistols) for b in bags}
    aim = {look: {b: per_fold[b][look] for b in bags} for look in settings.looks}
    return t, aim


@dataclasses.dataclass(frozen=True)
class Composites:
    """How the test crops of one object are composited into the bags (`score_composites`)."""

    crops: list
    size_range: tuple[float, float]
    drop_pistol: bool
    n_draw: int
    prefix: str


def score_composites(models, settings, data, how, t, t_aim, n_composites, rng, figures):
    """Test crops composited into the bags in turn, each scored by its bag's fold models
    `models[bag][voting]` with every voting: the tables of the main and the other voting
    at the fold thresholds `t[voting][bag]`, the main sweep, and the table of the main
    model's looks joined at the aim's fold thresholds `t_aim[look][bag]` (`joined`). A crop
    and size for which the bag has no place (`composite`) are drawn again."""
    main, other_voting = settings.main, OTHER[settings.main]
    bags = list(data.scenes)
    dets = {v: [] for v in VOTINGS}
    kept = {"main": [], "other": [], "aim": []}
    gts = []
    for i in range(n_composites):
        name = bags[i % len(bags)]
        bag, pistol = data.scenes[name]
        for _ in range(50):
            crop = how.crops[int(rng.integers(len(how.crops)))]
            placed = composite(bag, crop, float(rng.uniform(*how.size_range)), rng, pistol)
            if placed is not None:
                break
        else:
            raise RuntimeError(f"no place found in bag {name} for a test crop")
        image, box = placed
        ignore = pistol if how.drop_pistol else np.zeros((0, 4))
        found = look_detections(models[name], settings, image, ignore)
        for v in VOTINGS:
            dets[v].append(found[v][:2])
        kept["main"].append(above(found[main], t[main][name]))
        kept["other"].append(above(found[other_voting], t[other_voting][name]))
        kept["aim"].append(joined(found, settings, {k: v[name] for k, v in t_aim.items()}))
        gts.append(box[None, :])
        if i < how.n_draw:
            draw(figures / f"{how.prefix}_composite_{i}.png", image, *kept["main"][-1], gts[-1])
    return (
        evaluate(kept["main"], gts, THETAS),
        evaluate(kept["other"], gts, THETAS),
        sweep(dets[main], gts, SWEEP),
        evaluate(kept["aim"], gts, THETAS),
    )


def look_name(settings: Settings, look: str) -> str:
    """How the report names an aim look: its voting, and which look it is after the first."""
    if look in VOTINGS:
        return look
    return f"{voting_of(settings.configs[look])} ({look} look)"


def open_gdxray(root):
    """The GDXray root `root` (None: `$XRAYJAX_GDXRAY`) with its B0049 series, or None after
    saying on stderr why it is not available."""
    try:
        data = GDXray(root)
        data.series_path("B0049")
    except (FileNotFoundError, ValueError) as err:
        print(f"GDXray not available ({err}); this script needs GDXray.", file=sys.stderr)
        return None
    return data


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--small", action="store_true", help="fewer crops and test scenes (quick run)"
    )
    parser.add_argument("--gdxray", default=None, help="GDXray root (default: $XRAYJAX_GDXRAY)")
    parser.add_argument(
        "--seed", type=int, default=1, help="seed of the composites' places and sizes"
    )
    parser.add_argument(
        "--recipe",
        action="append",
        default=[],
        metavar="NAME|PATH",
        help="a detector recipe replacing the default of its kind (repeatable; default "
        + " and ".join(RECIPES.values())
        + ")",
    )
    args = parser.parse_args(argv)
    try:
        settings = protocol_settings(args.recipe)
    except (FileNotFoundError, ValueError) as err:
        parser.error(f"--recipe: {err}")
    data = open_gdxray(args.gdxray)
    if data is None:
        return 1
    t_start = time.time()
    rng = np.random.default_rng(args.seed)
    n_composites = 10 if args.small else 40
    figures = RESULTS / "gdxray"
    images = load_data(data, args.small)
    hand, razor_s = settings["handgun"], settings["razor"]
    rates = {s.rate for s in settings.values()}
    report: dict = {
        "package_versions": xrayjax.package_versions(),
        "recipes": {obj: pathlib.Path(s.recipe.data["path"]).name for obj, s in settings.items()},
        "seed": args.seed,
        "voting": {obj: s.main for obj, s in settings.items()},
        "pistol_crop_angles": hand.crop_angles,
        "detect_configs": {
            obj: {k: dataclasses.asdict(v) for k, v in s.configs.items()}
            for obj, s in settings.items()
        },
        "train_config": hand.train.to_json(),
        "false_alarms_per_image": rates.pop()
        if len(rates) == 1
        else {obj: s.rate for obj, s in settings.items()},
        "min_support": {obj: s.configs[s.main].min_support for obj, s in settings.items()},
    }
    tables, sweeps, thresholds_used = {}, {}, {}
    aim_tables, aim_thresholds = {}, {}
    other_tables, other_thresholds = {}, {}
    bags = list(images.scenes)
    calibration_scenes = folds(bags)[0]

    def thresholds_of(models, obj, ignore_pistols):
        """`fold_thresholds`, also recorded under `obj` for the report."""
        s = settings[obj]
        t, aim = fold_thresholds(models, images, s, ignore_pistols)
        thresholds_used[obj], other_thresholds[obj] = t[s.main], t[OTHER[s.main]]
        aim_thresholds[obj] = aim
        return t, aim

    # Handgun folds: revolver training crops plus the pistol crops of the four other scenes.
    main_v, other_v = hand.main, OTHER[hand.main]
    t0 = time.time()
    handgun = {b: handgun_models(images, hand, b) for b in bags}
    report["handgun_train_s"] = (time.time() - t0) / (len(bags) * len(VOTINGS))
    t_hand, t_hand_aim = thresholds_of(handgun, "handgun", True)
    name = "revolver (held-out crops in bags)"
    revolvers = Composites(images.revolver_test, (150, 230), True, 6, "revolver")
    tables[name], other_tables[name], sweeps["revolver"], aim_tables[name] = score_composites(
        handgun, hand, images, revolvers, t_hand, t_hand_aim, n_composites, rng, figures
    )

    # B0044 (bad pose, full size) and B0042 shown, with the first fold's model.
    for s, k in (("B0044", 1), ("B0042", 1)):
        if k in data.image_numbers(s):
            image = data.load_image(s, k)
            cfg = dataclasses.replace(hand.configs[main_v], threshold=t_hand[main_v][bags[0]])
            t0 = time.time()
            d = detect(handgun[bags[0]][main_v], image, cfg)
            report[f"{s}_detect_s"] = time.time() - t0
            report[f"{s}_detections"] = {
                "boxes": d.boxes.round(1).tolist(),
                "scores": d.scores.round(3).tolist(),
            }
            draw(figures / f"{s}_{k:04d}.png", image, d.boxes, d.scores)

    # Pistols: each scene scored by its fold's models (leave one scene out).
    raw, gts = [], []
    kept = {v: [] for v in VOTINGS}
    aim_kept = []
    for held in bags:
        image, boxes = images.scenes[held]
        found = look_detections(handgun[held], hand, image, np.zeros((0, 4)))
        for v in VOTINGS:
            kept[v].append(above(found[v], t_hand[v][held]))
        raw.append(found[main_v][:2])
        aim_kept.append(joined(found, hand, {k: v[held] for k, v in t_hand_aim.items()}))
        gts.append(boxes)
        draw(figures / f"pistol_{held}.png", image, *kept[main_v][-1], boxes)
    report["calibration_scenes"] = calibration_scenes
    name = "pistols (leave one scene out)"
    tables[name] = evaluate(kept[main_v], gts, THETAS)
    other_tables[name] = evaluate(kept[other_v], gts, THETAS)
    aim_tables[name] = evaluate(aim_kept, gts, THETAS)
    sweeps["pistols"] = sweep(raw, gts, SWEEP)

    # Razor-blade folds (one model per fold; both votings).
    razor = {b: razor_models(images, razor_s, b) for b in bags}
    t_razor, t_razor_aim = thresholds_of(razor, "razor", False)
    name = "razor blades (held-out crops in bags)"
    blades = Composites(images.razor_test, (60, 100), False, 4, "razor")
    tables[name], other_tables[name], sweeps["razor"], aim_tables[name] = score_composites(
        razor, razor_s, images, blades, t_razor, t_razor_aim, n_composites, rng, figures
    )

    report["thresholds"] = thresholds_used
    report["tables"] = {k: v.as_dict() for k, v in tables.items()}
    report["other_voting_thresholds"] = other_thresholds
    report["other_voting_tables"] = {k: v.as_dict() for k, v in other_tables.items()}
    report["threshold_sweeps"] = sweeps
    report["aim_false_alarms_per_image"] = {obj: s.aim_rate for obj, s in settings.items()}
    report["aim_thresholds"] = aim_thresholds
    report["aim_tables"] = {k: v.as_dict() for k, v in aim_tables.items()}
    report["small"] = bool(args.small)
    report["runtime_s"] = time.time() - t_start
    suffix = ("" if args.seed == 1 else f"_dev{args.seed}") + ("_small" if args.small else "")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"aism_gdxray{suffix}.csv").write_text(
        format_table(tables, fmt="csv", percent=False)
    )
    (RESULTS / f"aism_gdxray{suffix}.json").write_text(json.dumps(report, indent=1))
    lines = report_lines(report, settings, tables, other_tables, aim_tables, sweeps, args)
    (RESULTS / f"aism_gdxray{suffix}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def report_lines(report, settings, tables, other_tables, aim_tables, sweeps, args) -> list[str]:
    """The Markdown report."""
    hand, razor = settings["handgun"], settings["razor"]
    calibration_scenes = report["calibration_scenes"]
    thresholds_used = report["thresholds"]
    bags = list(calibration_scenes)
    split = (
        "test composites (seed 1)"
        if args.seed == 1
        else f"development composites (seed {args.seed}; the pistol folds are the test ones)"
    )

    def fold_line(ts):
        return ", ".join(f"{b} {t:.2f} (from {calibration_scenes[b]})" for b, t in ts.items())

    def threshold_line(ts, sep=", "):
        return sep.join(
            f"{k} {v:.2f}"
            if not isinstance(v, dict)
            else f"{k} " + "/".join(f"{x:.2f}" for x in v.values())
            for k, v in ts.items()
        )

    def fp_line(tabs):
        return "; ".join(
            f"{k.split(' (')[0]} " + "/".join(f"{fp / v.n_images:.2f}" for fp in v.false_positives)
            for k, v in tabs.items()
        )

    rates = report["false_alarms_per_image"]
    rate = f"{rates:g}" if not isinstance(rates, dict) else f"{hand.rate:g} / {razor.rate:g}"
    hand_main, razor_main = hand.configs[hand.main], razor.configs[razor.main]
    lines = [
        "# AISM single-view detection on GDXray (Pr / Re / F1 in %, eq. 8)",
        "",
        f"{split.capitalize()}. Voting: {hand.main} for the handguns (revolver, "
        f"pistols), {razor.main} for the razor blade (`rotation`: rotation-aware, "
        "`scale`: scale only); the handguns' rotation-aware boxes moved "
        f"{hand_main.keypoint_box_weight:g} of the way towards their supporting keypoints' "
        f"extent (`keypoint_box_weight`), the razor blade's {razor.main} boxes "
        f"{razor_main.keypoint_box_weight:g} of the way; every detection supported by at least "
        f"{hand_main.min_support} (handguns) or {razor_main.min_support} (razor blade) "
        "distinct keypoints (`min_support`); the handgun models' SIFT features "
        f"{'of the optical density' if hand.train.optical_density else 'of the gray levels'} "
        "(`optical_density`) at SIFT contrast threshold "
        f"{hand.train.contrast_threshold:g} (`contrast_threshold`; "
        f"{razor.train.contrast_threshold:g} for the razor blade); "
        "the razor blade detected on a working image enlarged "
        f"{razor_main.upscale:g} times (`upscale`) by models trained at that many times its "
        "size. One fold per bag scene: its composites and its pistol are scored by models "
        "that never saw that scene. Score threshold of each fold's model from its false "
        "alarms on the fold's calibration scene (not one of its training negatives), at "
        f"{rate} false alarms per image (`threshold_from_negatives`): "
        f"handgun folds {fold_line(thresholds_used['handgun'])}; razor-blade folds "
        f"{fold_line(thresholds_used['razor'])}; "
        f"{'--small run; ' if args.small else ''}runtime {report['runtime_s']:.0f} s.",
        "",
        format_table(tables),
        "False alarms per image (a_o > 0.3 / 0.4 / 0.5): " + fp_line(tables) + ".",
        "",
        f"For comparison, the other voting (handguns: {OTHER[hand.main]}, with their "
        f"pistol-crop recipe {hand.crop_angles[OTHER[hand.main]]}; razor blade: "
        f"{OTHER[razor.main]}, same model), calibrated the same "
        f"way (thresholds of the folds {'/'.join(bags)}: "
        + threshold_line(report["other_voting_thresholds"])
        + "):",
        "",
        format_table(other_tables),
        "False alarms per image: " + fp_line(other_tables) + ".",
        "",
        "At the aim's operating point (at most one false alarm per image): the main voting's "
        "detections joined by those of the other voting with the same model (the main "
        "table's), supported by at least "
        f"{hand.configs['second'].min_support} (handguns) or "
        f"{razor.configs['second'].min_support} (razor blade) distinct keypoints, that none of "
        "them covers (`join_detections`), then for the handguns by those of the main voting "
        f"again at the floor {hand.configs['third'].min_support} (third look); the handguns' "
        "boxes of one object fused, weighted by their supporting keypoints; each look's "
        "threshold calibrated the same way at "
        f"{hand.aim_rate:g} (handguns) or "
        f"{razor.aim_rate:g} (razor blade) false alarms per negative "
        f"image (thresholds of the folds {'/'.join(bags)}: "
        + threshold_line(
            {
                f"{obj} {look_name(settings[obj], v)}": ts
                for obj, per_look in report["aim_thresholds"].items()
                for v, ts in per_look.items()
            },
            sep="; ",
        )
        + "):",
        "",
        format_table(aim_tables),
        "False alarms per image: " + fp_line(aim_tables) + ".",
        "",
        "F1 at a_o > 0.5 against a fixed score threshold (not used above; this shows how "
        "poorly one absolute threshold suits every object):",
        "",
        "| threshold | " + " | ".join(sweeps) + " |",
        "|---|" + "---|" * len(sweeps),
    ]
    for j, t in enumerate(SWEEP):
        lines.append(
            f"| {t:g} | " + " | ".join(f"{100 * sweeps[k][j]['f1'][2]:.1f}" for k in sweeps) + " |"
        )
    return lines


if __name__ == "__main__":
    sys.exit(main())
