"""The active-vision pipeline on the digital twin (`xrayjax demo`, paper_repro/active_twin.py):
a detector trained on twin renders of the threat alone (its recipe a file of `recipes/`, the
trained model kept in a user cache), reference poses, the transition model from stage scans
of the threat, the Q matrix, and inspections of twin bags."""

import contextlib
import dataclasses
import hashlib
import json
import os
import pathlib
import sys
import threading
import time
import warnings
import zipfile
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

import xrayjax
from xrayjax import detection, sim
from xrayjax.active import (
    ACTIONS_DEG,
    STATES,
    InspectionConfig,
    InspectionResult,
    StateDiagram,
    inspect,
    state_diagram,
    transition_counts,
)
from xrayjax.detection import (
    AISMModel,
    DetectConfig,
    TrainConfig,
    crop_around,
    detect,
    load as load_model,
    pose_state,
    reference_poses,
    save as save_model,
)

from ._recipes import _Reader, load_recipe, recipe_path

# Stage scans of the threat alone for the transition model: 10 degree steps at these tilts.
SCAN_STEP_DEG = 10.0
SCAN_TILTS_DEG = (-20.0, -10.0, 0.0, 10.0, 20.0)


@dataclasses.dataclass(frozen=True)
class TwinRecipe:
    """How the twin detector of one threat is trained and run (`twin_recipe`).

    - `kind`: "handgun" or "razor_blade".
    - `train_poses`: (stage angle, tilt) in degrees from face-on of the training renders of
      the threat alone.
    - `train`: the training settings (`TrainConfig`); `detect`: the detection settings
      (`DetectConfig`, threshold 0: the inspection applies `score_threshold`).
    - `clutter_seeds`: seeds of the training bags whose good-pose views, cut tightly to the
      threat's box, are further training crops (`clutter_crops`).
    - `negative_seeds`: seeds of the threat-free bags whose views are the negatives.
    - `reference_gammas`: stage angles (degrees) of the reference poses (eq. 1) of the
      threat alone; `pose_max_distance`: the set distance above which `estimate_pose` says
      "no pose".
    - `score_threshold`: the smallest detection score an inspection keeps.
    - `inspection`: the settings of `xrayjax.active.inspect` (`InspectionConfig`: the
      tolerances of the multi-view constraints, the move after no detection, ...), with
      `threshold` the score threshold.
    - `members`, `member_seed`: 0 for the procedural threat of `kind`; else the detector of a
      threat family: its training renders are of `members` members of `kind`'s family
      (`family_member(kind, member_seed + i)`), and each training bag in clutter holds the
      member of its own seed (`family_bag`); `reference_members`: the paper's reference
      poses (`paper_reference_poses`) are rendered of the first this many training members
      (0: of the procedural threat).
    - `rig`: (field, value) pairs that replace `sim.Rig`'s defaults for every render of the
      recipe's system (training, references, bags; `make_rig`); empty: the default rig.
    """

    kind: str
    train_poses: tuple[tuple[float, float], ...]
    train: TrainConfig
    detect: DetectConfig
    clutter_seeds: tuple[int, ...]
    negative_seeds: tuple[int, ...]
    reference_gammas: tuple[float, ...]
    pose_max_distance: float
    score_threshold: float
    inspection: InspectionConfig
    members: int = 0
    member_seed: int = 0
    reference_members: int = 0
    rig: tuple[tuple[str, float], ...] = ()

    def make_rig(self) -> sim.Rig:
        """The rig every render of this recipe's system uses: `sim.Rig` with `rig`'s fields."""
        return sim.Rig(**dict(self.rig))

    def threat_scenes(self) -> list[sim.Scene]:
        """The threat alone as the training renders show it: the procedural threat of
        `kind`, or each training member of its family (`members` from `member_seed`)."""
        if not self.members:
            return [_alone(self.kind)]
        return [
            sim.make_scene(
                [], threat=family_member(self.kind, self.member_seed + i), threat_name=self.kind
            )
            for i in range(self.members)
        ]

    def reference_threats(self) -> list[sim.Assembly] | None:
        """The family members the paper's reference poses are rendered of (None: the
        procedural threat)."""
        if not self.reference_members:
            return None
        return [
            family_member(self.kind, self.member_seed + i) for i in range(self.reference_members)
        ]


def _count(read: _Reader, key: str, value: Any) -> int:
    if read.integer(key, value) < 0:
        read.fail(key, "an integer >= 0", value)
    return int(value)


def family_member(kind: str, seed: int) -> sim.Assembly:
    """The member of `kind`'s threat family of `seed` (`sim.draw_threat(kind, seed)`)."""
    return sim.draw_threat(kind, int(seed))


def family_bag(seed: int, kind: str | None, family: bool = False) -> sim.Scene:
    """The twin bag of `seed` (procedural textures) with threat `kind` (or none); with
    `family`, the threat is the member of `kind`'s family of the same seed
    (`family_member(kind, seed)`), so that every bag holds another shape (the clutter is
    drawn from the same seed but placed around that threat, so it differs from the procedural
    bag's)."""
    threat = family_member(kind, seed) if family and kind is not None else kind
    return sim.make_bag(jax.random.key(seed), threat=threat, textures="procedural")


# Keys of a twin recipe file: the settings (also those a `[quick]` table may replace) and the
# record of how they were chosen (not read).
_SETTINGS = (
    "kind",
    "train_poses",
    "clutter_seeds",
    "negative_seeds",
    "reference_gammas",
    "pose_max_distance",
    "score_threshold",
    "train",
    "detect",
    "inspection",
)
_OPTIONAL = ("members", "member_seed", "reference_members", "rig")
# The fields of `sim.Rig` a recipe's `[rig]` table may set (scalars of its physics and display).
RIG_FIELDS = (
    "energy_kev",
    "white",
    "black",
    "gain",
    "photons",
    "blur_mm",
    "read_noise",
    "scatter",
    "scatter_mm",
)


def _rig(read: _Reader, value: Any) -> tuple[tuple[str, float], ...]:
    table = read.table("[rig]", value, "a [rig] table")
    read.keys("[rig]", table, RIG_FIELDS, "a field of sim.Rig a recipe may set")
    fields = tuple(  # every one of RIG_FIELDS is a physical quantity >= 0
        (key, read.number(f"[rig] {key}", v, 0.0, finite=True)) for key, v in table.items()
    )
    try:
        sim.Rig(**dict(fields))
    except ValueError as error:
        raise read.error("[rig]", f"not a valid rig ({error})") from None
    return fields


_RECORD = ("name", "chosen_by", "split", "development")


def twin_recipe(
    kind: str, quick: bool = False, recipe: str | os.PathLike | None = None
) -> TwinRecipe:
    """The twin detector's recipe for `kind`, read from a recipe file (`load_recipe`).

    **Arguments:**

    - `kind`: "handgun" or "razor_blade".
    - `quick`: the file's `[quick]` variant: its keys replace the file's (its `train` and
      `detect` tables field by field), for demos and tests.
    - `recipe`: a recipe name or path; by default `twin-<kind>` (`recipes/twin-handgun.toml`,
      `recipes/twin-razor_blade.toml`: their comments say which script chose each setting on
      which bags, and what it reached there).

    **Returns:** a `TwinRecipe`. A missing or mistyped setting, an unknown key or a file for
    another threat is a `ValueError` naming the file and the key.
    """
    if kind not in sim.THREATS:
        raise ValueError(f"kind: expected one of {sim.THREATS}, got {kind!r}")
    data = load_recipe(f"twin-{kind}" if recipe is None else recipe)
    read = _Reader(data["path"])
    settings = {key: value for key, value in data.items() if key != "path"}
    read.keys("", settings, (*_SETTINGS, *_OPTIONAL, "quick", *_RECORD), "a twin recipe key")
    missing = [key for key in _SETTINGS if key not in data]
    if missing:
        raise read.error("", f"missing {', '.join(missing)}")
    if quick:
        variant = read.table("quick", data.get("quick"), "a [quick] table")
        for key, value in variant.items():
            if key not in (*_SETTINGS, *_OPTIONAL) or key == "kind":
                raise read.error(f"[quick] {key}", "not a setting it can replace")
            if key in ("train", "detect", "inspection", "rig"):
                base = data.get(key, {} if key == "rig" else None)
                if not isinstance(base, dict) or not isinstance(value, dict):
                    read.fail(f"[quick.{key}]", "a table, as the file's", value)
                value = {**base, **value}
            data[key] = value
    if data["kind"] != kind:
        read.fail("kind", f"{kind!r} (asked for the {kind} recipe)", data["kind"])
    threshold = read.number("score_threshold", data["score_threshold"])
    system = "the twin system"
    out = TwinRecipe(
        kind=kind,
        train_poses=read.poses("train_poses", data["train_poses"]),
        train=read.config("[train]", TrainConfig, data["train"]),
        detect=read.config("[detect]", DetectConfig, data["detect"], {"threshold": 0.0}, system),
        clutter_seeds=read.seeds("clutter_seeds", data["clutter_seeds"]),
        negative_seeds=read.seeds("negative_seeds", data["negative_seeds"]),
        reference_gammas=read.angles("reference_gammas", data["reference_gammas"]),
        pose_max_distance=read.number(
            "pose_max_distance", data["pose_max_distance"], 0.0, above=True
        ),
        score_threshold=threshold,
        inspection=read.config(
            "[inspection]", InspectionConfig, data["inspection"], {"threshold": threshold}, system
        ),
        members=_count(read, "members", data.get("members", 0)),
        member_seed=_count(read, "member_seed", data.get("member_seed", 0)),
        reference_members=_count(read, "reference_members", data.get("reference_members", 0)),
        rig=_rig(read, data.get("rig", {})),
    )
    if out.reference_members > out.members:
        read.fail(
            "reference_members",
            f"at most members = {out.members} (training members)",
            out.reference_members,
        )
    return out


def _log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def _quiet(message: str) -> None:
    pass


def _bar(items, desc: str, unit: str, progress: bool):
    from tqdm import tqdm

    return tqdm(items, desc=desc, unit=unit, disable=not progress, file=sys.stderr)


@contextlib.contextmanager
def _elapsed(desc: str, progress: bool):
    """A line on standard error that shows the time spent so far, refreshed every second,
    for a stage with no steps to count."""
    if not progress:
        yield
        return
    from tqdm import tqdm

    bar = tqdm(desc=desc, bar_format="{desc}: {elapsed}", file=sys.stderr)
    stop = threading.Event()

    def tick():
        while not stop.wait(1.0):
            bar.refresh()

    ticker = threading.Thread(target=tick, daemon=True)
    ticker.start()
    try:
        yield
    finally:
        stop.set()
        ticker.join()
        bar.close()


@dataclasses.dataclass
class TwinSystem:
    """Everything an inspection on the twin needs: the rig, the AISM model, the reference
    poses (eq. 1), the state diagram and its learned Q matrix, the score threshold, the
    detection settings (threshold 0: the inspection applies `threshold`) and the recipe's
    inspection settings (`InspectionConfig`)."""

    kind: str
    rig: sim.Rig
    model: object
    references: object
    diagram: StateDiagram
    q: np.ndarray
    threshold: float
    detect_config: DetectConfig
    inspection: InspectionConfig


def _alone(kind: str) -> sim.Scene:
    return sim.make_scene([], threat=sim.procedural_threat(kind), threat_name=kind)


def _render(scene, rig, gamma_deg, tilt_deg=0.0, key=None):
    g, t = np.deg2rad(gamma_deg), np.deg2rad(tilt_deg)
    image = np.asarray(sim.render(scene, rig, g, key, tilt=t, quantize=True))
    box = np.asarray(sim.threat_box(scene, rig, g, t), float)
    return image, box, float(sim.visibility(scene, rig, g, t))


def good_views(
    vis: np.ndarray,
    scan_deg: np.ndarray,
    count: int = 2,
    highest: bool = True,
    separation_deg: float = 60.0,
) -> list[int]:
    """Indices of the `count` scan angles of highest (or lowest) visibility, at least
    `separation_deg` apart on the stage (the good-pose or bad-pose views of a bag)."""
    chosen: list[int] = []
    for i in np.argsort(-vis if highest else vis, kind="stable"):
        if all(
            abs((scan_deg[i] - scan_deg[j] + 180.0) % 360.0 - 180.0) >= separation_deg
            for j in chosen
        ):
            chosen.append(int(i))
        if len(chosen) == count:
            break
    return chosen


def clutter_crops(
    kind: str, rig, seeds, progress: bool = False, family: bool = False
) -> list[np.ndarray]:
    """Training crops of the threat in clutter: the two good-pose views (`good_views`, a
    10 degree stage scan) of the twin bags with the given seeds, cut tightly to the threat's
    box (noise key: the bag seed folded with the view's rank). `progress`: a progress bar
    over the bags on standard error. `family`: each bag holds the member of its seed of
    `kind`'s threat family (`family_bag`)."""
    scan = np.arange(0.0, 360.0, 10.0)
    crops = []
    for seed in _bar(seeds, f"{kind} in clutter", "bag", progress):
        bag = family_bag(seed, kind, family)
        vis = np.array([float(sim.visibility(bag, rig, np.deg2rad(g))) for g in scan])
        for j, i in enumerate(good_views(vis, scan)):
            key = jax.random.fold_in(jax.random.key(seed), j)
            image, box, _ = _render(bag, rig, scan[i], 0.0, key)
            crops.append(crop_around(image, box, margin=0.0))
    return crops


def _reference_renders(scene, rig, model, gammas_deg, progress: bool = False):
    """Noise-free renders of the threat alone at `gammas_deg`, cut around it, keeping those
    where the model finds keypoints: (crops, stage angles, visibilities)."""
    crops, gammas, vis = [], [], []
    for gamma in _bar(gammas_deg, "reference poses", "render", progress):
        image, box, v = _render(scene, rig, gamma)
        crop = crop_around(image, box)
        if model.sift(crop).n_keypoints:
            crops.append(crop)
            gammas.append(float(gamma))
            vis.append(v)
    return crops, np.asarray(gammas, float), np.asarray(vis, float)


def twin_reference_poses(scene, rig, model, gammas_deg, max_distance, progress: bool = False):
    """Reference poses (eq. 1) from noise-free renders of `scene` (the threat alone,
    face-on at gamma = 0) at `gammas_deg`, keeping those where the model finds keypoints;
    "no pose" above set distance `max_distance`. `progress`: a progress bar over the
    renders on standard error."""
    crops, gammas, vis = _reference_renders(scene, rig, model, gammas_deg, progress)
    return reference_poses(
        crops, np.deg2rad(gammas), visibility=vis, model=model, max_distance=max_distance
    )


def _negatives(rig, seeds, progress: bool = False) -> list[np.ndarray]:
    images = []
    for i, seed in enumerate(_bar(seeds, "negatives", "bag", progress)):
        bag = sim.make_bag(jax.random.key(seed), threat=None, textures="procedural")
        for j, gamma in enumerate((0.0, 60.0, 120.0)):
            key = jax.random.key(100 * i + 2 * j)
            images.append(np.asarray(sim.render(bag, rig, np.deg2rad(gamma), key, quantize=True)))
    return images


def scan_states(scene, rig, states=STATES, progress: bool = False) -> np.ndarray:
    """`(len(SCAN_TILTS_DEG), G)` state indices of the threat alone over full stage scans.
    `progress`: a progress bar over the scans on standard error."""
    gammas = np.arange(0.0, 360.0, SCAN_STEP_DEG)
    rows = []
    for tilt in _bar(SCAN_TILTS_DEG, "stage scans", "scan", progress):
        t = np.deg2rad(tilt)
        row = []
        for g in gammas:
            vis = float(sim.visibility(scene, rig, np.deg2rad(g), t))
            row.append(states.index(pose_state(np.deg2rad(g), vis)))
        rows.append(row)
    return np.asarray(rows)


def twin_detector(
    kind: str = "handgun",
    quick: bool = False,
    verbose: bool = False,
    recipe: str | os.PathLike | None = None,
) -> AISMModel:
    """The AISM model of `twin_recipe(kind, quick, recipe)`, trained on twin renders of the
    threat alone and in the clutter of training bags (threat-free bags as negatives).
    `verbose`: progress bars over the renders and the stages' times on standard error.

    **Returns:** an `AISMModel`.
    """
    spec = twin_recipe(kind, quick, recipe)
    log = _log if verbose else _quiet
    rig = spec.make_rig()
    scenes = spec.threat_scenes()
    t0 = time.time()
    crops = []
    key = jax.random.key(7)
    renders = [(scene, pose) for scene in scenes for pose in spec.train_poses]
    for scene, (gamma, tilt) in _bar(renders, f"{kind} alone", "render", verbose):
        key, sub = jax.random.split(key)
        image, box, _ = _render(scene, rig, gamma, tilt, sub)
        crops.append(crop_around(image, box))
    n_alone = len(crops)
    crops += clutter_crops(kind, rig, spec.clutter_seeds, progress=verbose, family=spec.members > 0)
    negatives = _negatives(rig, spec.negative_seeds, progress=verbose) or None
    n_negatives = 0 if negatives is None else len(negatives)
    t_train = time.time()
    with _elapsed(
        f"training on {len(crops)} crops and {n_negatives} negative views "
        f"({spec.train.codebook_size} words)",
        verbose,
    ):
        model = detection.train_aism(crops, spec.train, negatives=negatives)
    log(
        f"detector: {n_alone} twin renders of the {kind} alone and {len(crops) - n_alone} in "
        f"clutter, {n_negatives} negative views; rendered in {t_train - t0:.0f} s, trained "
        f"in {time.time() - t_train:.0f} s"
    )
    return model


def twin_cache_dir() -> pathlib.Path:
    """The folder of the trained twin models: `models` in the xrayjax cache, which is
    `$XRAYJAX_CACHE` if set, else `xrayjax` in the user cache (`$XDG_CACHE_HOME`, by default
    `~/.cache`): `~/.cache/xrayjax/models`."""
    if os.environ.get("XRAYJAX_CACHE"):
        return pathlib.Path(os.environ["XRAYJAX_CACHE"]) / "models"
    root = os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
    return pathlib.Path(root) / "xrayjax" / "models"


def twin_model_key(kind: str, quick: bool = False, recipe: str | os.PathLike | None = None) -> str:
    """The cache key of the twin detector of `twin_recipe(kind, quick, recipe)`: a hash of
    the recipe file's content, the threat, the quick flag and `xrayjax.package_versions()`
    (another version of the packages may train another model)."""
    path = recipe_path(f"twin-{kind}" if recipe is None else recipe)
    digest = hashlib.sha256(path.read_bytes())
    digest.update(json.dumps([kind, bool(quick), xrayjax.package_versions()]).encode())
    return digest.hexdigest()[:24]


class _Cache:
    """The files of one twin system in the model cache, named by `twin_model_key`:
    `<name>-<key>.npz`, the trained model (`xrayjax.detection.save`), and
    `<name>-<key>.views.npz`, the renders of the threat alone that the rest of the system is
    made from (reference crops, stage-scan states) and the Q matrix. Each is written to a
    temporary file, then renamed; one that cannot be read is rebuilt, with a warning."""

    def __init__(self, kind, quick, recipe, cache, log):
        folder = twin_cache_dir() if cache is True else pathlib.Path(cache)
        stem = f"twin-{kind}{'-quick' if quick else ''}-{twin_model_key(kind, quick, recipe)}"
        self.model = folder / f"{stem}.npz"
        self.views = folder / f"{stem}.views.npz"
        self.log = log

    def read(self, path: pathlib.Path, reader: Callable[[pathlib.Path], Any]) -> Any:
        """`reader(path)`, or None for a missing or unreadable file."""
        if not path.is_file():
            return None
        try:
            with zipfile.ZipFile(path) as archive:
                if archive.testzip() is not None:
                    raise ValueError("a damaged member")
            value = reader(path)
        except Exception as error:  # whatever makes the file unreadable, it is rebuilt
            warnings.warn(
                f"twin model cache {str(path)!r} is unreadable ({error}); rebuilding it",
                RuntimeWarning,
                stacklevel=4,
            )
            return None
        self.log(f"{path.name}: from the cache")
        return value

    def read_model(self, train: TrainConfig) -> AISMModel | None:
        """The cached model, or None when missing, unreadable or trained with other settings
        than `train` (with a warning: it is retrained)."""
        model = self.read(self.model, load_model)
        if model is not None and model.config != train:
            warnings.warn(
                f"twin model cache {str(self.model)!r}: not the recipe's training settings; "
                "retraining",
                RuntimeWarning,
                stacklevel=3,
            )
            return None
        return model

    def write(self, path: pathlib.Path, writer: Callable[[pathlib.Path], None]) -> None:
        part = path.with_name(f".{path.name}.{os.getpid()}.part")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            writer(part)
            part.replace(path)
        except OSError as error:
            part.unlink(missing_ok=True)
            warnings.warn(
                f"twin model cache: could not write {str(path)!r} ({error})",
                RuntimeWarning,
                stacklevel=4,
            )
        else:
            self.log(f"kept in {path}")


@dataclasses.dataclass(frozen=True)
class _Views:
    """What the system takes from renders of the threat alone: the reference crops with
    their stage angles (degrees) and visibilities, the stage-scan states and the Q matrix."""

    crops: list[np.ndarray]
    gammas_deg: np.ndarray
    visibility: np.ndarray
    states: np.ndarray
    q: np.ndarray

    def save(self, path: pathlib.Path) -> None:
        meta = {"format": _VIEWS_FORMAT, "scan_step_deg": SCAN_STEP_DEG}
        meta["scan_tilts_deg"] = list(SCAN_TILTS_DEG)
        crops = {f"crop_{i}": c for i, c in enumerate(self.crops)}
        with open(path, "wb") as f:
            np.savez_compressed(
                f,
                meta=np.array(json.dumps(meta)),
                gammas_deg=self.gammas_deg,
                visibility=self.visibility,
                states=self.states,
                q=self.q,
                **crops,
            )

    @classmethod
    def load(cls, path: pathlib.Path) -> "_Views":
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta != {
                "format": _VIEWS_FORMAT,
                "scan_step_deg": SCAN_STEP_DEG,
                "scan_tilts_deg": list(SCAN_TILTS_DEG),
            }:
                raise ValueError(f"not views of this xrayjax ({meta})")
            gammas = data["gammas_deg"]
            views = cls(
                crops=[data[f"crop_{i}"] for i in range(gammas.shape[0])],
                gammas_deg=gammas,
                visibility=data["visibility"],
                states=data["states"],
                q=data["q"],
            )
        n_scan = round(360.0 / SCAN_STEP_DEG)
        if (
            views.visibility.shape != gammas.shape
            or views.states.shape != (len(SCAN_TILTS_DEG), n_scan)
            or not np.all((views.states >= 0) & (views.states < len(STATES)))
            or views.q.shape != (len(STATES), len(ACTIONS_DEG))
        ):
            raise ValueError("arrays of unexpected shapes or values")
        return views


_VIEWS_FORMAT = "xrayjax-twin-views-1"


def _references(model, views: _Views, max_distance: float):
    return reference_poses(
        views.crops,
        np.deg2rad(views.gammas_deg),
        visibility=views.visibility,
        model=model,
        max_distance=max_distance,
    )


def _diagram(states: np.ndarray) -> StateDiagram:
    counts = transition_counts(
        states, SCAN_STEP_DEG, ACTIONS_DEG, len(STATES), unknown_state=STATES.index("ND")
    )
    return state_diagram(counts)


def twin_system(
    kind: str = "handgun",
    quick: bool = False,
    verbose: bool = False,
    recipe: str | os.PathLike | None = None,
    cache: bool | str | os.PathLike | None = True,
    retrain: bool = False,
) -> TwinSystem:
    """The detector of `twin_recipe(kind, quick, recipe)` (`twin_detector`), the reference
    poses rendered for it, the transition model from stage scans of the threat and the Q
    matrix from it; trained and rendered once, then read from the cache. For a recipe of a
    threat family, the reference poses and stage scans are of its first training member.

    **Arguments:**

    - `kind`: "handgun" or "razor_blade".
    - `quick`: the recipe's quick variant: fewer training renders, rotations and codebook
      entries, no training views in clutter and no negatives (for demos and tests; a much
      weaker detector).
    - `verbose`: progress bars over the renders and the stages' times on standard error.
    - `recipe`: the recipe's name or path (default `twin-<kind>`).
    - `cache`: where the trained model and the renders of the threat alone are kept
      (`twin_model_key` names the files): True for `twin_cache_dir()`, a folder, or False
      for no cache. A cache file that cannot be read is rebuilt, with a warning.
    - `retrain`: train and render even when the cache holds the files (and replace them).

    **Returns:** a `TwinSystem`.
    """
    spec = twin_recipe(kind, quick, recipe)
    log = _log if verbose else _quiet
    rig = spec.make_rig()
    scene = spec.threat_scenes()[0]
    store = None if cache is False or cache is None else _Cache(kind, quick, recipe, cache, log)
    t0 = time.time()
    model = views = None
    if store is not None and not retrain:
        model = store.read_model(spec.train)
        if model is not None:
            views = store.read(store.views, _Views.load)
    if model is None:
        model = twin_detector(kind, quick, verbose, recipe)
        if store is not None:
            store.write(store.model, lambda path: save_model(path, model))
    if views is None:
        t1 = time.time()
        crops, gammas, vis = _reference_renders(
            scene, rig, model, spec.reference_gammas, progress=verbose
        )
        states = scan_states(scene, rig, progress=verbose)
        result = _diagram(states).learn()
        views = _Views(crops, gammas, vis, states, np.asarray(result.q))
        log(
            f"references: {len(crops)} poses; Q matrix by value iteration in "
            f"{int(result.iterations)} sweeps ({time.time() - t1:.0f} s with the stage scans)"
        )
        if store is not None:
            store.write(store.views, views.save)
    references = _references(model, views, spec.pose_max_distance)
    log(f"twin system: {time.time() - t0:.1f} s")
    return TwinSystem(
        kind,
        rig,
        model,
        references,
        _diagram(views.states),
        np.asarray(views.q),
        spec.score_threshold,
        spec.detect,
        spec.inspection,
    )


class BagViews:
    """The views of one twin bag, rendered and scored once per stage angle (so that several
    strategies inspecting the same bag see the same images). The noise key of a view is a
    function of the bag seed and the angle. `verbose`: a line on standard error for each
    view rendered and scored, with its time."""

    def __init__(self, system: TwinSystem, bag: sim.Scene, seed: int, verbose: bool = False):
        self.system, self.bag, self.seed = system, bag, seed
        self._views: dict[float, tuple] = {}
        self._log = _log if verbose else _quiet

    @property
    def angles(self) -> list[float]:
        """The stage angles rendered so far (degrees in [0, 360)), sorted."""
        return sorted(self._views)

    def get(self, gamma_deg: float):
        """(image, P, ground-truth box or None, `Detections`) at a stage angle (degrees)."""
        angle = round(float(gamma_deg) % 360.0, 6)
        if angle not in self._views:
            t0 = time.time()
            rig, g = self.system.rig, np.deg2rad(angle)
            key = jax.random.fold_in(jax.random.key(self.seed), int(round(angle * 1000)))
            image = np.asarray(sim.render(self.bag, rig, g, key, quantize=True))
            truth = (
                np.asarray(sim.threat_box(self.bag, rig, g), float)
                if self.bag.threat is not None
                else None
            )
            d = detect(self.system.model, image, self.system.detect_config)
            self._views[angle] = (image, np.asarray(rig.projection(g)), truth, d)
            kept = int(np.sum(np.asarray(d.scores) >= self.system.threshold))
            self._log(
                f"view at {angle:g} deg: rendered and scored in {time.time() - t0:.1f} s, "
                f"{kept} detection(s) at or above {self.system.threshold:g}"
            )
        return self._views[angle]


def inspect_bag(
    system: TwinSystem,
    views: BagViews,
    gamma0_deg: float,
    config: InspectionConfig | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[InspectionResult, list[np.ndarray], list[np.ndarray | None]]:
    """One inspection of a twin bag from `gamma0_deg` with the system's detector, reference
    poses and Q matrix, and `config` (default: the recipe's, `system.inspection`; the score
    threshold is the system's). Returns the result and, per step, the image and the
    ground-truth box."""
    images, truths = [], []

    def view(gamma_deg):
        image, P, truth, d = views.get(gamma_deg)
        images.append(image)
        truths.append(truth)
        return d, P

    def detector(d):
        return d.boxes, d.scores, d

    def pose(d):
        est, state = system.references.estimate(d.features_of(0))
        return state, est.distance

    config = dataclasses.replace(config or system.inspection, threshold=system.threshold)
    result = inspect(view, detector, pose, system.diagram, system.q, gamma0_deg, config, rng)
    return result, images, truths
