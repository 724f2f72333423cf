"""The paper's inspection loop (Fig. 2) over a set of recorded stage positions.

Each view is observed once (the caller caches its detections), so every strategy can be
replayed from the same start on the same detections. A detection in the good pose GP ends
the inspection; a detection in another state turns the stage by that state's next best view
(a C move, at most `c_max`); no detection turns it to a new position (a D move, at most
`d_max`). With the geometric constraints G (eq. 5, eq. 6) the candidates that correspond
across views decide which one is tracked, and those that do not are dropped as false alarms.
"""

import dataclasses
import math
import operator
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, NamedTuple, SupportsIndex

import jax
import jax.numpy as jnp
import numpy as np

from xrayjax import geometry as xg

_STRATEGIES = ("single", "q", "random")
_ND_MOVES = ("new", "spread", "policy")


class ViewDetections(NamedTuple):
    """The detections of one recorded view, candidates strongest first.

    - `P`: `(3, 4)` projection matrix of the view.
    - `boxes`: `(K, 4)` boxes `(x1, y1, x2, y2)` in pixels.
    - `scores`: `(K,)` detection scores.
    - `centers`: `(K, 2)` centre of mass `m = (x, y)` of each detection, the point the
      epipolar (d0, eq. 5) and trifocal (d1, eq. 6) constraints use.
    - `states`: `K` pose states ("GP", "D1", ..., or "ND" when no pose was accepted, eq. 1).
    """

    P: np.ndarray
    boxes: np.ndarray
    scores: np.ndarray
    centers: np.ndarray
    states: tuple[str, ...]


@dataclasses.dataclass(frozen=True)
class PaperLoopConfig:
    """Settings of `paper_inspect`.

    - `strategy`: "single" (one view), "q" (the next best view of the detection's state from
      a learned policy) or "random" (R-active: a rotation drawn from `random_rotations`).
    - `validate`: G, the epipolar (eq. 5) and trifocal (eq. 6) constraints, which choose the
      tracked candidate and drop false alarms (see `paper_inspect`).
    - `c_max`: most C moves (after a detection not in GP); the paper's C_max = 4.
    - `d_max`: most D moves (after no detection); the paper's D_max = 3.
    - `threshold`: smallest detection score kept.
    - `max_per_view`: candidates of a view considered (the strongest ones).
    - `eps0`: d0 tolerance in pixels (eq. 5); `eps1`: d1 tolerance in pixels (eq. 6). The
      paper gives no values. The defaults are principled placeholders, not tuned on any data:
      a few pixels of localisation error of a detection's centre of mass for one
      correspondence, about twice that for a transfer through two of them. A recipe chooses
      its own for its detector and its images.
    - `random_rotations`: the rotations (degrees) R-active draws from, Table 2's distinct
      rotations by default.
    - `nd_move`: the D move. "new": a position drawn uniformly among those never seen (Fig. 2:
      "arbitrarily, to a new position"), for every strategy; "spread": the unseen position
      farthest, modulo 180 degrees, from every position seen (`spread_position`), for every
      strategy (our choice: a view and the view half a turn away project the bag along the
      same lines); "policy": the rotation of the state ND (`policy["ND"]` for "q", a random
      rotation for "random").
    """

    strategy: str = "q"
    validate: bool = False
    c_max: int = 4
    d_max: int = 3
    threshold: float = 0.0
    max_per_view: int = 5
    eps0: float = 10.0
    eps1: float = 20.0
    random_rotations: tuple[float, ...] = (-60.0, -30.0, 30.0, 60.0)
    nd_move: str = "new"

    def __post_init__(self):
        if self.strategy not in _STRATEGIES:
            raise ValueError(f"strategy: expected one of {_STRATEGIES}, got {self.strategy!r}")
        if not isinstance(self.validate, bool | np.bool_):
            raise ValueError(f"validate: expected a bool, got {self.validate!r}")
        for name in ("c_max", "d_max"):
            value = getattr(self, name)
            if not _is_int(value) or value < 0:
                raise ValueError(f"{name}: expected an integer >= 0, got {value!r}")
        if not _is_int(self.max_per_view) or self.max_per_view < 1:
            raise ValueError(f"max_per_view: expected an integer >= 1, got {self.max_per_view!r}")
        if not _is_real(self.threshold) or math.isnan(self.threshold):
            raise ValueError(f"threshold: expected a score (not NaN), got {self.threshold!r}")
        for name in ("eps0", "eps1"):
            value = getattr(self, name)
            if not (_is_real(value) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a positive tolerance in pixels, got {value!r}")
        rotations = self.random_rotations
        if (
            not isinstance(rotations, tuple)
            or not rotations
            or not all(_is_real(a) and math.isfinite(a) for a in rotations)
        ):
            raise ValueError(
                f"random_rotations: expected a non-empty tuple of finite angles in degrees, "
                f"got {rotations!r}"
            )
        if self.nd_move not in _ND_MOVES:
            raise ValueError(f"nd_move: expected one of {_ND_MOVES}, got {self.nd_move!r}")


@dataclasses.dataclass(frozen=True)
class PaperStep:
    """One view of a `paper_inspect` run.

    - `index`, `gamma_deg`: the recorded position and its stage angle (degrees).
    - `boxes` `(K, 4)`, `scores` `(K,)`, `centers` `(K, 2)`, `states` (K): the candidates
      kept (scores >= threshold, the `max_per_view` strongest), strongest first.
    - `tracked`: the candidate tracked at this view (an index into them), -1 when none.
    - `state`: the tracked candidate's pose state, "ND" when none.
    - `move`: "C" (after a detection), "D" (after none), None for the last view.
    - `action_deg`: the rotation commanded (degrees), None for the last view; for a D move
      to a drawn position, the signed rotation to it in [-180, 180).
    - `dropped`: `(K,)` the candidates G dropped (at this view or later: a tracked candidate
      found to have no correspondence is dropped as a false alarm but stays `tracked`, as it
      chose the move).
    - `d0`, `d1`: `(K,)` each candidate's epipolar distance to the track's last entry (eq. 5)
      and its distance to the trifocal transfer of the last two (eq. 6), pixels; NaN where
      not computed (without G, or with fewer track entries).
    """

    index: int
    gamma_deg: float
    boxes: np.ndarray
    scores: np.ndarray
    centers: np.ndarray
    states: tuple[str, ...]
    tracked: int
    state: str
    move: str | None
    action_deg: float | None
    dropped: np.ndarray
    d0: np.ndarray
    d1: np.ndarray


@dataclasses.dataclass(frozen=True)
class PaperInspection:
    """A `paper_inspect` run: its steps, the final detection (the step holding it, its box
    `(4,)` and score; None when the inspection ends with no detection) and why it stopped:
    "GP", "single", "c_max", "d_max" or "no_new_position"."""

    steps: tuple[PaperStep, ...]
    final_step: int | None
    final_box: np.ndarray | None
    final_score: float | None
    stop: str

    @property
    def n_views(self) -> int:
        return len(self.steps)

    @property
    def threat(self) -> bool:
        """Whether the inspection ends with a detection."""
        return self.final_step is not None

    def summary(self) -> str:
        """One line per step, then the verdict."""
        lines = []
        for t, s in enumerate(self.steps):
            k = s.scores.size
            best = f", best {s.scores[0]:.3g}" if k else ""
            dropped = int(np.sum(s.dropped))
            dropped = f", {dropped} dropped" if dropped else ""
            tracked = f"tracked {s.tracked} ({s.state})" if s.tracked >= 0 else "no detection"
            move = "stop" if s.move is None else f"{s.move} move {s.action_deg:+g} deg"
            lines.append(
                f"step {t + 1}: position {s.index} ({s.gamma_deg:g} deg), {k} candidate(s)"
                f"{best}{dropped}, {tracked}, {move}"
            )
        if self.threat:
            verdict = (
                f"stop {self.stop}: THREAT in step {self.final_step + 1} "
                f"(score {self.final_score:.3g})"
            )
        else:
            verdict = f"stop {self.stop}: no threat found"
        return "\n".join([*lines, verdict])


def _is_int(x: Any) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool | np.bool_)


def _is_real(x: Any) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(
        x, bool | np.bool_
    )


def _circular(delta):
    """Angles (degrees) wrapped into [-180, 180)."""
    return (np.asarray(delta, float) + 180.0) % 360.0 - 180.0


def spread_position(positions_deg: Any, seen: Iterable[int], current: int) -> int | None:
    """The unseen position farthest from the seen ones modulo 180 degrees (the D move of
    nd_move "spread"): the index i not in `seen` that maximises
    `min_s min(|g_i - g_s| mod 180, 180 - |g_i - g_s| mod 180)`; a tie goes to the smaller
    turn from position `current`, then to the positive turn, then to the lower index. None
    when every position is seen.

    From one seen view at g this is g + 90; with g and g + 90 seen, g + 135 (or g + 45,
    whichever turn is positive), and so on: each D move halves the largest unseen gap of
    the half turn."""
    positions = np.asarray(positions_deg, float)
    seen_idx = np.asarray(sorted({int(i) for i in seen}), int)
    unseen = np.setdiff1d(np.arange(positions.size), seen_idx)
    if unseen.size == 0:
        return None
    if seen_idx.size == 0:
        return int(unseen[0])
    half = np.abs(positions[unseen, None] - positions[None, seen_idx]) % 180.0
    gap = np.round(np.min(np.minimum(half, 180.0 - half), axis=1), 9)
    turn = np.round(_circular(positions[unseen] - positions[int(current)]), 9)
    order = np.lexsort((unseen, turn < 0, np.abs(turn), -gap))
    return int(unseen[order[0]])


def _nearest(positions: np.ndarray, current: float, target: float) -> int:
    """The recorded position nearest to `target` modulo 360; a tie goes to the one nearer
    the current angle, then to the lower index."""
    distance = np.round(np.abs(_circular(positions - target)), 9)
    turn = np.round(np.abs(_circular(positions - current)), 9)
    return int(np.lexsort((np.arange(positions.size), turn, distance))[0])


# The centres come from `_check_view` (finite on the host), so the points' finiteness
# checks are left out of these per-step calls (`check=False`).
@jax.jit
def _epipolar_distances(P_a, P_b, m_a, ms_b):
    """eq. 5: distances in view b of `ms_b` `(N, 2)` to the epipolar line of `m_a`."""
    F = xg.fundamental_from_projections(P_a, P_b)
    d0 = jax.vmap(lambda m_b: xg.epipolar_distance(F, m_a, m_b, check=False))
    return d0(ms_b)


@jax.jit
def _transfer_distances(P_a, P_b, P_c, m_a, m_b, ms_c):
    """eq. 6: distances in view c of `ms_c` `(N, 2)` to the transfer of `(m_a, m_b)`."""
    T = xg.trifocal_from_projections(P_a, P_b, P_c)
    x = xg.transfer_point(T, m_a, m_b, check=False)
    return jnp.sqrt(jnp.sum((ms_c - x[None, :]) ** 2, axis=-1))


_MEMO: dict[tuple, np.ndarray] = {}
_MEMO_SIZE = 200_000


def _memo(function, *arrays) -> np.ndarray:
    """`function(*arrays)` as a NumPy array, remembered by the arrays' values: replays of
    recorded sequences meet the same pairs and triples of views again and again, and one
    jitted call costs far more than a lookup."""
    arrays = tuple(np.ascontiguousarray(a, dtype=float) for a in arrays)
    key = (function.__name__, *(a.tobytes() for a in arrays))
    out = _MEMO.get(key)
    if out is None:
        if len(_MEMO) >= _MEMO_SIZE:
            _MEMO.clear()
        out = _MEMO[key] = np.asarray(function(*arrays))
    return out


def _padded(ms: np.ndarray, n: int) -> np.ndarray:
    # A fixed number of rows keeps the jitted distances from recompiling per view.
    out = np.zeros((n, 2))
    out[: ms.shape[0]] = ms
    return out


def _check_positions(positions_deg: Any) -> np.ndarray:
    try:
        positions = np.asarray(positions_deg, dtype=float)
    except (TypeError, ValueError) as error:
        raise ValueError(f"positions_deg: expected angles in degrees ({error})") from None
    if positions.ndim != 1 or positions.size < 1:
        raise ValueError(
            f"positions_deg: expected a non-empty (N,) array, got shape {positions.shape}"
        )
    if not np.all(np.isfinite(positions)):
        raise ValueError("positions_deg: expected finite angles")
    if np.any(positions < 0.0) or np.any(positions >= 360.0):
        raise ValueError("positions_deg: expected angles within [0, 360) degrees")
    if np.any(np.diff(positions) <= 0.0):
        raise ValueError("positions_deg: expected strictly increasing angles")
    return positions


def _check_rotations(rotations: Any, where: str) -> tuple[float, ...]:
    try:
        if isinstance(rotations, str):
            raise TypeError
        out = tuple(float(a) for a in rotations)
    except (TypeError, ValueError):
        raise ValueError(
            f"{where}: expected a sequence of rotations in degrees, got {rotations!r}"
        ) from None
    if not out or not all(math.isfinite(a) for a in out):
        raise ValueError(f"{where}: expected a non-empty sequence of finite rotations, got {out}")
    return out


def _check_policy(policy: Any, config: PaperLoopConfig) -> dict[str, tuple[float, ...]]:
    if config.strategy != "q" and policy is None:
        return {}
    if not isinstance(policy, Mapping):
        raise ValueError(
            f"policy: expected a mapping state -> rotations in degrees, got {type(policy).__name__}"
        )
    out = {}
    for state, rotations in policy.items():
        if not isinstance(state, str):
            raise ValueError(f"policy: expected state names, got the key {state!r}")
        out[state] = _check_rotations(rotations, f"policy[{state!r}]")
    if config.strategy == "q" and config.nd_move == "policy" and "ND" not in out:
        raise ValueError('policy: missing the state "ND", needed for D moves (nd_move "policy")')
    return out


def _check_view(view: Any, index: int, config: PaperLoopConfig) -> ViewDetections:
    """The view's candidates as float arrays, strongest first (a stable sort), kept at
    scores >= threshold, at most `max_per_view` of them."""
    where = f"observe: view {index}"
    try:
        P, boxes, scores, centers, states = (
            view.P,
            view.boxes,
            view.scores,
            view.centers,
            view.states,
        )
    except AttributeError:
        raise ValueError(f"{where}: expected a ViewDetections, got {type(view).__name__}") from None
    P = np.asarray(P, dtype=float)
    boxes, scores, centers = (np.asarray(a, dtype=float) for a in (boxes, scores, centers))
    if P.shape != (3, 4) or not np.all(np.isfinite(P)):
        raise ValueError(f"{where}: expected a finite (3, 4) P, got shape {P.shape}")
    if scores.ndim != 1:
        raise ValueError(f"{where}: expected scores of shape (K,), got {scores.shape}")
    k = scores.size
    boxes = boxes.reshape(0, 4) if boxes.size == 0 else boxes
    centers = centers.reshape(0, 2) if centers.size == 0 else centers
    if boxes.shape != (k, 4):
        raise ValueError(f"{where}: expected boxes of shape ({k}, 4), got {boxes.shape}")
    if centers.shape != (k, 2):
        raise ValueError(f"{where}: expected centers of shape ({k}, 2), got {centers.shape}")
    if isinstance(states, str) or len(states) != k or not all(isinstance(s, str) for s in states):
        raise ValueError(f"{where}: expected {k} pose states (str), got {states!r}")
    if not (np.all(np.isfinite(scores)) and np.all(np.isfinite(centers))):
        raise ValueError(f"{where}: expected finite scores and centers")
    order = np.argsort(-scores, kind="stable")
    order = order[scores[order] >= config.threshold][: config.max_per_view]
    return ViewDetections(
        P, boxes[order], scores[order], centers[order], tuple(str(states[i]) for i in order)
    )


@dataclasses.dataclass
class _Record:
    index: int
    view: ViewDetections
    tracked: int
    dropped: np.ndarray
    d0: np.ndarray
    d1: np.ndarray
    move: str | None = None
    action_deg: float | None = None


def _track(records: list[_Record], track: list[tuple[int, int]], config: PaperLoopConfig):
    """G at the newest record: sets its tracked candidate, dropped mask and distances, and
    updates the track (a list of (step, candidate))."""
    t, new = len(records) - 1, records[-1]
    view = new.view
    if not track:
        track.append((t, 0))
        new.tracked = 0
        return
    n = config.max_per_view
    s_last, c_last = track[-1]
    last = records[s_last].view
    ms = _padded(view.centers, n)
    k = view.scores.size
    d0 = _memo(_epipolar_distances, last.P, view.P, last.centers[c_last], ms)[:k]
    new.d0 = d0
    ok = d0 < config.eps0
    if len(track) >= 2:
        s_prev, c_prev = track[-2]
        prev = records[s_prev].view
        d1 = _memo(
            _transfer_distances,
            prev.P,
            last.P,
            view.P,
            prev.centers[c_prev],
            last.centers[c_last],
            ms,
        )
        new.d1 = d1[:k]
        ok &= new.d1 < config.eps1
    if ok.any():
        j = int(np.argmax(ok))
        track.append((t, j))
        new.tracked = j
        new.dropped = np.arange(k) != j
    elif len(track) == 1:
        records[s_last].dropped[c_last] = True  # a false alarm: no correspondence
        track[:] = [(t, 0)]
        new.tracked = 0
    else:
        new.dropped = np.ones(k, bool)
        new.tracked = -1


def paper_inspect(
    positions_deg: Any,
    observe: Callable[[int], ViewDetections],
    start: SupportsIndex,
    policy: Mapping[str, Any] | None,
    config: PaperLoopConfig = PaperLoopConfig(),
    rng: np.random.Generator | None = None,
) -> PaperInspection:
    """Run the paper's inspection loop (Fig. 2) over recorded stage positions.

    At each view the candidates are those with scores >= `config.threshold`, the
    `config.max_per_view` strongest, and one of them is tracked (below); its pose state
    decides the next move:

    - strategy "single": one view (stop "single").
    - a tracked candidate in GP: stop ("GP").
    - a tracked candidate in another state: a C move, the rotation of that state (the
      policy's for "q", a random one for "random"); when `c_max` C moves are used, stop
      ("c_max"). A candidate in state "ND" (detected, no pose accepted) is a detection
      too: its C move under "q" is `policy["ND"]` (our choice).
    - no tracked candidate (none above the threshold, or G dropped them all): a D move to a
      new position (`config.nd_move`); when `d_max` D moves are used, stop ("d_max").

    The C and D moves are counted over the whole inspection (neither count is reset: our
    choice). A rotation `a` from the angle `g` goes to the recorded position nearest to
    `g + a` modulo 360 (a tie goes to the one nearer `g`, then the lower index: our choice).
    A position already seen is never taken again: "q" tries the policy's rotations of the
    state in order, "random" the rotations of `config.random_rotations` in a random order
    (`rng.permutation`), and each takes the first one that leads to an unseen position; a D
    move with nd_move "new" draws one uniformly among the unseen positions (`rng.choice`);
    with nd_move "spread" it takes `spread_position`.
    When no move leads to an unseen position, the loop stops ("no_new_position").

    Tracking. Without G the tracked candidate is the strongest of the view. With G
    (`config.validate`, PAPER.md point 6; the precise rule is ours) a track of (step,
    candidate) entries is kept:

    - empty track: the strongest candidate starts it (unconfirmed).
    - one entry: the candidates with d0 < eps0 (eq. 5: distance to the epipolar line of the
      entry's centre, `F = fundamental_from_projections(P_entry, P_view)`) correspond; the
      strongest of them is tracked (the track is confirmed) and the others are dropped. If
      none corresponds, the entry is dropped as a false alarm and the strongest candidate
      starts a new track (unconfirmed).
    - two or more entries: a candidate corresponds when d0 to the last entry < eps0 and
      d1 < eps1 (eq. 6: distance to the point transferred from the last two entries by the
      trifocal tensor of their views and this one); the strongest is tracked and the others
      dropped. If none corresponds, all are dropped and the view counts as no detection.
    - at the end, if two or more views held candidates (above the threshold) and the track
      has a single entry (never confirmed), it is dropped too.

    The final detection is the last track entry (with G) or the strongest candidate of the
    last view that holds one (without G); none when there is none.

    **Arguments:**

    - `positions_deg`: `(N,)` recorded stage angles in degrees, strictly increasing within
      [0, 360) (e.g. 0, 2, ..., 358).
    - `observe`: `i -> ViewDetections` of position i (called once per view taken; caching
      is the caller's). Candidates are sorted strongest first here (a stable sort).
    - `start`: index of the first view.
    - `policy`: state -> rotations in degrees in order of preference (the first is the next
      best view, the rest fall-backs when it leads to a position already seen); used by "q"
      and, for the state ND, by D moves with nd_move "policy". May be None for "single" and
      "random".
    - `config`: a `PaperLoopConfig`.
    - `rng`: NumPy generator for the random draws (default `np.random.default_rng(0)`).

    **Returns:** a `PaperInspection`.
    """
    positions = _check_positions(positions_deg)
    n = positions.size
    try:
        start = operator.index(start)
    except TypeError:
        raise ValueError(f"start: expected an integer index, got {start!r}") from None
    if not 0 <= start < n:
        raise ValueError(f"start: expected an index in [0, {n}), got {start}")
    if not isinstance(config, PaperLoopConfig):
        raise ValueError(f"config: expected a PaperLoopConfig, got {type(config).__name__}")
    policy = _check_policy(policy, config)
    rng = np.random.default_rng(0) if rng is None else rng

    def rotate(rotations: Sequence[float], current: float) -> tuple[int | None, float | None]:
        for a in rotations:
            j = _nearest(positions, current, current + a)
            if j not in seen:
                return j, float(a)
        return None, None

    def rotations_of(state: str) -> tuple[float, ...]:
        if config.strategy == "random":
            order = rng.permutation(len(config.random_rotations))
            return tuple(config.random_rotations[i] for i in order)
        if state not in policy:
            raise ValueError(f"policy: no rotations for the state {state!r}")
        return policy[state]

    records: list[_Record] = []
    track: list[tuple[int, int]] = []
    seen: set[int] = set()
    c_moves = d_moves = 0
    index = start
    while True:
        seen.add(index)
        view = _check_view(observe(index), index, config)
        k = view.scores.size
        nan = np.full(k, np.nan)
        record = _Record(index, view, -1, np.zeros(k, bool), nan, nan.copy())
        records.append(record)
        if k:
            if config.validate:
                _track(records, track, config)
            else:
                record.tracked = 0
        state = view.states[record.tracked] if record.tracked >= 0 else "ND"
        gamma = float(positions[index])
        stop, target, move, action = None, None, None, None
        if config.strategy == "single":
            stop = "single"
        elif record.tracked >= 0 and state == "GP":
            stop = "GP"
        elif record.tracked >= 0:
            if c_moves == config.c_max:
                stop = "c_max"
            else:
                target, action = rotate(rotations_of(state), gamma)
                move = "C"
        elif d_moves == config.d_max:
            stop = "d_max"
        else:
            move = "D"
            if config.nd_move == "policy":
                target, action = rotate(rotations_of("ND"), gamma)
            elif config.nd_move == "spread":
                target = spread_position(positions, seen, index)
                if target is not None:
                    action = float(_circular(positions[target] - gamma))
            else:
                unseen = np.setdiff1d(np.arange(n), np.fromiter(seen, int))
                if unseen.size:
                    target = int(rng.choice(unseen))
                    action = float(_circular(positions[target] - gamma))
        if stop is None and target is None:
            stop = "no_new_position"
        if stop is not None:
            break
        record.move, record.action_deg = move, action
        c_moves += move == "C"
        d_moves += move == "D"
        index = target

    if config.validate:
        if len(track) == 1 and sum(r.view.scores.size > 0 for r in records) >= 2:
            s, c = track.pop()
            records[s].dropped[c] = True  # never confirmed
        final = track[-1] if track else None
    else:
        held = [t for t, r in enumerate(records) if r.view.scores.size]
        final = (held[-1], 0) if held else None

    steps = tuple(
        PaperStep(
            index=r.index,
            gamma_deg=float(positions[r.index]),
            boxes=r.view.boxes,
            scores=r.view.scores,
            centers=r.view.centers,
            states=r.view.states,
            tracked=r.tracked,
            state=r.view.states[r.tracked] if r.tracked >= 0 else "ND",
            move=r.move,
            action_deg=r.action_deg,
            dropped=r.dropped.copy(),
            d0=r.d0,
            d1=r.d1,
        )
        for r in records
    )
    if final is None:
        return PaperInspection(steps, None, None, None, stop)
    s, c = final
    return PaperInspection(steps, s, steps[s].boxes[c].copy(), float(steps[s].scores[c]), stop)
