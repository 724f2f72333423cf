"""Optimal assignment against scipy, marker matching through a nominal P, grid indexing."""

import numpy as np
import pytest
import scipy.optimize
from jaxtyping import TypeCheckError
from test_calibration_scenes import ball_target, look_at_projection, project_numpy

from xrayjax.calibration import assign_points, grid_indices, linear_sum_assignment, match_markers

BAD_SHAPE = (ValueError, TypeCheckError)


@pytest.mark.parametrize("shape", [(1, 1), (5, 5), (7, 12), (12, 7), (30, 31), (40, 25)])
@pytest.mark.parametrize("integer", [False, True])
def test_assignment_matches_scipy(shape, integer):
    rng = np.random.default_rng(shape[0] * 100 + shape[1] + integer)
    for _ in range(5):
        cost = rng.integers(0, 4, shape).astype(float) if integer else rng.normal(size=shape)
        rows, cols = linear_sum_assignment(cost)
        r2, c2 = scipy.optimize.linear_sum_assignment(cost)
        assert len(rows) == min(shape)
        assert len(set(rows.tolist())) == len(rows) and len(set(cols.tolist())) == len(cols)
        assert np.all(np.diff(rows) > 0)
        assert cost[rows, cols].sum() == pytest.approx(cost[r2, c2].sum(), abs=1e-9)
        if not integer:  # continuous costs: the optimum is unique
            np.testing.assert_array_equal(cols, c2)


def test_assignment_brute_force_and_forbidden_pairs():
    import itertools

    rng = np.random.default_rng(7)
    cost = rng.random((5, 5))
    cost[0, :4] = np.inf  # row 0 may only take column 4
    rows, cols = linear_sum_assignment(cost)
    best = min(sum(cost[i, p[i]] for i in range(5)) for p in itertools.permutations(range(5)))
    assert cost[rows, cols].sum() == pytest.approx(best)
    assert cols[0] == 4
    with pytest.raises(ValueError, match="no feasible"):
        linear_sum_assignment(np.full((2, 2), np.inf))
    with pytest.raises(ValueError, match="NaN"):
        linear_sum_assignment(np.array([[1.0, np.nan], [0.0, 1.0]]))
    with pytest.raises(BAD_SHAPE, match="2D|parameter 'cost'"):
        linear_sum_assignment(np.ones(3))


def test_assign_points_prefers_global_optimum_over_greedy():
    # greedy nearest-first would pair detection 0 with prediction 0 and leave prediction 1 far
    predicted = np.array([[0.0, 0.0], [2.1, 0.0]])
    detected = np.array([[1.0, 0.0], [-1.2, 0.0]])
    det, pred = assign_points(detected, predicted, max_distance=1.5)
    assert det.tolist() == [1, 0] and pred.tolist() == [0, 1]
    det, pred = assign_points(detected, predicted, max_distance=1.1)
    assert det.tolist() == [0] and pred.tolist() == [0]


def test_match_markers_with_poor_nominal_and_clutter():
    P = look_at_projection()
    X = ball_target(40, seed=1, P=P)
    rng = np.random.default_rng(2)
    x = project_numpy(P, X) + rng.normal(0, 0.2, (40, 2))
    seen = rng.permutation(40)[:35]  # 5 markers hidden
    clutter = rng.uniform(0, [640, 480], (8, 2))
    clutter = clutter[np.min(np.linalg.norm(clutter[:, None] - x[None], axis=-1), axis=1) > 8]
    detected = np.concatenate([x[seen], clutter])
    order = rng.permutation(len(detected))
    detected = detected[order]
    # nominal: 1.5 degrees and 3 mm off, 5 px in the principal point
    P_nominal = look_at_projection(principal=(325.0, 236.0), angles=(0.3 + 0.026, -0.2, 0.5))
    P_nominal[:, 3] += P_nominal[:, :3] @ np.array([3.0, 0.0, 0.0])
    offset = np.abs(project_numpy(P_nominal, X) - x).max()
    assert offset > 5.0
    det, idx = match_markers(detected, X, P_nominal, max_distance=4.0, iterations=1)
    assert len(idx) < 35  # one round with a tight gate misses some
    det, idx = match_markers(detected, X, P_nominal, max_distance=2 * offset, iterations=3)
    truth = {j: int(seen[o]) for j, o in enumerate(order) if o < 35}
    pairs = dict(zip(det.tolist(), idx.tolist(), strict=True))
    assert len(pairs) == 35
    assert all(truth.get(d) == i for d, i in pairs.items())
    assert np.all(np.diff(idx) > 0)


def test_match_markers_errors():
    P = look_at_projection()
    X = ball_target(10, seed=3)
    x = project_numpy(P, X)
    bad = x.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="detected: must be finite"):
        match_markers(bad, X, P, 5.0)
    with pytest.raises(BAD_SHAPE, match=r"P_nominal|parameter 'P_nominal'"):
        match_markers(x, X, P[:2], 5.0)
    with pytest.raises(ValueError, match="max_distance"):
        match_markers(x, X, P, -1.0)


def distorted_grid(nx=9, ny=7, pitch=40.0, k=2e-7, seed=0):
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    ij = np.stack([i.ravel(), j.ravel()], axis=1)
    q = (ij - [(nx - 1) / 2, (ny - 1) / 2]) * pitch
    angle = 0.15
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    q = q @ rot.T
    r2 = np.sum(q**2, axis=1, keepdims=True)
    w = q * (1 + k * r2) + [320.0, 240.0] + rng.normal(0, 0.3, q.shape)
    return w, ij


def test_grid_indices_recovers_a_distorted_rotated_grid():
    w, ij = distorted_grid()
    rng = np.random.default_rng(1)
    # missing holes on the outer ring only, so the central 7 x 5 window is the fullest one
    ring = np.nonzero((ij[:, 0] == 0) | (ij[:, 0] == 8) | (ij[:, 1] == 0) | (ij[:, 1] == 6))[0]
    missing = rng.choice(ring, 5, replace=False)
    keep = np.setdiff1d(np.arange(len(w)), missing)
    clutter = np.array([[320.0 + 20.0, 240.0 + 20.0], [5.0, 5.0]])
    points = np.concatenate([w[keep], clutter])
    found = grid_indices(points)
    on = found[:, 0] >= 0
    assert on[: len(keep)].all() and not on[len(keep) :].any()
    offset = found[: len(keep)] - ij[keep]
    assert (offset == offset[0]).all()  # same indices up to a shift
    windowed = grid_indices(points, grid=(7, 5))
    inside = windowed[:, 0] >= 0
    expected = (ij[keep, 0] >= 1) & (ij[keep, 0] <= 7) & (ij[keep, 1] >= 1) & (ij[keep, 1] <= 5)
    np.testing.assert_array_equal(inside[: len(keep)], expected)
    np.testing.assert_array_equal(windowed[: len(keep)][expected], ij[keep][expected] - 1)


def test_grid_indices_errors():
    with pytest.raises(ValueError, match="at least 2"):
        grid_indices(np.zeros((1, 2)))
    with pytest.raises(ValueError, match="grid"):
        grid_indices(distorted_grid()[0], grid=(0, 3))
