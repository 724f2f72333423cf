"""Fundamental matrix, epipolar distances (eq. 5), trifocal transfer (eq. 6), triangulation."""

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scenes_geometry import (
    HEIGHT,
    WIDTH,
    fundamental_np,
    project_np,
    random_points,
    random_views,
    stage_camera,
)

from xrayjax import geometry as g

seeds = st.integers(0, 2**32 - 1)
prop = settings(max_examples=15, deadline=None)

# Jitted, batched entry points: hypothesis calls them with new values of the same shapes.
fundamental = jax.jit(g.fundamental_from_projections)
trifocal = jax.jit(g.trifocal_from_projections)
distances = jax.jit(jax.vmap(g.epipolar_distance, in_axes=(None, 0, 0)))
distance_matrix = jax.jit(g.epipolar_distance_matrix)
transfers = jax.jit(jax.vmap(g.transfer_point, in_axes=(None, 0, 0)))
triangulate_all = jax.jit(jax.vmap(g.triangulate, in_axes=(None, 0)))
reprojection_all = jax.jit(jax.vmap(g.reprojection_errors, in_axes=(None, 0, 0)))


def h(x):
    return np.concatenate([x, np.ones(x.shape[:-1] + (1,))], axis=-1)


def line_distance_np(line, p):
    """Brute force: the minimum distance from p to 20001 points sampled along the line."""
    a, b, c = line
    foot = -c * np.array([a, b]) / (a * a + b * b)
    direction = np.array([-b, a]) / np.hypot(a, b)
    s = (p - foot) @ direction
    ts = s + np.linspace(-1, 1, 20001)
    pts = foot + ts[:, None] * direction
    return np.min(np.linalg.norm(pts - p, axis=1))


# --- fundamental matrix and eq. 5 -------------------------------------------------------


@prop
@given(seeds)
def test_epipolar_constraint_holds(seed):
    (P1, P2), rng = random_views(seed, 2)
    X = random_points(rng, 30)
    x1, x2 = project_np(P1, X), project_np(P2, X)
    F = np.asarray(fundamental(P1, P2))
    assert np.isclose(np.linalg.norm(F), 1.0)
    residual = np.abs(np.einsum("ni,ij,nj->n", h(x2), F, h(x1)))
    scale = np.linalg.norm(h(x2), axis=1) * np.linalg.norm(h(x1), axis=1)
    assert np.max(residual / scale) < 1e-9


@prop
@given(seeds)
def test_fundamental_matches_pseudo_inverse_formula(seed):
    (P1, P2), _ = random_views(seed, 2)
    F = np.asarray(fundamental(P1, P2))
    F_ref = fundamental_np(P1, P2)
    assert min(np.abs(F - F_ref).max(), np.abs(F + F_ref).max()) < 1e-8


@prop
@given(seeds)
def test_epipolar_distance_is_brute_force_point_line_distance(seed):
    (P1, P2), rng = random_views(seed, 2)
    X = random_points(rng, 5)
    x1 = project_np(P1, X)
    x2 = project_np(P2, X) + rng.normal(scale=30, size=(5, 2))
    F = fundamental(P1, P2)
    d = np.asarray(distances(F, x1, x2))
    ref = [line_distance_np(np.asarray(F) @ h(a), b) for a, b in zip(x1, x2, strict=True)]
    np.testing.assert_allclose(d, ref, atol=1e-4)


@prop
@given(seeds)
def test_epipolar_distance_zero_for_true_correspondences(seed):
    (P1, P2), rng = random_views(seed, 2)
    X = random_points(rng, 10)
    D = np.asarray(distance_matrix(fundamental(P1, P2), project_np(P1, X), project_np(P2, X)))
    assert np.max(np.abs(np.diag(D))) < 1e-7
    assert D.shape == (10, 10)


def test_epipolar_distance_matrix_equals_python_loop():
    (P1, P2), rng = random_views(3, 2)
    a, b = project_np(P1, random_points(rng, 6)), project_np(P2, random_points(rng, 4))
    F = g.fundamental_from_projections(P1, P2)
    loop = np.array([[float(g.epipolar_distance(F, p, q)) for q in b] for p in a])
    np.testing.assert_allclose(g.epipolar_distance_matrix(F, a, b), loop, rtol=1e-12)


def test_epipolar_lines_match_opencv():
    (P1, P2), rng = random_views(21, 2)
    x1 = project_np(P1, random_points(rng, 8))
    F = np.asarray(g.fundamental_from_projections(P1, P2))
    lines_cv = cv2.computeCorrespondEpilines(x1.reshape(-1, 1, 2), 1, F).reshape(-1, 3)
    lines = np.asarray(jax.vmap(g.epipolar_line, in_axes=(None, 0))(F, x1))
    signs = np.sign(np.sum(lines * lines_cv, axis=1, keepdims=True))
    np.testing.assert_allclose(lines, signs * lines_cv, atol=1e-6)


def test_symmetric_and_sampson_distances():
    (P1, P2), rng = random_views(4, 2)
    X = random_points(rng, 4)
    x1, x2 = project_np(P1, X), project_np(P2, X)
    F = g.fundamental_from_projections(P1, P2)
    for a, b in zip(x1, x2, strict=True):
        assert float(g.symmetric_epipolar_distance(F, a, b)) < 1e-7
        assert float(g.sampson_distance(F, a, b)) < 1e-7
    a, b = x1[0], x2[0] + np.array([0.0, 5.0])
    d_j = float(g.epipolar_distance(F, a, b))
    d_i = float(g.epipolar_distance(np.asarray(F).T, b, a))
    assert np.isclose(float(g.symmetric_epipolar_distance(F, a, b)), np.sqrt((d_i**2 + d_j**2) / 2))
    # Sampson is a first-order approximation of the geometric error: between the one-sided
    # distances' RMS and the smaller of the two, for a small offset.
    s = float(g.sampson_distance(F, a, b))
    assert 0.4 * min(d_i, d_j) < s < 1.01 * max(d_i, d_j)


def test_epipole_images_other_camera_centre():
    (P1, P2), _ = random_views(8, 2)
    F = g.fundamental_from_projections(P1, P2)
    e1 = np.asarray(g.epipole(F))
    e2 = np.asarray(g.epipole(np.asarray(F).T))
    C1, C2 = np.asarray(g.camera_center(P1)), np.asarray(g.camera_center(P2))
    np.testing.assert_allclose(e1[:2] / e1[2], project_np(P1, C2[None])[0], rtol=1e-7)
    np.testing.assert_allclose(e2[:2] / e2[2], project_np(P2, C1[None])[0], rtol=1e-7)


def test_point_on_epipole_and_point_at_infinity_are_defined():
    (P1, P2), _ = random_views(8, 2)
    F = g.fundamental_from_projections(P1, P2)
    e1 = np.asarray(g.epipole(F))
    e2 = np.asarray(g.epipole(np.asarray(F).T))
    e1p, e2p = e1[:2] / e1[2], e2[:2] / e2[2]
    # x_i on the epipole: its ray is the baseline, imaged at the epipole of view j.
    q = e2p + np.array([3.0, 4.0])
    assert np.isclose(float(g.epipolar_distance(F, e1, q)), 5.0, rtol=1e-6)
    assert np.all(np.asarray(g.epipolar_line(F, e1)) == 0)
    # x_j at infinity: not an image point, infinitely far from every line.
    assert float(g.epipolar_distance(F, e1p + 1.0, jnp.array([1.0, 2.0, 0.0]))) == np.inf
    D = np.asarray(g.epipolar_distance_matrix(F, np.stack([e1p, e1p + 50]), np.stack([q, q])))
    assert np.all(np.isfinite(D))


def test_epipolar_distance_gradient_matches_finite_differences():
    (P1, P2), rng = random_views(12, 2)
    X = random_points(rng, 1)
    a = project_np(P1, X)[0]
    b = project_np(P2, X)[0] + np.array([7.0, -3.0])
    F = g.fundamental_from_projections(P1, P2)
    grad = np.asarray(jax.jit(jax.grad(g.epipolar_distance, argnums=2))(F, a, b))
    eps = 1e-4
    fd = [
        (
            float(g.epipolar_distance(F, a, b + eps * e))
            - float(g.epipolar_distance(F, a, b - eps * e))
        )
        / (2 * eps)
        for e in np.eye(2)
    ]
    np.testing.assert_allclose(grad, fd, rtol=1e-5)
    # The gradient of F through the determinants exists and is finite.
    dF = jax.jit(
        jax.grad(lambda P: g.epipolar_distance(g.fundamental_from_projections(P, P2), a, b))
    )(P1)
    assert np.all(np.isfinite(np.asarray(dF)))


def test_coincident_centres_are_an_error():
    rng = np.random.default_rng(0)
    P, K, R, t = stage_camera(0.1, rng)
    P_rotated = K @ np.c_[g.rotation_z(0.3) @ R, g.rotation_z(0.3) @ t]  # same centre
    with pytest.raises(eqx.EquinoxRuntimeError, match="coincident camera centres"):
        g.fundamental_from_projections(P, P_rotated)


def test_non_finite_inputs_are_errors():
    (P1, P2), _ = random_views(1, 2)
    bad = P1.copy()
    bad[0, 0] = np.inf
    with pytest.raises(eqx.EquinoxRuntimeError, match="P_i must be finite"):
        g.fundamental_from_projections(bad, P2)
    F = g.fundamental_from_projections(P1, P2)
    with pytest.raises(eqx.EquinoxRuntimeError, match="F must be finite"):
        g.epipolar_distance_matrix(np.full((3, 3), np.nan), np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="x_i must be a pixel point"):
        g.epipolar_distance(F, np.zeros(4), np.zeros(2))


# --- trifocal tensor and eq. 6 ----------------------------------------------------------


@prop
@given(seeds)
def test_transfer_reproduces_projection_in_third_view(seed):
    (P1, P2, P3), rng = random_views(seed, 3)
    X = random_points(rng, 20)
    x3 = np.asarray(transfers(trifocal(P1, P2, P3), project_np(P1, X), project_np(P2, X)))
    np.testing.assert_allclose(x3, project_np(P3, X), atol=1e-6)


@prop
@given(seeds)
def test_transfer_accurate_on_the_trifocal_plane(seed):
    # With a rotation stage the three sources lie in one plane; points on it are exactly where
    # epipolar transfer (intersecting two epipolar lines) degenerates. The trifocal transfer with
    # the perpendicular line must stay exact there and near it.
    (P1, P2, P3), rng = random_views(seed, 3)
    C = np.stack([np.asarray(g.camera_center(P)) for P in (P1, P2, P3)])
    normal = np.cross(C[1] - C[0], C[2] - C[0])
    normal /= np.linalg.norm(normal)
    X = random_points(rng, 20)
    X = X - ((X - C[0]) @ normal)[:, None] * normal  # onto the plane
    X[10:] += normal * rng.uniform(-1e-3, 1e-3, size=(10, 1))  # and just off it
    x3 = np.asarray(transfers(trifocal(P1, P2, P3), project_np(P1, X), project_np(P2, X)))
    np.testing.assert_allclose(x3, project_np(P3, X), atol=1e-6)


def test_transfer_of_off_line_point_is_transfer_of_its_foot():
    (P1, P2, P3), rng = random_views(2, 3)
    X = random_points(rng, 1)
    x1, x2 = project_np(P1, X)[0], project_np(P2, X)[0]
    F = np.asarray(g.fundamental_from_projections(P1, P2))
    line = F @ h(x1)
    normal = line[:2] / np.linalg.norm(line[:2])
    T = g.trifocal_from_projections(P1, P2, P3)
    moved = np.asarray(g.transfer_point(T, x1, x2 + 4.0 * normal))
    np.testing.assert_allclose(moved, project_np(P3, X)[0], atol=1e-6)


def test_trifocal_incidence_relation():
    # Point-line-line incidence x^a l'_q l''_r T[a, q, r] = 0 for lines through the images.
    (P1, P2, P3), rng = random_views(6, 3)
    X = random_points(rng, 1)
    x1, x2, x3 = (project_np(P, X)[0] for P in (P1, P2, P3))
    T = np.asarray(g.trifocal_from_projections(P1, P2, P3))
    for _ in range(5):
        l2 = np.cross(h(x2), h(x2 + rng.normal(size=2)))
        l3 = np.cross(h(x3), h(x3 + rng.normal(size=2)))
        val = np.einsum("a,q,r,aqr->", h(x1), l2, l3, T)
        assert abs(val) < 1e-9 * np.linalg.norm(h(x1)) * np.linalg.norm(l2) * np.linalg.norm(l3)


def test_trifocal_distance_tensor_equals_python_loop():
    (P1, P2, P3), rng = random_views(7, 3)
    xs = [project_np(P, random_points(rng, n)) for P, n in ((P1, 3), (P2, 4), (P3, 2))]
    T = g.trifocal_from_projections(P1, P2, P3)
    D = np.asarray(g.trifocal_distance_tensor(T, *xs))
    loop = np.array(
        [[[float(g.trifocal_distance(T, a, b, c)) for c in xs[2]] for b in xs[1]] for a in xs[0]]
    )
    assert D.shape == (3, 4, 2)
    np.testing.assert_allclose(D, loop, rtol=1e-10)


def test_trifocal_distance_is_eq6():
    (P1, P2, P3), rng = random_views(13, 3)
    X = random_points(rng, 1)
    x1, x2, x3 = (project_np(P, X)[0] for P in (P1, P2, P3))
    T = g.trifocal_from_projections(P1, P2, P3)
    assert float(g.trifocal_distance(T, x1, x2, x3)) < 1e-6
    assert np.isclose(
        float(g.trifocal_distance(T, x1, x2, x3 + np.array([6.0, 8.0]))), 10.0, atol=1e-6
    )


def test_transfer_from_the_epipole_is_inf():
    (P1, P2, P3), _ = random_views(13, 3)
    e = np.asarray(g.epipole(g.fundamental_from_projections(P1, P2)))
    T = g.trifocal_from_projections(P1, P2, P3)
    out = np.asarray(g.transfer_point(T, e[:2] / e[2], np.array([100.0, 100.0])))
    assert np.all(np.isinf(out))
    assert (
        float(g.trifocal_distance(T, e[:2] / e[2], np.array([100.0, 100.0]), np.zeros(2))) == np.inf
    )


# --- triangulation ----------------------------------------------------------------------


@prop
@given(seeds, st.integers(2, 5))
def test_triangulate_inverts_project(seed, n_views):
    Ps, rng = random_views(seed, n_views)
    X = random_points(rng, 5)
    xs = np.stack([project_np(P, X) for P in Ps], axis=1)  # (n, V, 2)
    Xt = np.asarray(triangulate_all(np.stack(Ps), xs))
    np.testing.assert_allclose(Xt, X, atol=1e-7)
    errors = np.asarray(reprojection_all(np.stack(Ps), Xt, xs))
    assert errors.shape == (5, n_views) and errors.max() < 1e-7


def test_triangulate_matches_opencv_with_noise():
    (P1, P2), rng = random_views(17, 2)
    X = random_points(rng, 10)
    x1 = project_np(P1, X) + rng.normal(scale=0.5, size=(10, 2))
    x2 = project_np(P2, X) + rng.normal(scale=0.5, size=(10, 2))
    Xh = cv2.triangulatePoints(P1, P2, x1.T, x2.T)
    X_cv = (Xh[:3] / Xh[3]).T
    Xt = np.asarray(
        jax.vmap(g.triangulate, in_axes=(None, 0))(np.stack([P1, P2]), np.stack([x1, x2], 1))
    )
    # OpenCV's linear DLT weights each point's rows by its depth; ours is the least
    # reprojection error, near OpenCV's point (well within the noise) and, point by point,
    # reprojecting at least as well.
    assert np.max(np.linalg.norm(Xt - X_cv, axis=1)) < 0.2
    assert np.max(np.linalg.norm(Xt - X, axis=1)) < 5.0

    def rms(Y):  # per point, over both views
        views = ((P1, x1), (P2, x2))
        return np.sqrt(np.mean([np.sum((project_np(P, Y) - x) ** 2, 1) for P, x in views], 0))

    assert np.all(rms(Xt) <= (1 + 1e-9) * rms(X_cv))


def test_triangulate_gradient_is_finite_and_matches_fd():
    Ps, rng = random_views(19, 3)
    X = random_points(rng, 1)
    xs = np.stack([project_np(P, X)[0] for P in Ps])
    J = np.asarray(jax.jit(jax.jacfwd(g.triangulate, argnums=1))(np.stack(Ps), xs))
    eps = 1e-4
    d = np.zeros_like(xs)
    d[0, 0] = eps
    fd = (
        np.asarray(g.triangulate(np.stack(Ps), xs + d))
        - np.asarray(g.triangulate(np.stack(Ps), xs - d))
    ) / (2 * eps)
    np.testing.assert_allclose(J[:, 0, 0], fd, rtol=1e-4, atol=1e-9)


def test_triangulate_errors():
    Ps, _ = random_views(0, 2)
    with pytest.raises(ValueError, match="at least 2 views"):
        g.triangulate(np.stack(Ps[:1]), np.zeros((1, 2)))
    with pytest.raises(Exception, match="xs"):
        g.triangulate(np.stack(Ps), np.zeros((3, 2)))
    with pytest.raises(eqx.EquinoxRuntimeError, match="xs must be finite"):
        g.triangulate(np.stack(Ps), np.array([[np.nan, 1.0], [2.0, 3.0]]))


# --- float32 on a full-size detector, no retracing ------------------------------------------


def test_float32_within_a_millipixel_on_full_size_images():
    rng = np.random.default_rng(0)
    Ps = [
        stage_camera(gm, rng, focal=4000.0, distance=700.0, tilt=0.0)[0] for gm in (0.0, 0.1, -0.2)
    ]
    X = random_points(rng, 300, radius=150)
    xs = [project_np(P, X) for P in Ps]
    inside = np.all(
        [(x[:, 0] > 0) & (x[:, 0] < WIDTH) & (x[:, 1] > 0) & (x[:, 1] < HEIGHT) for x in xs], axis=0
    )
    xs = [x[inside] for x in xs]
    f32 = [np.float32(P) for P in Ps]
    offset = rng.normal(scale=20, size=xs[1].shape)
    F64 = fundamental(Ps[0], Ps[1])
    F32 = fundamental(f32[0], f32[1])
    assert F32.dtype == jnp.float32
    d64 = np.asarray(distances(F64, xs[0], xs[1] + offset))
    d32 = np.asarray(distances(F32, np.float32(xs[0]), np.float32(xs[1] + offset)))
    assert np.max(np.abs(d32 - d64)) < 1e-3
    T32 = g.trifocal_from_projections(*f32)
    x3 = np.asarray(
        jax.vmap(g.transfer_point, in_axes=(None, 0, 0))(T32, np.float32(xs[0]), np.float32(xs[1]))
    )
    err = np.linalg.norm(x3 - xs[2], axis=1)
    # Pixel coordinates near 2700 carry 2.4e-4 px of float32 rounding each; the transfer
    # chains a few such operations.
    assert np.median(err) < 1e-3 and np.max(err) < 3e-3
    Xt = np.asarray(
        jax.vmap(g.triangulate, in_axes=(None, 0))(np.stack(f32), np.float32(np.stack(xs, 1)))
    )
    reproj = np.linalg.norm(project_np(Ps[1], np.float64(Xt)) - xs[1], axis=1)
    assert np.max(reproj) < 1e-3


def test_entry_points_do_not_retrace():
    (P1, P2, P3), rng = random_views(5, 3)

    @jax.jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def pipeline(P1, P2, P3, a, b, c):
        F = g.fundamental_from_projections(P1, P2)
        T = g.trifocal_from_projections(P1, P2, P3)
        return g.epipolar_distance_matrix(F, a, b), g.trifocal_distance_tensor(T, a, b, c)

    for _ in range(3):
        pts = [project_np(P, random_points(rng, 4)) for P in (P1, P2, P3)]
        pipeline(P1, P2, P3, *pts)
