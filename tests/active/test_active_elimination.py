"""Multi-view consistency (d0, d1) against a NumPy brute force on twin-rig cameras."""

import itertools
import logging

import jax
import numpy as np
import pytest
from jaxtyping import TypeCheckError

from xrayjax import active, sim


def cameras(gammas_deg):
    rig = sim.Rig()
    return np.stack([np.asarray(rig.projection(np.deg2rad(g))) for g in gammas_deg])


def project(P, X):
    x = np.c_[X, np.ones(len(X))] @ P.T
    return x[:, :2] / x[:, 2:]


def fundamental_numpy(P_i, P_j):
    """F = [e_j]_x P_j P_i^+ (H&Z eq. 9.1), with x_j^T F x_i = 0."""
    c = np.linalg.svd(P_i)[2][-1]
    e = P_j @ c
    ex = np.array([[0, -e[2], e[1]], [e[2], 0, -e[0]], [-e[1], e[0], 0]])
    return ex @ P_j @ np.linalg.pinv(P_i)


def line_distance(F, x_i, x_j):
    line = F @ np.r_[x_i, 1.0]
    return abs(line @ np.r_[x_j, 1.0]) / np.hypot(line[0], line[1])


def triangulate_numpy(Ps, xs):
    rows = []
    for P, (u, v) in zip(Ps, xs, strict=True):
        rows += [u * P[2] - P[0], v * P[2] - P[1]]
    X = np.linalg.svd(np.array(rows))[2][-1]
    return X[:3] / X[3]


def brute_force(Ps, xs, valid, eps0, eps1):
    """The rule of `multiview_consistency` written with loops, F from the pseudo-inverse and
    the trifocal transfer replaced by triangulation from (i, j) and reprojection into k;
    also returns the margin of every decision (distance to the nearest threshold)."""
    v, n = valid.shape
    epi = np.zeros((v, n), bool)
    tri = np.zeros((v, n), bool)
    pair = {}
    for i, j in itertools.permutations(range(v), 2):
        F = fundamental_numpy(Ps[i], Ps[j])
        Fb = fundamental_numpy(Ps[j], Ps[i])
        d = np.full((n, n), np.inf)
        for a, b in itertools.product(range(n), range(n)):
            if valid[i, a] and valid[j, b]:
                d[a, b] = max(
                    line_distance(F, xs[i, a], xs[j, b]), line_distance(Fb, xs[j, b], xs[i, a])
                )
        pair[i, j] = d
        epi[i] |= np.any(d < eps0, axis=1)
    for i, j, k in itertools.combinations(range(v), 3):
        for a, b, c in itertools.product(range(n), repeat=3):
            if not (valid[i, a] and valid[j, b] and valid[k, c]):
                continue
            if not (
                pair[i, j][a, b] < eps0 and pair[j, k][b, c] < eps0 and pair[i, k][a, c] < eps0
            ):
                continue
            X = triangulate_numpy([Ps[i], Ps[j]], [xs[i, a], xs[j, b]])
            d1 = np.linalg.norm(project(Ps[k], X[None])[0] - xs[k, c])
            if d1 < eps1:
                tri[i, a] = tri[j, b] = tri[k, c] = True
    return epi, tri


def scene(seed, gammas, n_true=2, n_false=3, noise=0.3):
    rng = np.random.default_rng(seed)
    Ps = cameras(gammas)
    X = rng.uniform(-60, 60, size=(n_true, 3))
    xs, valid = [], []
    for P in Ps:
        true = project(P, X) + rng.normal(scale=noise, size=(n_true, 2))
        false = rng.uniform([50, 50], [500, 620], size=(n_false, 2))
        xs.append(np.r_[true, false])  # the true points first
        valid.append(np.ones(n_true + n_false, bool))
    return Ps, np.stack(xs), np.stack(valid)


@pytest.mark.parametrize("seed", range(3))
def test_true_points_kept_false_alarms_dropped(seed):
    gammas = (0.0, 20.0, 45.0)
    Ps, xs, valid = scene(seed, gammas)
    out = active.multiview_consistency(Ps, xs, valid, eps0=2.0, eps1=3.0)
    keep = np.asarray(out.keep)
    assert keep[:, :2].all(), "the projections of real 3D points must survive"
    epi, tri = brute_force(Ps, xs, valid, 2.0, 3.0)
    np.testing.assert_array_equal(np.asarray(out.epipolar), epi)
    np.testing.assert_array_equal(np.asarray(out.trifocal), tri)
    np.testing.assert_array_equal(keep, tri)


def test_two_views_use_the_epipolar_constraint():
    Ps, xs, valid = scene(5, (0.0, 30.0))
    out = active.multiview_consistency(Ps, xs, valid, eps0=2.0, eps1=3.0)
    epi, _ = brute_force(Ps, xs, valid, 2.0, 3.0)
    np.testing.assert_array_equal(np.asarray(out.keep), epi)
    assert not np.asarray(out.trifocal).any()
    assert np.asarray(out.keep)[:, :2].all()


def test_one_view_keeps_every_valid_detection():
    Ps, xs, valid = scene(1, (10.0,))
    valid[0, 1] = False
    out = active.multiview_consistency(Ps, xs, valid)
    np.testing.assert_array_equal(np.asarray(out.keep), valid)


def test_padding_does_not_change_the_answer():
    # (Shapes are shared between tests so that each compiles once: (3, 5) and (3, 8) here.)
    Ps, xs, valid = scene(2, (0.0, 15.0, 70.0))
    base = np.asarray(active.multiview_consistency(Ps, xs, valid, 2.0, 3.0).keep)
    pad_x = np.concatenate([xs, np.full((3, 3, 2), 1e9)], axis=1)
    pad_v = np.concatenate([valid, np.zeros((3, 3), bool)], axis=1)
    padded = np.asarray(active.multiview_consistency(Ps, pad_x, pad_v, 2.0, 3.0).keep)
    np.testing.assert_array_equal(padded[:, : xs.shape[1]], base)
    assert not padded[:, xs.shape[1] :].any()


def compilations(caplog):
    return sum("Compiling" in r.getMessage() for r in caplog.records)


def test_pad_detections_and_one_compilation_per_shape(caplog):
    centers, valid = active.pad_detections(
        [np.zeros((2, 2)), np.ones((0, 2)), np.ones((3, 2))], n=5
    )
    assert centers.shape == (3, 5, 2) and np.asarray(valid).sum() == 5
    Ps = cameras((0.0, 25.0, 50.0))
    active.multiview_consistency(Ps, centers, valid)
    other, other_valid = active.pad_detections(
        [np.ones((1, 2)), np.ones((4, 2)), np.ones((2, 2))], n=5
    )
    caplog.set_level(logging.WARNING, logger="jax")
    with jax.log_compiles():
        active.multiview_consistency(Ps, other, other_valid, eps0=3.0)
        assert compilations(caplog) == 0  # new detections and tolerance: no compilation
        active.multiview_consistency(Ps[:2], other[:2], other_valid[:2])
        assert compilations(caplog) > 0  # the counter sees compilations (two views)
    with pytest.raises(ValueError, match="n: a view has 3 detections"):
        active.pad_detections([np.zeros((3, 2))], n=2)


def test_errors():
    Ps, xs, valid = scene(0, (0.0, 20.0))
    with pytest.raises((ValueError, TypeCheckError), match="Ps"):
        active.multiview_consistency(Ps[:, :2], xs, valid)
    with pytest.raises((ValueError, TypeCheckError), match="centers"):
        active.multiview_consistency(Ps, xs[:1], valid)
    with pytest.raises((ValueError, TypeCheckError), match="valid"):
        active.multiview_consistency(Ps, xs, valid.astype(int))
    with pytest.raises(ValueError, match="eps0, eps1"):
        active.multiview_consistency(Ps, xs, valid, eps0=0.0)
    bad = xs.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="centers: expected finite"):
        active.multiview_consistency(Ps, bad, valid)


def test_relative_tolerance_equals_the_grown_absolute_one():
    # Box centres 3 px off: rejected at eps 2 px, kept when the tolerance grows by 20% of
    # a 100 px box; with one size everywhere that is eps + 20 px, checked by brute force.
    Ps, xs, valid = scene(4, (0.0, 20.0, 45.0), noise=3.0)
    sizes = np.full(valid.shape, 100.0)
    grown = active.multiview_consistency(Ps, xs, valid, 2.0, 3.0, sizes, relative=0.2)
    epi, tri = brute_force(Ps, xs, valid, 22.0, 23.0)
    np.testing.assert_array_equal(np.asarray(grown.epipolar), epi)
    np.testing.assert_array_equal(np.asarray(grown.keep), tri)
    assert np.asarray(grown.keep)[:, :2].all()
    tight = active.multiview_consistency(Ps, xs, valid, 2.0, 3.0)
    assert not np.asarray(tight.keep)[:, :2].all()
    # Sizes of padding entries do not matter; a bad sizes shape or weight is an error.
    with pytest.raises((ValueError, TypeCheckError), match="sizes"):
        active.multiview_consistency(Ps, xs, valid, sizes=sizes[:, :2], relative=0.1)
    with pytest.raises(ValueError, match="relative"):
        active.multiview_consistency(Ps, xs, valid, sizes=sizes, relative=-1.0)


def test_vmap_over_tolerances_equals_eager_calls():
    # A grid of (eps0, eps1) in one vmapped call, row by row against the eager call with the
    # same pair and against the brute force; the grid spans keep-nothing to keep-all.
    Ps, xs, valid = scene(2, (0.0, 15.0, 70.0))
    eps0, eps1 = (g.ravel() for g in np.meshgrid([0.05, 2.0, 400.0], [0.05, 3.0, 300.0]))
    batched = jax.vmap(
        lambda e0, e1: active.multiview_consistency(Ps, xs, valid, e0, e1), in_axes=(0, 0)
    )(eps0, eps1)
    assert batched.keep.shape == (len(eps0), *valid.shape)
    for k, (e0, e1) in enumerate(zip(eps0, eps1, strict=True)):
        eager = active.multiview_consistency(Ps, xs, valid, float(e0), float(e1))
        for field in ("epipolar", "trifocal", "keep"):
            np.testing.assert_array_equal(
                np.asarray(getattr(batched, field)[k]), np.asarray(getattr(eager, field))
            )
        epi, tri = brute_force(Ps, xs, valid, e0, e1)
        np.testing.assert_array_equal(np.asarray(batched.epipolar[k]), epi)
        if e0 <= 2.0:  # the brute force's triangulation equals the transfer on near-matches only
            np.testing.assert_array_equal(np.asarray(batched.keep[k]), tri)
    counts = np.asarray(batched.keep).sum(axis=(1, 2))
    assert counts.min() < counts.max()  # the tolerances matter on this grid
    # The relative weight traced as well; traced tolerances skip the value checks only.
    sizes = np.full(valid.shape, 100.0)
    grown = jax.jit(
        lambda w: active.multiview_consistency(Ps, xs, valid, 2.0, 3.0, sizes, relative=w)
    )(0.2)
    eager = active.multiview_consistency(Ps, xs, valid, 2.0, 3.0, sizes, relative=0.2)
    np.testing.assert_array_equal(np.asarray(grown.keep), np.asarray(eager.keep))
    with pytest.raises(ValueError, match="eps0, eps1"):
        jax.jit(lambda: active.multiview_consistency(Ps, xs, valid, 2.0, -1.0))()
    with pytest.raises((ValueError, TypeCheckError), match="eps0"):
        active.multiview_consistency(Ps, xs, valid, eps0=np.ones(2))
    bad = xs.copy()
    bad[1, 2] = np.inf
    with pytest.raises(ValueError, match="centers: expected finite"):
        jax.jit(lambda: active.multiview_consistency(Ps, bad, valid))()
