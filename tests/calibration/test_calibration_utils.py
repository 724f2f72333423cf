"""Small public helpers: robust weights, Hartley normalisation, Rodrigues, reprojection RMS."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxtyping import TypeCheckError
from test_calibration_scenes import ball_target, look_at_projection, project_numpy

from xrayjax.calibration import (
    normalizing_transform,
    reprojection_rms,
    robust_weights,
    rotation_from_vector,
)


def test_robust_weights_closed_forms():
    e = jnp.asarray([0.0, 0.5, 1.0, 2.0, 10.0])
    np.testing.assert_allclose(robust_weights(e, "l2", 1.0), 1.0)
    np.testing.assert_allclose(robust_weights(e, "huber", 1.0), [1, 1, 1, 0.5, 0.1])
    np.testing.assert_allclose(robust_weights(e, "cauchy", 2.0), 1 / (1 + (np.asarray(e) / 2) ** 2))
    with pytest.raises((ValueError, TypeCheckError), match="loss"):
        robust_weights(e, "tukey", 1.0)


@pytest.mark.parametrize("d", [2, 3])
def test_normalizing_transform(d):
    rng = np.random.default_rng(d)
    p = rng.normal(5.0, 30.0, (50, d))
    T = np.asarray(normalizing_transform(p))
    q = np.c_[p, np.ones(50)] @ T.T
    np.testing.assert_allclose(q[:, -1], 1.0)
    np.testing.assert_allclose(q[:, :-1].mean(axis=0), 0.0, atol=1e-10)
    assert np.mean(np.linalg.norm(q[:, :-1], axis=1)) == pytest.approx(np.sqrt(d))


def test_rotation_from_vector_matches_opencv_and_is_smooth_at_zero():
    rng = np.random.default_rng(0)
    for w in [*rng.normal(0, 1.5, (5, 3)), np.array([np.pi, 0, 0]), np.zeros(3)]:
        R = np.asarray(rotation_from_vector(jnp.asarray(w)))
        np.testing.assert_allclose(R, cv2.Rodrigues(w)[0], atol=1e-12)
    # finite gradient at the identity (the small-angle branch)
    g = jax.jacfwd(lambda w: rotation_from_vector(w)[0, 1])(jnp.zeros(3))
    np.testing.assert_allclose(g, [0, 0, -1], atol=1e-12)


def test_reprojection_rms():
    P = look_at_projection()
    X = ball_target(12, seed=2)
    x = project_numpy(P, X) + np.array([0.3, -0.4])
    assert reprojection_rms(P, X, x) == pytest.approx(0.5)
