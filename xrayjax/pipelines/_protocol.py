"""The recorded-sequence protocol of the paper's sec. 4: every view of every recorded sequence
starts one inspection (the Fig. 2 loop, `xrayjax.active.paper_inspect`), each inspection's
final detection is scored against its view's ground truth by a_o (eq. 7), and Pr, Re, F1
(eq. 8) are computed over all inspections, with bootstrap intervals over bags and starts."""

import dataclasses
import time
from collections.abc import Mapping, Sequence

import jax
import numpy as np

from xrayjax.active import (
    PaperInspection,
    PaperLoopConfig,
    paper_inspect,
    paper_q,
    paper_rotations_ranked,
)
from xrayjax.evaluation import iou

from ._sequences import CENTERS, RecordedSequence

THETAS = (0.3, 0.4, 0.5)
"""The paper's overlap thresholds (0.3 is its headline)."""


@dataclasses.dataclass(frozen=True)
class Method:
    """One row of the paper's Tables 3 and 4: a label, the loop's settings, the centre of
    mass m used by the constraints (`CENTERS`) and the pose distance cut of eq. 1 (a pose
    farther than it from every reference is not accepted: state ND)."""

    label: str
    loop: PaperLoopConfig
    center: str = "box"
    max_distance: float = float("inf")

    def __post_init__(self):
        if self.center not in CENTERS:
            raise ValueError(f"center: expected one of {CENTERS}, got {self.center!r}")
        if not self.max_distance >= 0:
            raise ValueError(f"max_distance: expected a distance >= 0, got {self.max_distance}")


def paper_policy() -> dict[str, list[float]]:
    """Per state, the stage rotations of the recomputed Table 1 in decreasing Q order (Table
    2's first, then the fallbacks for a position already seen), as `paper_inspect` takes them."""
    ranked = paper_rotations_ranked(paper_q())
    return {s: [float(r) for r, _ in moves] for s, moves in ranked.items()}


def method_from_settings(
    label: str, strategy: str, validate: bool, settings: Mapping[str, Mapping]
) -> Method:
    """A `Method` from a recipe's per-threat settings: `settings["plain"]` (score_threshold,
    pose_max_distance, and optionally nd_move) for the rows without G, `settings["G"]` (the
    same and eps0, eps1, center) for the rows with G (e.g. recipes/twin-paper-protocol.toml).
    A table without nd_move takes `PaperLoopConfig`'s."""
    s = settings["G" if validate else "plain"]
    loop = PaperLoopConfig(
        strategy=strategy,
        validate=validate,
        threshold=float(s["score_threshold"]),
        eps0=float(settings["G"]["eps0"]),
        eps1=float(settings["G"]["eps1"]),
        nd_move=s.get("nd_move", PaperLoopConfig.nd_move),
    )
    return Method(label, loop, settings["G"]["center"], float(s["pose_max_distance"]))


@dataclasses.dataclass(frozen=True)
class Replay:
    """The inspections of one method: `inspections[b][j]` started at view `starts[b][j]` of
    sequence b; `seconds` of loop time in all (detection is cached, not counted)."""

    method: Method
    starts: tuple[tuple[int, ...], ...]
    inspections: tuple[tuple[PaperInspection, ...], ...]
    seconds: float


def replay(
    sequences: Sequence[RecordedSequence],
    method: Method,
    policy: Mapping[str, Sequence[float]],
    starts: Sequence[Sequence[int]] | None = None,
    seed: int = 0,
    progress: bool = True,
) -> Replay:
    """Run `method` from every start (default: every view) of every sequence, on the
    sequences' cached detections. The random generator of the inspection of sequence b from
    view i is seeded with (seed, b, i), so a replay is reproducible and independent of the
    order and subset of starts."""
    from tqdm import tqdm

    if starts is None:
        starts = [range(len(s)) for s in sequences]
    if len(starts) != len(sequences):
        raise ValueError(
            f"starts: expected one list per sequence ({len(sequences)}), got {len(starts)}"
        )
    t0 = time.perf_counter()
    out = []
    total = sum(len(s) for s in starts)
    bar = tqdm(total=total, desc=method.label, unit="inspection", disable=not progress)
    for b, (seq, seq_starts) in enumerate(zip(sequences, starts, strict=True)):
        observe = lambda i, seq=seq: seq.observe(i, method.center, method.max_distance)
        row = []
        for i in seq_starts:
            rng = np.random.default_rng([seed, b, int(i)])
            row.append(paper_inspect(seq.positions_deg, observe, int(i), policy, method.loop, rng))
            bar.update()
        out.append(tuple(row))
    bar.close()
    return Replay(
        method,
        tuple(tuple(int(i) for i in s) for s in starts),
        tuple(out),
        time.perf_counter() - t0,
    )


@dataclasses.dataclass(frozen=True)
class Outcomes:
    """Per inspection (sequence b, start j; `(B, S)` arrays, padded with `valid` False):
    whether the sequence holds a threat, whether the inspection ended with a detection, the
    overlap a_o of that detection with its view's ground truth (0 without a threat), and
    the views taken."""

    threat: np.ndarray
    detected: np.ndarray
    overlap: np.ndarray
    views: np.ndarray
    valid: np.ndarray


def outcomes(sequences: Sequence[RecordedSequence], result: Replay) -> Outcomes:
    """The `Outcomes` of a replay."""
    b = len(sequences)
    s = max((len(r) for r in result.inspections), default=0)
    threat = np.zeros((b, s), bool)
    detected = np.zeros((b, s), bool)
    overlap = np.zeros((b, s))
    views = np.zeros((b, s), int)
    valid = np.zeros((b, s), bool)
    where, boxes, truths = [], [], []
    for i, (seq, row) in enumerate(zip(sequences, result.inspections, strict=True)):
        for j, ins in enumerate(row):
            valid[i, j] = True
            threat[i, j] = seq.truth is not None
            views[i, j] = ins.n_views
            if ins.final_step is None:
                continue
            detected[i, j] = True
            if seq.truth is not None:
                where.append((i, j))
                boxes.append(np.asarray(ins.final_box, float))
                truths.append(seq.truth[ins.steps[ins.final_step].index])
    if where:  # one vectorised call of eq. 7 for all final detections
        a_o = np.asarray(jax.vmap(iou)(np.stack(boxes), np.stack(truths)))
        rows, cols = np.asarray(where).T
        overlap[rows, cols] = a_o
    return Outcomes(threat, detected, overlap, views, valid)


def prf(o: Outcomes, theta: float = 0.3) -> dict[str, int | float]:
    """Eq. 8 over the inspections of sequences with a threat: TP (final detection with
    a_o > theta), FP (a final detection that is not a TP), N_p (inspections), Pr, Re, F1;
    over the threat-free sequences' inspections, the false alarms per inspection
    (`false_alarms`, of `fp_free` in all); and `f1_all`, F1 with those counted as FP too."""
    w = o.valid & o.threat
    tp = int(np.sum(w & o.detected & (o.overlap > theta)))
    fp = int(np.sum(w & o.detected)) - tp
    n_p = int(np.sum(w))
    pr = tp / (tp + fp) if tp + fp else 0.0
    re = tp / n_p if n_p else 0.0
    f1 = 2 * pr * re / (pr + re) if pr + re else 0.0
    free = o.valid & ~o.threat
    fp_free = int(np.sum(free & o.detected))
    fa = fp_free / float(np.sum(free)) if np.any(free) else float("nan")
    pr_all = tp / (tp + fp + fp_free) if tp + fp + fp_free else 0.0
    f1_all = 2 * pr_all * re / (pr_all + re) if pr_all + re else 0.0
    return {
        "tp": tp,
        "fp": fp,
        "n_p": n_p,
        "pr": pr,
        "re": re,
        "f1": f1,
        "false_alarms": fa,
        "fp_free": fp_free,
        "f1_all": f1_all,
    }


def bootstrap_prf(
    o: Outcomes, theta: float = 0.3, n: int = 1000, seed: int = 0, level: float = 0.95
) -> dict[str, tuple[float, float]]:
    """Percentile bootstrap intervals of Pr, Re and F1 over the sequences with a threat:
    each replicate draws the sequences with replacement, then within each drawn sequence
    its inspections with replacement (a two-stage resampling of bags and starts)."""
    rows = np.nonzero(np.any(o.valid & o.threat, axis=1))[0]
    if rows.size == 0:
        return {k: (float("nan"), float("nan")) for k in ("pr", "re", "f1")}
    rng = np.random.default_rng(seed)
    tp_m = (o.detected & (o.overlap > theta))[rows]
    det_m = o.detected[rows]
    counts = o.valid[rows].sum(axis=1)
    stats = np.zeros((n, 3))
    for r in range(n):
        bags = rng.integers(0, rows.size, rows.size)
        tp = fp = n_p = 0
        for b in bags:
            j = rng.integers(0, counts[b], counts[b])
            t, d = int(tp_m[b, j].sum()), int(det_m[b, j].sum())
            tp, fp, n_p = tp + t, fp + d - t, n_p + counts[b]
        pr = tp / (tp + fp) if tp + fp else 0.0
        re = tp / n_p
        stats[r] = pr, re, (2 * pr * re / (pr + re) if pr + re else 0.0)
    lo, hi = np.quantile(stats, [(1 - level) / 2, (1 + level) / 2], axis=0)
    return {k: (float(lo[i]), float(hi[i])) for i, k in enumerate(("pr", "re", "f1"))}


def state_counts(sequences: Sequence[RecordedSequence], result: Replay) -> dict[str, int]:
    """How often each pose state occurs in the logged steps of a replay."""
    counts: dict[str, int] = {}
    for row in result.inspections:
        for ins in row:
            for step in ins.steps:
                counts[step.state] = counts.get(step.state, 0) + 1
    return counts
