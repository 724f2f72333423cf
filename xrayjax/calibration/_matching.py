"""Correspondence of detected markers to the known 3D markers or to the holes of a grid."""

import jax.numpy as jnp
import numpy as np
from jaxtyping import Float, Int
from numpy.typing import ArrayLike

from ._assignment import linear_sum_assignment
from ._dlt import dlt, project_points


def _points(x: ArrayLike, name: str, dim: int) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != dim:
        raise ValueError(f"{name}: expected shape (n, {dim}), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: must be finite (got NaN or inf)")
    return x


def assign_points(
    detected: Float[ArrayLike, "m 2"],
    predicted: Float[ArrayLike, "n 2"],
    max_distance: float,
) -> tuple[Int[np.ndarray, " k"], Int[np.ndarray, " k"]]:
    """Optimal one-to-one pairing of detected and predicted pixels: minimum total squared
    distance (`linear_sum_assignment`) over pairs closer than `max_distance`.

    **Returns:** `(detected_index, predicted_index)`, `(k,)` each, sorted by predicted index.
    """
    detected = _points(detected, "detected", 2)
    predicted = _points(predicted, "predicted", 2)
    if not max_distance > 0:
        raise ValueError(f"max_distance: expected a positive number of pixels, got {max_distance}")
    empty = np.zeros(0, dtype=np.int64)
    if len(detected) == 0 or len(predicted) == 0:
        return empty, empty.copy()
    d2 = np.sum((detected[:, None, :] - predicted[None, :, :]) ** 2, axis=-1)
    allowed = d2 <= max_distance**2
    rows = np.nonzero(allowed.any(axis=1))[0]
    cols = np.nonzero(allowed.any(axis=0))[0]
    if len(rows) == 0:
        return empty, empty.copy()
    sub = d2[np.ix_(rows, cols)]
    # A forbidden pair costs more than any complete set of allowed pairs, so the optimum
    # uses as many allowed pairs as possible; forbidden ones are dropped afterwards.
    big = max_distance**2 * (min(len(rows), len(cols)) + 1)
    sub = np.where(allowed[np.ix_(rows, cols)], sub, big)
    r, c = linear_sum_assignment(sub)
    ok = allowed[rows[r], cols[c]]
    det, pred = rows[r][ok], cols[c][ok]
    order = np.argsort(pred)
    return det[order], pred[order]


def match_markers(
    detected: Float[ArrayLike, "m 2"],
    X: Float[ArrayLike, "n 3"],
    P_nominal: Float[ArrayLike, "3 4"],
    max_distance: float = 10.0,
    *,
    iterations: int = 1,
) -> tuple[Int[np.ndarray, " k"], Int[np.ndarray, " k"]]:
    """Match detected markers to the known 3D markers through a nominal projection matrix.

    The markers are projected with `P_nominal` and paired with the detections by optimal
    assignment within `max_distance` pixels (`assign_points`); unmatched detections are
    rejected. With `iterations > 1`, each further round re-estimates `P` by `dlt` from the
    matches (when there are at least 6 of them on non-coplanar markers) and matches again.

    **Arguments:**

    - `detected`: `(m, 2)` detected centres `(x, y)`.
    - `X`: `(n, 3)` 3D marker positions.
    - `P_nominal`: `(3, 4)` approximate projection matrix of the view.
    - `max_distance`: largest accepted distance (pixels) between a detection and a
      predicted marker.
    - `iterations`: matching rounds.

    **Returns:** `(detected_index, marker_index)`: `(k,)` integer arrays, sorted by marker,
    so that `detected[detected_index[i]]` is the image of `X[marker_index[i]]`.
    """
    detected = _points(detected, "detected", 2)
    X = _points(X, "X", 3)
    P = np.asarray(P_nominal, dtype=np.float64)
    if P.shape != (3, 4):
        raise ValueError(f"P_nominal: expected shape (3, 4), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError("P_nominal: must be finite (got NaN or inf)")
    if iterations < 1:
        raise ValueError(f"iterations: expected >= 1, got {iterations}")
    det, idx = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    for round_ in range(iterations):
        predicted = np.asarray(project_points(jnp.asarray(P), jnp.asarray(X)))
        finite = np.all(np.isfinite(predicted), axis=1)
        d, i = assign_points(detected, np.where(finite[:, None], predicted, 1e30), max_distance)
        det, idx = d, i
        if round_ + 1 == iterations or len(idx) < 6:
            break
        try:
            P = np.asarray(dlt(X[idx], detected[det]))
        except ValueError:
            break
    return det, idx


def grid_indices(
    points: Float[ArrayLike, "n 2"],
    grid: tuple[int, int] | None = None,
    *,
    tolerance: float = 0.3,
) -> Int[np.ndarray, "n 2"]:
    """Column and row index of every point of a distorted regular grid (holes of a plate).

    The spacing is the median nearest-neighbour distance; the grid is grown from the point
    nearest the centroid, predicting each neighbour from the local lattice vectors (so smooth
    distortion is followed) and accepting the nearest point within `tolerance` spacings.
    Index `i` grows along the image x axis and `j` along y. With `grid = (nx, ny)` the
    `nx x ny` window holding the most points (ties: the most central) is kept.

    **Arguments:**

    - `points`: `(n, 2)` detected centres `(x, y)`, `n >= 2`.
    - `grid`: `(nx, ny)` columns and rows of the grid, or None to keep every grown point.
    - `tolerance`: accepted prediction error, as a fraction of the spacing.

    **Returns:** `(n, 2)` integer `(i, j)` from 0, or `(-1, -1)` for points off the grid.
    """
    points = _points(points, "points", 2)
    n = len(points)
    if n < 2:
        raise ValueError(f"points: need at least 2 points to find a grid, got {n}")
    if grid is not None and (len(grid) != 2 or min(grid) < 1):
        raise ValueError(f"grid: expected (nx, ny) with positive sizes, got {grid}")
    d2 = np.sum((points[:, None] - points[None]) ** 2, axis=-1)
    np.fill_diagonal(d2, np.inf)
    spacing = float(np.median(np.sqrt(d2.min(axis=1))))
    start = int(np.argmin(np.sum((points - points.mean(axis=0)) ** 2, axis=1)))
    near = np.nonzero(np.abs(np.sqrt(d2[start]) - spacing) < tolerance * spacing)[0]
    vectors = points[near] - points[start]
    if len(vectors) < 2:
        raise ValueError("points: could not find two lattice directions around the centre")
    angles = np.arctan2(vectors[:, 1], vectors[:, 0])
    b1 = vectors[np.argmin(np.abs(np.angle(np.exp(1j * angles))))]
    b2 = vectors[np.argmin(np.abs(np.angle(np.exp(1j * (angles - np.pi / 2)))))]
    ij = np.full((n, 2), np.iinfo(np.int64).min, dtype=np.int64)
    taken: dict[tuple[int, int], int] = {(0, 0): start}
    ij[start] = (0, 0)
    queue = [(start, b1, b2)]
    while queue:
        k, u, v = queue.pop(0)
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            key = (int(ij[k, 0]) + di, int(ij[k, 1]) + dj)
            if key in taken:
                continue
            guess = points[k] + di * u + dj * v
            dist = np.linalg.norm(points - guess, axis=1)
            best = int(np.argmin(dist))
            step = np.linalg.norm(u if di else v)
            if dist[best] > tolerance * step or ij[best, 0] != np.iinfo(np.int64).min:
                continue
            ij[best] = key
            taken[key] = best
            step_vec = (points[best] - points[k]) * (di + dj)
            queue.append((best, step_vec if di else u, step_vec if dj else v))
    on = ij[:, 0] != np.iinfo(np.int64).min
    out = np.full((n, 2), -1, dtype=np.int64)
    out[on] = ij[on] - ij[on].min(axis=0)
    if grid is None:
        return out
    nx, ny = grid
    span = out[on].max(axis=0) + 1
    best_key, best = None, None
    centre = (span - 1) / 2.0
    for i0 in range(max(span[0] - nx, 0) + 1):
        for j0 in range(max(span[1] - ny, 0) + 1):
            inside = on & (out[:, 0] >= i0) & (out[:, 0] < i0 + nx)
            inside &= (out[:, 1] >= j0) & (out[:, 1] < j0 + ny)
            offset = np.hypot(i0 + (nx - 1) / 2 - centre[0], j0 + (ny - 1) / 2 - centre[1])
            key = (int(inside.sum()), -offset)
            if best_key is None or key > best_key:
                best_key, best = key, (i0, j0, inside)
    i0, j0, inside = best
    result = np.full((n, 2), -1, dtype=np.int64)
    result[inside] = out[inside] - np.array([i0, j0])
    return result
