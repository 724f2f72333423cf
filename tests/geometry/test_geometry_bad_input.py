"""Bad input to the multi-view functions: NaN / inf points, rank-deficient P, coincident
centres and rays along the baseline are errors naming the argument, eagerly, under `jit`,
under `vmap` and under `grad`; good input gives the values of independent computations."""

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scenes_geometry import fundamental_np, project_np, random_points, random_views
from scipy.optimize import least_squares

from xrayjax import geometry as g

seeds = st.integers(0, 2**32 - 1)
prop = settings(max_examples=8, deadline=None)
# Under `jax.jit` an `equinox.error_if` error surfaces as XLA's run-time error, whose Python
# type (a RuntimeError or a ValueError) varies with the computation; the message is equinox's.
JIT_ERRORS = (RuntimeError, ValueError)


def scene(seed=0, n=4):
    Ps, rng = random_views(seed, 3)
    X = random_points(rng, n)
    xs = [project_np(P, X) for P in Ps]
    return Ps, X, xs


def _cases():
    """(label, function, arguments, index of the argument made bad, its name)."""
    (P1, P2, P3), _, (x1, x2, x3) = scene()
    F = np.asarray(g.fundamental_from_projections(P1, P2))
    T = np.asarray(g.trifocal_from_projections(P1, P2, P3))
    Ps, xs = np.stack([P1, P2, P3]), np.stack([x1[0], x2[0], x3[0]])
    table = [
        ("epipolar_distance", g.epipolar_distance, (F, x1[0], x2[0]), ("F", "x_i", "x_j")),
        (
            "epipolar_distance_matrix",
            g.epipolar_distance_matrix,
            (F, x1, x2),
            ("F", "xs_i", "xs_j"),
        ),
        ("epipolar_line", g.epipolar_line, (F, x1[0]), ("F", "x_i")),
        ("symmetric", g.symmetric_epipolar_distance, (F, x1[0], x2[0]), ("F", "x_i", "x_j")),
        ("sampson", g.sampson_distance, (F, x1[0], x2[0]), ("F", "x_i", "x_j")),
        ("transfer_point", g.transfer_point, (T, x1[0], x2[0]), ("T", "x_i", "x_j")),
        (
            "trifocal_distance",
            g.trifocal_distance,
            (T, x1[0], x2[0], x3[0]),
            ("T", "x_i", "x_j", "x_k"),
        ),
        (
            "trifocal_distance_tensor",
            g.trifocal_distance_tensor,
            (T, x1, x2, x3),
            ("T", "xs_i", "xs_j", "xs_k"),
        ),
        ("triangulate", g.triangulate, (Ps, xs), ("Ps", "xs")),
    ]
    out = []
    for label, fn, args, names in table:
        for k, name in enumerate(names):
            for value in (np.nan, np.inf, -np.inf):
                out.append(pytest.param(fn, args, k, name, value, id=f"{label}-{name}-{value}"))
    return out


def _spoil(args, k, value):
    args = [np.array(a, dtype=np.float64) for a in args]
    args[k].reshape(-1)[-1] = value  # one entry of the argument (the last point's last one)
    return args


@pytest.mark.parametrize("fn, args, k, name, value", _cases())
def test_non_finite_input_is_an_error_naming_the_argument(fn, args, k, name, value):
    good = fn(*args)
    assert np.all(np.isfinite(np.asarray(good)))  # the unspoiled case runs
    bad = _spoil(args, k, value)
    message = f"{name} must be finite"
    with pytest.raises(eqx.EquinoxRuntimeError, match=message):
        fn(*bad)  # eager
    if np.isnan(value):  # inf takes the same path; compiling each case twice is slow
        with pytest.raises(eqx.EquinoxRuntimeError, match=message):
            eqx.filter_jit(fn)(*bad)
        with pytest.raises(JIT_ERRORS, match=message):  # jax.jit: XLA's run-time error
            jax.jit(fn)(*bad)


def test_checks_inside_vmap_and_grad():
    (P1, P2, P3), _, (x1, x2, x3) = scene(1, n=6)
    F = g.fundamental_from_projections(P1, P2)
    T = g.trifocal_from_projections(P1, P2, P3)
    bad = x2.copy()
    bad[4, 1] = np.nan  # one point of six
    d0 = jax.jit(jax.vmap(g.epipolar_distance, in_axes=(None, 0, 0)))
    transfers = jax.jit(jax.vmap(g.transfer_point, in_axes=(None, 0, 0)))
    with pytest.raises(JIT_ERRORS, match="x_j must be finite"):
        d0(F, x1, bad)
    with pytest.raises(JIT_ERRORS, match="x_j must be finite"):
        transfers(T, x1, bad)
    # The case: one NaN detection gave inf in the table and was dropped silently.
    with pytest.raises(JIT_ERRORS, match="xs_j must be finite"):
        jax.jit(g.epipolar_distance_matrix)(F, x1, bad)
    grad = jax.grad(lambda x: g.epipolar_distance(F, x1[0], x))
    with pytest.raises(eqx.EquinoxRuntimeError, match="x_j must be finite"):
        grad(bad[4])
    with pytest.raises(JIT_ERRORS, match="x_j must be finite"):
        jax.jit(grad)(bad[4])
    # Good input: the gradient is finite and the vmapped values are the loop's.
    assert np.all(np.isfinite(np.asarray(jax.jit(grad)(x2[0]))))
    loop = [float(g.epipolar_distance(F, a, b)) for a, b in zip(x1, x2, strict=True)]
    np.testing.assert_allclose(np.asarray(d0(F, x1, x2)), loop, rtol=1e-12, atol=1e-12)


def test_points_at_infinity_are_finite_input():
    """A homogeneous point with w = 0 holds no NaN or inf: its distance is inf, no error."""
    (P1, P2, _), _, (x1, _, _) = scene()
    F = g.fundamental_from_projections(P1, P2)
    assert float(g.epipolar_distance(F, x1[0], np.array([1.0, 0.0, 0.0]))) == np.inf


def test_unchecked_entry_points_give_the_same_values_and_skip_the_check():
    (P1, P2, P3), _, (x1, x2, x3) = scene(2, n=5)
    F = g.fundamental_from_projections(P1, P2)
    T = g.trifocal_from_projections(P1, P2, P3)
    pairs = [
        (g.epipolar_distance, (F, x1[0], x2[1])),
        (g.epipolar_distance_matrix, (F, x1, x2)),
        (g.transfer_point, (T, x1[0], x2[0])),
        (g.trifocal_distance, (T, x1[0], x2[0], x3[1])),
        (g.trifocal_distance_tensor, (T, x1, x2, x3)),
    ]
    for fn, args in pairs:
        np.testing.assert_array_equal(
            np.asarray(jax.jit(fn)(*args)),
            np.asarray(jax.jit(lambda *a, fn=fn: fn(*a, check=False))(*args)),
        )
    nan = np.array([np.nan, 1.0])
    out = g.transfer_point(T, nan, x2[0], check=False)  # no error: the caller's choice
    assert not np.all(np.isfinite(np.asarray(out)))


# --- triangulation: rank of P, camera centres, rays -----------------------------------------


def triangulations():
    """`(triangulate, the error it raises)`, eager and jitted."""
    return [
        pytest.param(g.triangulate, eqx.EquinoxRuntimeError, id="eager"),
        pytest.param(eqx.filter_jit(g.triangulate), eqx.EquinoxRuntimeError, id="filter_jit"),
        pytest.param(jax.jit(g.triangulate), JIT_ERRORS, id="jit"),
    ]


@pytest.mark.parametrize("tri, error", triangulations())
def test_triangulate_rank_deficient_projection_is_an_error(tri, error):
    (P1, P2, P3), X, (x1, x2, x3) = scene(3)
    bad = P2.copy()
    bad[2] = bad[0] + bad[1]  # rank 2: before the check, a finite but wrong point came back
    with pytest.raises(error, match=r"Ps\[1\] must have rank 3"):
        tri(np.stack([P1, bad, P3]), np.stack([x1[0], x2[0], x3[0]]))
    with pytest.raises(error, match=r"Ps\[0\] must have rank 3"):
        tri(np.stack([np.zeros((3, 4)), P2]), np.stack([x1[0], x2[0]]))


@pytest.mark.parametrize("tri, error", triangulations())
def test_triangulate_coincident_centres_is_an_error(tri, error):
    rng = np.random.default_rng(4)
    (P1, _, _), X, (x1, _, _) = scene(4)
    # The same source turned about itself: P2 = K2 R2 [I | -C] with the centre C of P1.
    M = P1[:, :3]
    C = -np.linalg.solve(M, P1[:, 3])
    K2 = np.array([[4200.0, 0, 1300], [0, 4150, 1100], [0, 0, 1]])
    c, s = np.cos(0.2), np.sin(0.2)
    R2 = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ np.linalg.qr(M)[0]
    P2 = K2 @ R2 @ np.c_[np.eye(3), -C]
    x2 = project_np(P2, X)
    with pytest.raises(error, match="Ps must have at least two distinct camera centres"):
        tri(np.stack([P1, P2]), np.stack([x1[0], x2[0] + rng.normal(size=2)]))


@pytest.mark.parametrize("tri, error", triangulations())
def test_triangulate_point_on_the_baseline_is_an_error(tri, error):
    (P1, P2, _), _, _ = scene(5)
    C1, C2 = (np.asarray(g.camera_center(P)) for P in (P1, P2))
    X = C1 + 3.0 * (C2 - C1)  # on the line through both sources: both rays are that line
    xs = np.stack([project_np(P1, X[None])[0], project_np(P2, X[None])[0]])
    with pytest.raises(error, match="xs do not fix one point"):
        tri(np.stack([P1, P2]), xs)


def test_triangulate_errors_inside_vmap_name_the_argument():
    (P1, P2, P3), X, (x1, x2, x3) = scene(6, n=5)
    Ps, xs = np.stack([P1, P2, P3]), np.stack([x1, x2, x3])  # (V, n, 2)
    many = jax.jit(jax.vmap(g.triangulate, in_axes=(None, 1)))
    np.testing.assert_allclose(np.asarray(many(Ps, xs)), X, atol=1e-6)
    bad = xs.copy()
    bad[2, 3, 0] = np.nan
    with pytest.raises(JIT_ERRORS, match="xs must be finite"):
        many(Ps, bad)
    rank2 = Ps.copy()
    rank2[2, 2] = 0.0
    rank2[2, 1] = rank2[2, 0]
    with pytest.raises(JIT_ERRORS, match=r"Ps\[2\] must have rank 3"):
        many(rank2, xs)


def test_triangulate_shape_errors():
    """Wrong shapes name the argument (in the tests jaxtyping's check fires first, a
    TypeError; without it, the function's own ValueError)."""
    Ps, _ = random_views(0, 2)
    with pytest.raises((ValueError, TypeError), match="Ps"):
        g.triangulate(np.zeros((2, 4, 3)), np.zeros((2, 2)))
    with pytest.raises((ValueError, TypeError), match="xs"):
        g.triangulate(np.stack(Ps), np.zeros((2, 3)))


# --- good input: the checks change no value ----------------------------------------------


@prop
@given(seeds)
def test_checked_triangulation_agrees_with_opencv(seed):
    """The checked, jitted triangulation against OpenCV's linear DLT: the same point on exact
    correspondences."""
    (P1, P2, _), rng = random_views(seed, 3)
    X = random_points(rng, 6)
    exact = [project_np(P, X) for P in (P1, P2)]
    tri = jax.jit(jax.vmap(g.triangulate, in_axes=(None, 0)))
    Xh = cv2.triangulatePoints(P1, P2, exact[0].T.copy(), exact[1].T.copy())
    X_cv = (Xh[:3] / Xh[3]).T
    got = np.asarray(tri(np.stack([P1, P2]), np.stack(exact, axis=1)))
    assert np.max(np.linalg.norm(got - X_cv, axis=1)) < 1e-6
    np.testing.assert_allclose(got, X, atol=1e-6)


def _noisy_problems(n_problems, n_views, seed0):
    """`n_problems` fixed-seed problems of one point seen in `n_views` views with 0.1 to 3 px
    of noise: stacked `Ps` `(n, V, 3, 4)` and `xs` `(n, V, 2)`."""
    Ps, xs = [], []
    for seed in range(seed0, seed0 + n_problems):
        views, rng = random_views(seed, n_views)
        X = random_points(rng, 1)
        noise = rng.uniform(0.1, 3.0)
        Ps.append(np.stack(views))
        xs.append(np.concatenate([project_np(P, X) for P in views]))
        xs[-1] += rng.normal(scale=noise, size=xs[-1].shape)
    return np.stack(Ps), np.stack(xs)


def _rms(Ps, X, xs):
    errors = [project_np(P, X[None])[0] - x for P, x in zip(Ps, xs, strict=True)]
    return np.sqrt(np.mean(np.sum(np.square(errors), axis=-1)))


def _least_rms_point(Ps, xs, start):
    """Independent reference: the minimiser of the reprojection error by SciPy's
    Levenberg-Marquardt, in NumPy, from `start`."""
    residuals = lambda X: np.concatenate(  # noqa: E731
        [project_np(P, X[None])[0] - x for P, x in zip(Ps, xs, strict=True)]
    )
    fit = least_squares(residuals, start, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return fit.x


def test_noisy_triangulation_reprojects_at_least_as_well_as_opencv():
    """On every one of 300 fixed noisy two-view problems: the RMS reprojection error is at
    most OpenCV's linear DLT's (which is up to 0.7% above the least here) and the least,
    found independently by SciPy from OpenCV's point, to 1e-9. The minimum is flat along the
    rays (points up to 1e-5 mm apart reproject alike to 1e-9): the points agree to 1e-4 mm."""
    Ps, xs = _noisy_problems(300, 2, seed0=0)
    got = np.asarray(jax.jit(jax.vmap(g.triangulate))(Ps, xs))
    for P, x, X in zip(Ps, xs, got, strict=True):
        Xh = cv2.triangulatePoints(P[0], P[1], x[:1].T.copy(), x[1:].T.copy())[:, 0]
        X_cv = Xh[:3] / Xh[3]
        X_least = _least_rms_point(P, x, X_cv)
        assert _rms(P, X, x) <= (1 + 1e-9) * _rms(P, X_cv, x)
        assert _rms(P, X, x) <= (1 + 1e-9) * _rms(P, X_least, x)
        assert np.linalg.norm(X - X_least) < 1e-4


@pytest.mark.parametrize("n_views", [3, 5])
def test_noisy_triangulation_of_many_views_is_the_least_reprojection_error(n_views):
    """Three and five views, 100 fixed problems each: the least RMS reprojection error of
    SciPy's refinement (started from a NumPy DLT) to 1e-9, whatever scale each P comes in."""
    Ps, xs = _noisy_problems(100, n_views, seed0=1000 * n_views)
    scales = np.random.default_rng(n_views).uniform(1e-3, 1e3, size=(len(Ps), n_views, 1, 1))
    tri = jax.jit(jax.vmap(g.triangulate))
    got = np.asarray(tri(Ps, xs))
    np.testing.assert_allclose(np.asarray(tri(Ps * scales, xs)), got, atol=1e-8)
    for P, x, X in zip(Ps, xs, got, strict=True):
        rows = np.concatenate([x[:, :1] * P[:, 2] - P[:, 0], x[:, 1:] * P[:, 2] - P[:, 1]])
        Xh = np.linalg.svd(rows)[2][-1]
        X_least = _least_rms_point(P, x, Xh[:3] / Xh[3])
        assert _rms(P, X, x) <= (1 + 1e-9) * _rms(P, X_least, x)
        assert np.linalg.norm(X - X_least) < 1e-4


@prop
@given(seeds)
def test_checked_distances_equal_independent_formulas(seed):
    """eq. 5 against `|x_j^T F x_i| / |(F x_i)_12|` with F = [e_j]_x P_j P_i^+ (NumPy), eq. 6
    against the projection of the true point in the third view."""
    (P1, P2, P3), rng = random_views(seed, 3)
    X = random_points(rng, 5)
    x1, x2, x3 = (project_np(P, X) for P in (P1, P2, P3))
    x2_off = x2 + rng.normal(scale=5.0, size=x2.shape)
    F_np = fundamental_np(P1, P2)
    lines = np.c_[x1, np.ones(5)] @ F_np.T
    brute = np.abs(lines @ np.c_[x2_off, np.ones(5)].T) / np.hypot(lines[:, :1], lines[:, 1:2])
    F = jax.jit(g.fundamental_from_projections)(P1, P2)
    np.testing.assert_allclose(
        np.asarray(jax.jit(g.epipolar_distance_matrix)(F, x1, x2_off)), brute, rtol=1e-6, atol=1e-6
    )
    T = jax.jit(g.trifocal_from_projections)(P1, P2, P3)
    x3_hat = np.asarray(jax.jit(jax.vmap(g.transfer_point, in_axes=(None, 0, 0)))(T, x1, x2))
    np.testing.assert_allclose(x3_hat, x3, atol=1e-6)
    d1 = np.asarray(jax.jit(g.trifocal_distance_tensor)(T, x1, x2, x3))
    np.testing.assert_allclose(np.diagonal(np.diagonal(d1)), 0.0, atol=1e-6)


def test_checked_functions_differentiate_like_unchecked_ones():
    """`error_if` passes derivatives through unchanged."""
    (P1, P2, P3), _, (x1, x2, x3) = scene(7)
    F = g.fundamental_from_projections(P1, P2)
    T = g.trifocal_from_projections(P1, P2, P3)
    x2_off = jnp.asarray(x2[0] + np.array([3.0, -2.0]))
    for fn, args in (
        (g.epipolar_distance, (F, x1[0], x2_off)),
        (g.trifocal_distance, (T, x1[0], x2[0], x3[0] + 1.5)),
    ):
        checked = jax.jit(jax.grad(fn, argnums=(1, 2)))(*args)
        unchecked = jax.jit(jax.grad(lambda *a, fn=fn: fn(*a, check=False), argnums=(1, 2)))(*args)
        for a, b in zip(checked, unchecked, strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
            assert np.all(np.isfinite(np.asarray(a)))
    Ps, xs = np.stack([P1, P2, P3]), np.stack([x1[0], x2[0], x3[0]])
    J = jax.jit(jax.jacfwd(g.triangulate, argnums=1))(Ps, xs)
    assert J.shape == (3, 3, 2) and np.all(np.isfinite(np.asarray(J)))
