"""The active inspection loop (the paper's Fig. 2): detect in the current view, estimate the
pose state of the detection, rotate the stage by the action the Q matrix chooses, until the
target is seen in a good pose; then drop the detections without partners in the other views
(epipolar and trifocal constraints)."""

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from ._diagram import StateDiagram
from ._elimination import Consistency, multiview_consistency, pad_detections

STRATEGIES = ("single", "q", "random")


@dataclasses.dataclass(frozen=True)
class InspectionConfig:
    """Settings of `inspect`.

    - `strategy`: "single" (one view), "q" (the next view from the Q matrix) or "random"
      (a uniformly drawn allowed action).
    - `validate`: drop detections without multi-view partners (`multiview_consistency`)
      once two or more views hold detections (when only one view holds any, they stay,
      unconfirmed: the other views may show the object at a pose the detector misses).
    - `max_views`: most views taken.
    - `threshold`: smallest detection score kept.
    - `goal`: the state that ends the inspection (with `validate`, once `min_views` views
      hold detections; until then the smallest rotation is taken to get a second view).
    - `min_views`: views with detections needed before a validated stop.
    - `eps0`, `eps1`, `relative`: the epipolar and trifocal tolerances (eq. 5, eq. 6) for
      the detection box centres are `eps0 + relative * size` and `eps1 + relative * size`
      pixels, size being the square root of the box area (`multiview_consistency`): box
      centres stray from the projection of one 3D point in proportion to the box. The paper
      gives no values; the defaults are `PaperLoopConfig`'s principled placeholders (a few
      pixels for one correspondence, twice that for a transfer, no size term), not tuned on
      any data: a recipe chooses its own (e.g. `recipes/twin-handgun.toml`, `[inspection]`).
    - `max_per_view`: detections per view kept for validation (strongest first).
    - `nd_move`: the move after a view with no detection. "new" (the paper's Fig. 2:
      "arbitrarily, to a new position"): a stage angle drawn uniformly among those of the
      grid `gamma0 + k * new_step_deg` never taken; "policy": the Q matrix's (or a random)
      action of the state ND, like any other state.
    - `new_step_deg`: the grid of "new" positions, degrees (a divisor of 360).
    """

    strategy: str = "q"
    validate: bool = True
    max_views: int = 5
    threshold: float = 0.0
    goal: str = "GP"
    min_views: int = 2
    eps0: float = 10.0
    eps1: float = 20.0
    relative: float = 0.0
    max_per_view: int = 5
    nd_move: str = "new"
    new_step_deg: float = 10.0

    def __post_init__(self):
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy: expected one of {STRATEGIES}, got {self.strategy!r}")
        if self.nd_move not in ("new", "policy"):
            raise ValueError(f"nd_move: expected 'new' or 'policy', got {self.nd_move!r}")
        step = self.new_step_deg
        if not (
            isinstance(step, int | float)
            and math.isfinite(step)
            and 0 < step <= 180
            and abs(360.0 / step - round(360.0 / step)) < 1e-9
        ):
            raise ValueError(f"new_step_deg: expected a divisor of 360 in (0, 180], got {step!r}")
        for name in ("eps0", "eps1", "relative"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
        if self.max_views < 1:
            raise ValueError(f"max_views: expected >= 1, got {self.max_views}")
        if self.min_views < 1:
            raise ValueError(f"min_views: expected >= 1, got {self.min_views}")
        if self.max_per_view < 1:
            raise ValueError(f"max_per_view: expected >= 1, got {self.max_per_view}")


@dataclasses.dataclass(frozen=True)
class InspectionStep:
    """One view of an inspection: stage angle (degrees), projection matrix, the kept
    detections (boxes `(K, 4)`, scores `(K,)`), the pose state of the strongest one (ND when
    none), its pose-set distance, and the rotation chosen next (None for the last view)."""

    gamma_deg: float
    P: np.ndarray
    boxes: np.ndarray
    scores: np.ndarray
    state: str
    pose_distance: float
    action_deg: float | None


@dataclasses.dataclass(frozen=True)
class InspectionResult:
    """An inspection: its steps, which detections survived validation (`kept[v]`: `(K_v,)`
    booleans for step v), the final detections (boxes and scores of the last view that holds
    a kept detection; empty if none) and the verdict (a threat was found)."""

    steps: tuple[InspectionStep, ...]
    kept: tuple[np.ndarray, ...]
    final_view: int | None
    final_boxes: np.ndarray
    final_scores: np.ndarray
    consistency: Consistency | None

    @property
    def threat(self) -> bool:
        return self.final_boxes.shape[0] > 0

    def summary(self) -> str:
        """One line per step and the verdict."""
        lines = []
        for v, s in enumerate(self.steps):
            act = "stop" if s.action_deg is None else f"rotate {s.action_deg:+g} deg"
            kept = int(np.sum(self.kept[v]))
            best = f", best score {s.scores[0]:.2f}" if s.scores.size else ""
            lines.append(
                f"view {v + 1}: gamma {s.gamma_deg:7.1f} deg, {s.boxes.shape[0]} detections"
                f"{best} ({kept} kept), state {s.state}, {act}"
            )
        verdict = (
            f"THREAT: {self.final_boxes.shape[0]} detection(s) in view {self.final_view + 1}"
            if self.threat
            else "no threat found"
        )
        return "\n".join([*lines, verdict])


def _state_index(diagram: StateDiagram, state: str) -> int:
    return diagram.index(state) if state in diagram.states else diagram.index("ND")


def inspect(
    view: Callable[[float], tuple[Any, Any]],
    detector: Callable[[Any], tuple[np.ndarray, np.ndarray, Any]],
    pose: Callable[[Any], tuple[str, float]],
    diagram: StateDiagram,
    q: Any,
    gamma0_deg: float = 0.0,
    config: InspectionConfig = InspectionConfig(),
    rng: np.random.Generator | None = None,
) -> InspectionResult:
    """Run one active inspection.

    At each step the image of the current stage angle is taken, the detector applied (only
    scores >= `config.threshold` kept) and the pose state of the strongest detection
    estimated (ND without detections). The inspection stops after `config.max_views` views,
    after one view for the "single" strategy, or in the goal state (see `InspectionConfig`);
    otherwise the stage turns by the chosen action: argmax_a Q(state, a) ("q") or a random
    allowed action ("random"). After a view with no detection, with `config.nd_move` "new",
    the stage goes to an angle drawn among those of the grid never taken (the inspection
    stops when none is left). A view already taken is never taken again: the next best
    action that leads to a new angle is used. With `validate` and two or more views holding
    detections, only the detections with epipolar (two views) or trifocal (three or more
    views) partners are kept (`multiview_consistency`).

    **Arguments:**

    - `view`: `gamma_deg -> (image, P)`: the image at a stage angle and its `(3, 4)`
      projection matrix (e.g. `twin_view`).
    - `detector`: `image -> (boxes (K, 4), scores (K,), handle)`, strongest first; `handle`
      is passed to `pose` for the strongest detection.
    - `pose`: `handle -> (state, distance)`, the pose state of the strongest detection
      (eq. 1, e.g. `ReferencePoses.estimate`).
    - `diagram`, `q`: the state diagram and its learned `(S, A)` Q matrix.
    - `gamma0_deg`: the first stage angle.
    - `config`: an `InspectionConfig`.
    - `rng`: NumPy generator for the "random" strategy and the "new" positions.

    **Returns:** an `InspectionResult`.
    """
    q = np.asarray(q)
    if q.shape != (len(diagram.states), len(diagram.actions_deg)):
        raise ValueError(
            f"q: expected shape {(len(diagram.states), len(diagram.actions_deg))} "
            f"(states, actions of the diagram), got {q.shape}"
        )
    if not math.isfinite(gamma0_deg):
        raise ValueError(f"gamma0_deg: expected a finite angle, got {gamma0_deg}")
    rng = np.random.default_rng(0) if rng is None else rng
    allowed = np.asarray(diagram.allowed)
    actions = np.asarray(diagram.actions_deg)
    smallest = int(np.argmin(np.abs(actions)))
    steps: list[InspectionStep] = []
    seen: set[float] = set()
    gamma = float(gamma0_deg)
    for t in range(config.max_views):
        image, P = view(gamma)
        boxes, scores, handle = detector(image)
        boxes = np.asarray(boxes, float).reshape(-1, 4)
        scores = np.asarray(scores, float).reshape(-1)
        keep = scores >= config.threshold
        boxes, scores = boxes[keep][: config.max_per_view], scores[keep][: config.max_per_view]
        if boxes.shape[0]:
            state, distance = pose(handle)
        else:
            state, distance = "ND", math.inf
        seen.add(round(gamma % 360.0, 6))
        with_detections = sum(s.boxes.shape[0] > 0 for s in steps) + (boxes.shape[0] > 0)
        at_goal = state == config.goal
        done = (
            config.strategy == "single"
            or t == config.max_views - 1
            or (at_goal and (not config.validate or with_detections >= config.min_views))
        )
        action = None
        if not done and config.nd_move == "new" and not boxes.shape[0]:
            grid = gamma0_deg + config.new_step_deg * np.arange(round(360.0 / config.new_step_deg))
            unseen = [g for g in grid if round(g % 360.0, 6) not in seen]
            if unseen:
                target = float(unseen[int(rng.integers(len(unseen)))])
                action = (target - gamma + 180.0) % 360.0 - 180.0
            else:
                done = True
        elif not done:
            s = _state_index(diagram, state)
            if at_goal:
                order = [smallest]
            elif config.strategy == "q":
                masked = np.where(allowed[s], q[s], -np.inf)
                order = list(np.argsort(-masked, kind="stable"))
                order = [a for a in order if allowed[s, a]]
            else:
                order = list(rng.permutation(np.nonzero(allowed[s])[0]))
            new = [a for a in order if round((gamma + actions[a]) % 360.0, 6) not in seen]
            action = float(actions[(new or order)[0]])
        steps.append(
            InspectionStep(gamma, np.asarray(P, float), boxes, scores, state, distance, action)
        )
        if done:
            break
        gamma = gamma + action
    return _validate(steps, config)


def _validate(steps: list[InspectionStep], config: InspectionConfig) -> InspectionResult:
    kept = [np.ones(s.boxes.shape[0], bool) for s in steps]
    consistency = None
    views = [v for v, s in enumerate(steps) if s.boxes.shape[0]]
    if config.validate and len(views) >= 2:
        centers = [0.5 * (steps[v].boxes[:, :2] + steps[v].boxes[:, 2:]) for v in views]
        xs, valid = pad_detections(centers, n=config.max_per_view)
        Ps = np.stack([steps[v].P for v in views])
        sizes = [
            np.sqrt(np.prod(steps[v].boxes[:, 2:] - steps[v].boxes[:, :2], axis=1)) for v in views
        ]
        sizes = np.stack([np.pad(z, (0, config.max_per_view - z.size)) for z in sizes])
        consistency = multiview_consistency(
            Ps, xs, valid, config.eps0, config.eps1, sizes, config.relative
        )
        keep = np.asarray(consistency.keep)
        for row, v in enumerate(views):
            kept[v] = keep[row, : steps[v].boxes.shape[0]]
    final = [v for v in range(len(steps)) if kept[v].any()]
    if not final:
        return InspectionResult(
            tuple(steps), tuple(kept), None, np.zeros((0, 4)), np.zeros(0), consistency
        )
    v = final[-1]
    return InspectionResult(
        tuple(steps),
        tuple(kept),
        v,
        steps[v].boxes[kept[v]],
        steps[v].scores[kept[v]],
        consistency,
    )
