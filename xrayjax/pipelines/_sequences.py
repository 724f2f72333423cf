"""Recorded sequences (the paper's sec. 4): a bag turned on the stage in equal steps, one image
per position, each view's detections and their pose states computed once and cached, so that
every strategy and every start replays on the same detections."""

import dataclasses
import pathlib
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from xrayjax.active import ViewDetections
from xrayjax.detection import Detections

CENTERS = ("box", "keypoints", "attenuation")
"""How a detection's centre of mass m (eqs. 5, 6) is taken: the box centre, the mean of its
distinct supporting keypoints, or the attenuation-weighted centroid of the image inside the
box (weight: 255 minus the gray level, dark = attenuating)."""


def _gray(image: Any) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim == 3:
        a = a.mean(axis=-1)
    return a.astype(float)


def attenuation_center(image: Any, box: np.ndarray) -> np.ndarray:
    """The attenuation-weighted centroid `(x, y)` of the pixels inside `box` (weight 255
    minus the gray level, so that dark, attenuating pixels count most); the box centre when
    the box holds no weight."""
    gray = _gray(image)
    rows, cols = gray.shape
    x1, y1, x2, y2 = (float(v) for v in box)
    c1, c2 = int(np.clip(np.floor(x1), 0, cols - 1)), int(np.clip(np.ceil(x2), 0, cols - 1))
    r1, r2 = int(np.clip(np.floor(y1), 0, rows - 1)), int(np.clip(np.ceil(y2), 0, rows - 1))
    w = 255.0 - gray[r1 : r2 + 1, c1 : c2 + 1]
    total = float(w.sum())
    if total <= 0:
        return np.array([0.5 * (x1 + x2), 0.5 * (y1 + y2)])
    ys, xs = np.mgrid[r1 : r2 + 1, c1 : c2 + 1]
    return np.array([float((w * xs).sum()) / total, float((w * ys).sum()) / total])


def detection_centers(detections: Detections, image: Any) -> dict[str, np.ndarray]:
    """The three centres of `CENTERS` of every detection, each `(K, 2)`."""
    boxes = np.asarray(detections.boxes, float).reshape(-1, 4)
    k = boxes.shape[0]
    box = 0.5 * (boxes[:, :2] + boxes[:, 2:])
    keypoints = box.copy()
    for i in range(k):
        f = detections.features_of(i)
        if f.n_keypoints:
            keypoints[i] = np.asarray(f.positions, float).mean(axis=0)
    attenuation = np.array([attenuation_center(image, b) for b in boxes]).reshape(k, 2)
    return {"box": box, "keypoints": keypoints, "attenuation": attenuation}


@dataclasses.dataclass(frozen=True)
class ViewRecord:
    """The cached detections of one recorded view: boxes `(K, 4)`, scores `(K,)` (strongest
    first), the state of each candidate's nearest reference pose and its pose distance
    (eq. 1, before any distance cut), and its centres (`CENTERS`)."""

    boxes: np.ndarray
    scores: np.ndarray
    states: tuple[str, ...]
    distances: np.ndarray
    centers: dict[str, np.ndarray]

    def seen(
        self, P: np.ndarray, center: str = "box", max_distance: float = float("inf")
    ) -> ViewDetections:
        """This view as the inspection loop sees it, with projection matrix `P`: `center`
        as m (`CENTERS`), and each candidate's state that of its nearest reference pose when
        the pose distance is at most `max_distance` (eq. 1's "small enough"), ND otherwise."""
        if center not in CENTERS:
            raise ValueError(f"center: expected one of {CENTERS}, got {center!r}")
        if not max_distance >= 0:
            raise ValueError(f"max_distance: expected a distance >= 0, got {max_distance}")
        states = tuple(
            s if d <= max_distance else "ND"
            for s, d in zip(self.states, self.distances, strict=True)
        )
        return ViewDetections(P, self.boxes, self.scores, self.centers[center], states)


@dataclasses.dataclass(frozen=True)
class RecordedSequence:
    """A bag's recorded rotation sequence with its cached detections.

    - `name`: e.g. the bag's seed or series name.
    - `positions_deg`: `(N,)` stage angles of the views, degrees in [0, 360), increasing.
    - `P`: `(N, 3, 4)` projection matrices.
    - `truth`: `(N, 4)` ground-truth box of the threat in each view, or None (no threat).
    - `true_states`: N pose states of the threat (the state of its true pose) or None.
    - `views`: N `ViewRecord`s.
    - `seconds_per_view`: mean time spent detecting and estimating poses per view.
    """

    name: str
    positions_deg: np.ndarray
    P: np.ndarray
    truth: np.ndarray | None
    true_states: tuple[str, ...] | None
    views: tuple[ViewRecord, ...]
    seconds_per_view: float = 0.0

    def __len__(self) -> int:
        return len(self.views)

    def observe(
        self, i: int, center: str = "box", max_distance: float = float("inf")
    ) -> ViewDetections:
        """View `i` as the inspection loop sees it: `center` as m (`CENTERS`), and each
        candidate's state that of its nearest reference pose when the pose distance is at
        most `max_distance` (eq. 1's "small enough"), ND otherwise."""
        return self.views[i].seen(self.P[i], center, max_distance)

    def save(self, path: str | pathlib.Path) -> None:
        """Write the sequence to an `.npz` file (written to a temporary name, then renamed)."""
        path = pathlib.Path(path)
        counts = np.array([v.boxes.shape[0] for v in self.views], int)
        cat = lambda f: np.concatenate([f(v) for v in self.views]) if len(self.views) else None
        arrays = {
            "name": np.array(self.name),
            "positions_deg": self.positions_deg,
            "P": self.P,
            "counts": counts,
            "boxes": cat(lambda v: v.boxes.reshape(-1, 4)),
            "scores": cat(lambda v: v.scores.reshape(-1)),
            "states": np.array([s for v in self.views for s in v.states], dtype="U3"),
            "distances": cat(lambda v: v.distances.reshape(-1)),
            "seconds_per_view": np.array(self.seconds_per_view),
        }
        for c in CENTERS:
            arrays[f"center_{c}"] = cat(lambda v, c=c: v.centers[c].reshape(-1, 2))
        if self.truth is not None:
            arrays["truth"] = self.truth
        if self.true_states is not None:
            arrays["true_states"] = np.array(self.true_states, dtype="U3")
        tmp = path.with_name(path.name + ".part")
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | pathlib.Path) -> "RecordedSequence":
        """Read a sequence written by `save`."""
        with np.load(path) as z:
            counts = z["counts"]
            edges = np.concatenate([[0], np.cumsum(counts)])
            views = []
            states = tuple(str(s) for s in z["states"])
            for i in range(counts.size):
                a, b = int(edges[i]), int(edges[i + 1])
                views.append(
                    ViewRecord(
                        z["boxes"][a:b].reshape(-1, 4),
                        z["scores"][a:b],
                        states[a:b],
                        z["distances"][a:b],
                        {c: z[f"center_{c}"][a:b].reshape(-1, 2) for c in CENTERS},
                    )
                )
            return cls(
                str(z["name"]),
                z["positions_deg"],
                z["P"],
                z["truth"] if "truth" in z else None,
                tuple(str(s) for s in z["true_states"]) if "true_states" in z else None,
                tuple(views),
                float(z["seconds_per_view"]),
            )


def record_view(
    image: Any,
    detect: Callable[[Any], Detections],
    pose: Callable[[Detections, int], tuple[str, float]],
    max_candidates: int = 5,
) -> ViewRecord:
    """Detect in one view and estimate each candidate's pose state (the work
    `record_sequence` does per view; arguments as there)."""
    if max_candidates < 1:
        raise ValueError(f"max_candidates: expected >= 1, got {max_candidates}")
    d = detect(image)
    k = min(int(np.asarray(d.boxes).shape[0]), max_candidates)
    states, dists = [], []
    for j in range(k):
        s, dist = pose(d, j)
        states.append(str(s))
        dists.append(float(dist))
    centers = {c: v[:k] for c, v in detection_centers(d, image).items()}
    return ViewRecord(
        np.asarray(d.boxes, float).reshape(-1, 4)[:k],
        np.asarray(d.scores, float).reshape(-1)[:k],
        tuple(states),
        np.asarray(dists, float),
        centers,
    )


def record_sequence(
    name: str,
    images: Sequence[Any] | Callable[[int], Any],
    positions_deg: Sequence[float] | np.ndarray,
    P: np.ndarray,
    detect: Callable[[Any], Detections],
    pose: Callable[[Detections, int], tuple[str, float]],
    truth: np.ndarray | None = None,
    true_states: Sequence[str] | None = None,
    max_candidates: int = 5,
    progress: bool = True,
) -> RecordedSequence:
    """Detect once in every view of a sequence and estimate each candidate's pose state.

    **Arguments:**

    - `name`: the sequence's name.
    - `images`: N images, or a function `i -> image` (rendered or read on demand).
    - `positions_deg`: `(N,)` stage angles, degrees.
    - `P`: `(N, 3, 4)` projection matrices.
    - `detect`: `image -> Detections` (strongest first), e.g. `xrayjax.detection.detect`
      with a model and its settings, score threshold 0 (the replay applies thresholds).
    - `pose`: `(Detections, k) -> (state, distance)`: the state of candidate k's nearest
      reference pose and its distance (eq. 1 without a distance cut; `observe` applies it).
    - `truth`, `true_states`: the threat's box and true pose state per view, if known.
    - `max_candidates`: candidates kept per view (strongest first).
    - `progress`: a progress bar.

    **Returns:** a `RecordedSequence`.
    """
    import time

    from tqdm import tqdm

    positions = np.asarray(positions_deg, float)
    n = positions.size
    P = np.asarray(P, float)
    if P.shape != (n, 3, 4):
        raise ValueError(f"P: expected shape ({n}, 3, 4) (one per position), got {P.shape}")
    if truth is not None and np.shape(truth) != (n, 4):
        raise ValueError(f"truth: expected shape ({n}, 4), got {np.shape(truth)}")
    if true_states is not None and len(true_states) != n:
        raise ValueError(f"true_states: expected {n} states, got {len(true_states)}")
    if max_candidates < 1:
        raise ValueError(f"max_candidates: expected >= 1, got {max_candidates}")
    get = images if callable(images) else (lambda i: images[i])
    views, spent = [], 0.0
    for i in tqdm(range(n), desc=f"detecting {name}", unit="view", disable=not progress):
        image = get(i)
        t0 = time.perf_counter()
        views.append(record_view(image, detect, pose, max_candidates))
        spent += time.perf_counter() - t0
    return RecordedSequence(
        name,
        positions,
        P,
        None if truth is None else np.asarray(truth, float),
        None if true_states is None else tuple(true_states),
        tuple(views),
        spent / max(n, 1),
    )
