"""Optimal one-to-one assignment (Hungarian / Jonker-Volgenant shortest augmenting paths) in NumPy."""

import numpy as np
from jaxtyping import Float, Int
from numpy.typing import ArrayLike


def _assign_rows(cost: np.ndarray) -> np.ndarray:
    # Shortest augmenting path with row/column potentials (Kuhn-Munkres in the O(n^2 m) form of
    # Jonker & Volgenant); requires n <= m. Returns the column of every row.
    n, m = cost.shape
    u = np.zeros(n + 1)
    v = np.zeros(m + 1)
    row_of_col = np.zeros(m + 1, dtype=np.int64)  # 1-based row assigned to column j (0: none)
    way = np.zeros(m + 1, dtype=np.int64)
    for i in range(1, n + 1):
        row_of_col[0] = i
        j0 = 0
        minv = np.full(m + 1, np.inf)
        used = np.zeros(m + 1, dtype=bool)
        while True:
            used[j0] = True
            i0 = row_of_col[j0]
            free = ~used[1:]
            reduced = cost[i0 - 1] - u[i0] - v[1:]
            better = free & (reduced < minv[1:])
            minv[1:][better] = reduced[better]
            way[1:][better] = j0
            candidates = np.where(free, minv[1:], np.inf)
            j1 = int(np.argmin(candidates))
            delta = candidates[j1]
            if not np.isfinite(delta):
                raise ValueError("cost: no feasible assignment (a row has only infinite costs)")
            used_cols = np.nonzero(used)[0]
            u[row_of_col[used_cols]] += delta
            v[used_cols] -= delta
            minv[1:][free] -= delta
            j0 = j1 + 1
            if row_of_col[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            row_of_col[j0] = row_of_col[j1]
            j0 = j1
    col_of_row = np.empty(n, dtype=np.int64)
    cols = np.nonzero(row_of_col[1:])[0]
    col_of_row[row_of_col[1:][cols] - 1] = cols
    return col_of_row


def linear_sum_assignment(
    cost: Float[ArrayLike, "n m"],
) -> tuple[Int[np.ndarray, " k"], Int[np.ndarray, " k"]]:
    """Minimum-cost one-to-one assignment of the rows of a cost matrix to its columns.

    Same contract as `scipy.optimize.linear_sum_assignment` (rectangular matrices allowed,
    `k = min(n, m)` pairs), implemented in NumPy with shortest augmenting paths and dual
    potentials (Jonker & Volgenant 1987), `O(k^2 max(n, m))`.

    **Arguments:**

    - `cost`: `(n, m)` finite costs (`+inf` marks a forbidden pair; every row must keep
      a feasible assignment).

    **Returns:**

    `(rows, cols)`: `(k,)` integer arrays, sorted by row, with `cost[rows, cols].sum()` minimal.
    """
    cost = np.asarray(cost, dtype=np.float64)
    if cost.ndim != 2:
        raise ValueError(f"cost: expected a 2D matrix, got shape {cost.shape}")
    if np.isnan(cost).any() or np.isneginf(cost).any():
        raise ValueError("cost: contains NaN or -inf values")
    n, m = cost.shape
    if n == 0 or m == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty.copy()
    if n <= m:
        cols = _assign_rows(cost)
        return np.arange(n, dtype=np.int64), cols
    rows_of_cols = _assign_rows(cost.T)
    order = np.argsort(rows_of_cols)
    return rows_of_cols[order], np.arange(m, dtype=np.int64)[order]
