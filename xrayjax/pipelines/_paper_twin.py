"""The paper's method on a live digital-twin bag (`xrayjax demo`): the twin detector, the
paper's reference poses (eq. 1's database at its 100 poses), the settings of the paper's
protocol (a recipe), and a bag whose views are rendered and detected only when the Fig. 2
loop asks for them."""

import dataclasses
import json
import os
import pathlib
import time
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from xrayjax import sim
from xrayjax.active import PaperInspection, ViewDetections, paper_inspect
from xrayjax.detection import (
    AISMModel,
    DetectConfig,
    PoseLibrary,
    ReferencePoses,
    detect,
    save as save_model,
)

from ._paper_references import (
    PAPER_ALPHAS_DEG,
    PAPER_BETAS_DEG,
    PAPER_GAMMAS_DEG,
    paper_reference_poses,
    paper_view_state,
)
from ._protocol import Method, method_from_settings, paper_policy
from ._recipes import load_recipe
from ._sequences import ViewRecord, record_view
from ._twin import _Cache, _log, _quiet, family_bag, twin_detector, twin_recipe

QUICK_REFERENCE_GRID = {"alphas": (180.0,), "betas": (0.0, 60.0)}
"""The reference poses of a quick system: alpha 180 only and beta 0 and 60 degrees, with the
paper's five gammas (10 poses instead of 100)."""

_REFERENCES_FORMAT = "xrayjax-paper-references-1"


def _reference_grid(quick: bool) -> dict[str, tuple[float, ...]]:
    grid = {"alphas": PAPER_ALPHAS_DEG, "betas": PAPER_BETAS_DEG, "gammas": PAPER_GAMMAS_DEG}
    return grid | (QUICK_REFERENCE_GRID if quick else {})


def _save_references(path: pathlib.Path, references: ReferencePoses, grid: Mapping) -> None:
    meta = {
        "format": _REFERENCES_FORMAT,
        "grid": {k: list(v) for k, v in grid.items()},
        "states": list(references.states),
        "labels": list(references.library.labels),
        "n_keypoints": list(references.n_keypoints),
        "angle_names": list(references.angle_names),
        "max_distance": float(references.library.max_distance),
    }
    with open(path, "wb") as f:
        np.savez_compressed(
            f,
            meta=np.array(json.dumps(meta)),
            descriptors=np.asarray(references.library.descriptors),
            valid=np.asarray(references.library.valid),
            angles=np.asarray(references.angles),
            visibility=np.asarray(references.visibility),
        )


def _load_references(path: pathlib.Path, grid: Mapping) -> ReferencePoses:
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        if meta.get("format") != _REFERENCES_FORMAT:
            raise ValueError(f"not paper reference poses of this xrayjax ({meta.get('format')})")
        if meta["grid"] != {k: list(v) for k, v in grid.items()}:
            raise ValueError("reference poses of another pose grid")
        r = len(meta["states"])
        descriptors, valid = data["descriptors"], data["valid"]
        angles, visibility = data["angles"], data["visibility"]
    if descriptors.shape[0] != r or valid.shape != descriptors.shape[:2] or angles.shape[0] != r:
        raise ValueError("arrays of unexpected shapes")
    library = PoseLibrary(
        jnp.asarray(descriptors),
        jnp.asarray(valid),
        tuple(meta["labels"]),
        float(meta["max_distance"]),
    )
    return ReferencePoses(
        library,
        jnp.asarray(angles),
        jnp.asarray(visibility),
        tuple(meta["states"]),
        tuple(int(n) for n in meta["n_keypoints"]),
        tuple(meta["angle_names"]),
    )


@dataclasses.dataclass(frozen=True)
class PaperTwinSystem:
    """What the paper's loop needs on the twin: the detector (`model`, `detect_config`), the
    paper's reference poses built for it (no distance cut: `method` applies the recipe's),
    the per-threat settings of the protocol's recipe (`settings`: its `plain` and `G`
    tables) and the policy of the recomputed Table 1 (`pipelines.paper_policy`)."""

    kind: str
    rig: sim.Rig
    model: AISMModel
    detect_config: DetectConfig
    references: ReferencePoses
    settings: Mapping[str, Any]
    protocol: str
    policy: Mapping[str, list[float]]

    def method(self, strategy: str = "q", validate: bool = True) -> Method:
        """The protocol's `Method` for a strategy ("single", "q" or "random"), with or
        without the geometric constraints (G)."""
        label = {"single": "single view", "q": "Q-active", "random": "R-active"}.get(strategy)
        if label is None:
            raise ValueError(f"strategy: expected 'single', 'q' or 'random', got {strategy!r}")
        if validate and strategy != "single":
            label += " + G"
        return method_from_settings(label, strategy, validate, self.settings)


def paper_twin_system(
    kind: str = "handgun",
    quick: bool = False,
    verbose: bool = False,
    recipe: str | os.PathLike | None = None,
    protocol: str | os.PathLike = "twin-paper-protocol",
    cache: bool | str | os.PathLike | None = True,
    retrain: bool = False,
) -> PaperTwinSystem:
    """The twin detector of `twin_recipe(kind, quick, recipe)` and the paper's reference
    poses rendered for it (`paper_reference_poses`; a quick system renders the 10 poses of
    `QUICK_REFERENCE_GRID`), trained and rendered once, then read from the model cache (the
    detector is the file `twin_system` keeps), with the settings of `protocol`'s recipe.

    **Arguments:**

    - `kind`: "handgun" or "razor_blade".
    - `quick`: the recipe's quick variant (a much weaker detector, for demos and tests).
    - `verbose`: progress bars and the stages' times on standard error.
    - `recipe`: the detector's recipe, a name or a path (default `twin-<kind>`).
    - `protocol`: the recipe with the protocol's settings per threat (`[<kind>.plain]` and
      `[<kind>.G]`, as `method_from_settings` reads them).
    - `cache`: True for `twin_cache_dir()`, a folder, or False/None for no cache.
    - `retrain`: train and render even when the cache holds the files (and replace them).

    **Returns:** a `PaperTwinSystem`.
    """
    spec = twin_recipe(kind, quick, recipe)
    settings = load_recipe(protocol)
    if kind not in settings or not all(part in settings[kind] for part in ("plain", "G")):
        raise ValueError(
            f"protocol: {settings['path']} has no [{kind}.plain] and [{kind}.G] settings"
        )
    method_from_settings(kind, "q", True, settings[kind])  # its values checked now
    log = _log if verbose else _quiet
    rig = spec.make_rig()
    store = None if cache is False or cache is None else _Cache(kind, quick, recipe, cache, log)
    grid = _reference_grid(quick)
    t0 = time.time()
    model = references = None
    if store is not None and not retrain:
        model = store.read_model(spec.train)
        if model is not None:
            references = store.read(
                _references_path(store), lambda path: _load_references(path, grid)
            )
    if model is None:
        model = twin_detector(kind, quick, verbose, recipe)
        if store is not None:
            store.write(store.model, lambda path: save_model(path, model))
    if references is None:
        t1 = time.time()
        references = paper_reference_poses(
            kind, rig, model, float("inf"), **grid, threats=spec.reference_threats()
        )
        log(f"paper reference poses: {len(references)} renders in {time.time() - t1:.0f} s")
        if store is not None:
            store.write(
                _references_path(store), lambda path: _save_references(path, references, grid)
            )
    log(f"paper twin system: {time.time() - t0:.1f} s")
    return PaperTwinSystem(
        kind,
        rig,
        model,
        spec.detect,
        references,
        dict(settings[kind]),
        str(settings["path"]),
        paper_policy(),
    )


def _references_path(store: _Cache) -> pathlib.Path:
    return store.model.with_name(store.model.name.removesuffix(".npz") + ".paper-references.npz")


class LiveTwinBag:
    """A twin bag on the stage at `n_views` positions `0, step_deg, ...` (the paper's 180
    steps of 2 degrees), each view rendered, detected and its candidates' poses estimated
    the first time it is asked for (then kept): the recorded-sequence interface
    (`positions_deg`, `P`, `observe`) without recording the whole sequence first. The noise
    key of view i is the bag's key folded with i, as in `twin_bag_sequence`, so a view is the
    same image as that view of the recorded sequence.

    **Arguments:** `system` (a `PaperTwinSystem`), `seed` (the bag:
    `sim.make_bag(jax.random.key(seed), threat)`, procedural textures), `threat` (a threat of
    `sim.THREATS` or None), `n_views`, `step_deg`, `max_candidates` (kept per view),
    `verbose` (a line on standard error per view rendered), `family` (the threat is the
    member of its threat family of the bag's seed, `family_bag`).
    """

    def __init__(
        self,
        system: PaperTwinSystem,
        seed: int,
        threat: str | None,
        n_views: int = 180,
        step_deg: float = 2.0,
        max_candidates: int = 5,
        verbose: bool = False,
        family: bool = False,
    ):
        if threat is not None and threat not in sim.THREATS:
            raise ValueError(f"threat: expected one of {sim.THREATS} or None, got {threat!r}")
        if n_views < 1 or not step_deg > 0 or n_views * step_deg > 360.0 + 1e-9:
            raise ValueError(
                f"n_views, step_deg: expected n_views >= 1 and 0 < n_views * step_deg <= 360, "
                f"got {n_views} and {step_deg}"
            )
        self.system, self.seed, self.threat = system, int(seed), threat
        self.max_candidates = max_candidates
        self.bag = family_bag(self.seed, threat, family)
        self.positions_deg = step_deg * np.arange(n_views)
        self._gammas = np.deg2rad(self.positions_deg)
        self.P = np.stack([np.asarray(system.rig.projection(g)) for g in self._gammas])
        self._images: dict[int, np.ndarray] = {}
        self._views: dict[int, ViewRecord] = {}
        self._log = _log if verbose else _quiet

    def __len__(self) -> int:
        return self.positions_deg.size

    def image(self, i: int) -> np.ndarray:
        """The rendered view `i` (gray levels 0-255)."""
        if i not in self._images:
            key = jax.random.fold_in(jax.random.key(self.seed), i)
            self._images[i] = np.asarray(
                sim.render(self.bag, self.system.rig, self._gammas[i], key, quantize=True)
            )
        return self._images[i]

    def truth(self, i: int) -> np.ndarray | None:
        """The threat's box `(4,)` in view `i` (None in a threat-free bag)."""
        if self.threat is None:
            return None
        return np.asarray(sim.threat_box(self.bag, self.system.rig, self._gammas[i]), float)

    def true_state(self, i: int) -> str | None:
        """The threat's true pose state in view `i` (`paper_view_state`)."""
        if self.threat is None:
            return None
        return paper_view_state(self.bag, self.system.rig, float(self._gammas[i]))

    def record(self, i: int) -> ViewRecord:
        """View `i`'s detections, pose states and centres (computed once)."""
        if i not in self._views:
            t0 = time.time()
            s = self.system

            def pose(d, k):
                est, state = s.references.estimate(d.features_of(k))
                return state, est.distance

            self._views[i] = record_view(
                self.image(i),
                lambda image: detect(s.model, image, s.detect_config),
                pose,
                self.max_candidates,
            )
            self._log(
                f"view {i} at {self.positions_deg[i]:g} deg: rendered and detected in "
                f"{time.time() - t0:.1f} s, {self._views[i].scores.size} candidate(s)"
            )
        return self._views[i]

    def observe(
        self, i: int, center: str = "box", max_distance: float = float("inf")
    ) -> ViewDetections:
        """View `i` as the loop sees it (as `RecordedSequence.observe`)."""
        return self.record(i).seen(self.P[i], center, max_distance)

    def inspect(
        self, start: int, method: Method, rng: np.random.Generator | None = None
    ) -> PaperInspection:
        """One Fig. 2 inspection (`xrayjax.active.paper_inspect`) from position `start`
        with `method`'s settings and the system's policy."""
        return paper_inspect(
            self.positions_deg,
            lambda i: self.observe(i, method.center, method.max_distance),
            start,
            self.system.policy,
            method.loop,
            rng,
        )
