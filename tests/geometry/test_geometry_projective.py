"""Projection, rotations, P = K[R|t] and its decomposition."""

import cv2
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scenes_geometry import (
    project_np,
    random_points,
    random_views,
    rot_x,
    rot_y,
    rot_z,
    stage_camera,
)

from xrayjax import geometry as g

seeds = st.integers(0, 2**32 - 1)


def test_homogeneous_round_trip():
    x = np.random.default_rng(0).normal(size=(4, 5, 2))
    np.testing.assert_allclose(g.dehomogenize(g.homogeneous(x)), x, rtol=1e-14)
    assert g.homogeneous(x).shape == (4, 5, 3)


def test_dehomogenize_point_at_infinity_is_inf_not_nan():
    out = np.asarray(g.dehomogenize(jnp.array([2.0, -1.0, 0.0])))
    assert out[0] == np.inf and out[1] == -np.inf
    assert np.asarray(g.dehomogenize(jnp.array([0.0, 3.0, 0.0])))[0] == 0.0


def test_rotations_match_closed_forms_and_mery_convention():
    wx, wy, wz = 0.3, -0.7, 1.1
    np.testing.assert_allclose(g.rotation_x(wx), rot_x(wx), atol=1e-15)
    np.testing.assert_allclose(g.rotation_y(wy), rot_y(wy), atol=1e-15)
    np.testing.assert_allclose(g.rotation_z(wz), rot_z(wz), atol=1e-15)
    R = np.asarray(g.rotation_matrix(wx, wy, wz))
    # The first row of Mery's rotation_matrix_3d: (cos wy cos wz, -cos wy sin wz, sin wy).
    np.testing.assert_allclose(
        R[0], [np.cos(wy) * np.cos(wz), -np.cos(wy) * np.sin(wz), np.sin(wy)], atol=1e-15
    )
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.isclose(np.linalg.det(R), 1.0)


@settings(max_examples=25, deadline=None)
@given(seeds)
def test_project_matches_numpy(seed):
    (P,), rng = random_views(seed, 1)
    X = random_points(rng, 7)
    np.testing.assert_allclose(g.project(P, X), project_np(P, X), rtol=1e-12)


@settings(max_examples=25, deadline=None)
@given(seeds, st.floats(0.01, 1e4))
def test_decompose_projection_round_trip(seed, scale):
    rng = np.random.default_rng(seed)
    P, K, R, t = stage_camera(rng.uniform(-3, 3), rng)
    K2, R2, t2 = (np.asarray(a) for a in g.decompose_projection(scale * P * rng.choice([-1, 1])))
    np.testing.assert_allclose(K2, K / K[2, 2], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(R2, R, atol=1e-10)
    np.testing.assert_allclose(t2, t, rtol=1e-9, atol=1e-7)
    assert np.all(np.diag(K2) > 0) and np.isclose(np.linalg.det(R2), 1.0)


def test_decompose_projection_matches_opencv():
    P, *_ = stage_camera(0.4, np.random.default_rng(3))
    K_cv, R_cv, C_cv, *_ = cv2.decomposeProjectionMatrix(P)
    K, R, t = (np.asarray(a) for a in g.decompose_projection(P))
    np.testing.assert_allclose(K, K_cv / K_cv[2, 2], rtol=1e-9)
    np.testing.assert_allclose(R, R_cv, atol=1e-10)
    C = (C_cv[:3] / C_cv[3]).ravel()
    np.testing.assert_allclose(g.camera_center(P), C, rtol=1e-9)
    np.testing.assert_allclose(-R.T @ t, C, rtol=1e-9)


def test_camera_center_is_null_vector():
    (P,), _ = random_views(5, 1)
    C = np.asarray(g.camera_center(P))
    assert np.linalg.norm(P @ np.r_[C, 1]) < 1e-9 * np.linalg.norm(P)


def test_project_batched_equals_loop_and_jit():
    (P,), rng = random_views(9, 1)
    X = random_points(rng, 6)
    loop = np.stack([np.asarray(g.project(P, x)) for x in X])
    np.testing.assert_allclose(jax.jit(g.project)(P, X), loop, rtol=1e-12)


def test_project_gradient_matches_finite_differences():
    (P,), rng = random_views(11, 1)
    X = random_points(rng, 1)[0]
    J = np.asarray(jax.jacfwd(g.project, argnums=1)(P, X))
    h = 1e-5
    J_fd = np.stack(
        [
            (project_np(P, (X + h * e)[None]) - project_np(P, (X - h * e)[None]))[0] / (2 * h)
            for e in np.eye(3)
        ],
        axis=1,
    )
    np.testing.assert_allclose(J, J_fd, rtol=1e-6)


def test_rank_deficient_projection_is_an_error():
    P = np.zeros((3, 4))
    P[0, 0] = P[1, 1] = 1.0
    with pytest.raises(eqx.EquinoxRuntimeError, match="P must have rank 3"):
        g.camera_center(P)
    with pytest.raises(eqx.EquinoxRuntimeError, match="P must have rank 3"):
        eqx.filter_jit(g.decompose_projection)(P)


def test_non_finite_projection_is_an_error():
    (P,), _ = random_views(1, 1)
    P = P.copy()
    P[1, 2] = np.nan
    with pytest.raises(eqx.EquinoxRuntimeError, match="P must be finite"):
        g.camera_center(P)


def test_wrong_shapes_name_the_argument():
    with pytest.raises(Exception, match="P"):
        g.project(np.eye(3), np.zeros((2, 3)))
    with pytest.raises(Exception, match="X"):
        g.project(np.zeros((3, 4)), np.zeros((2, 4)))
