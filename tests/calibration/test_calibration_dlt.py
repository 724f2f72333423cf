"""DLT: against an independent NumPy implementation, exact recovery, error paths."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxtyping import TypeCheckError
from test_calibration_scenes import ball_target, look_at_projection, project_numpy

from xrayjax.calibration import dlt

BAD_SHAPE = (ValueError, TypeCheckError)


def numpy_dlt(X, x):
    """Hartley-normalised DLT written independently with NumPy (H&Z algorithm 7.1)."""

    def normaliser(p):
        c = p.mean(axis=0)
        s = np.sqrt(p.shape[1]) / np.mean(np.linalg.norm(p - c, axis=1))
        T = np.eye(p.shape[1] + 1) * s
        T[:-1, -1] = -s * c
        T[-1, -1] = 1.0
        return T

    T3, T2 = normaliser(X), normaliser(x)
    Xh = np.c_[X, np.ones(len(X))] @ T3.T
    xh = np.c_[x, np.ones(len(x))] @ T2.T
    rows = []
    for Xi, (u, v, _) in zip(Xh, xh, strict=True):
        rows.append(np.r_[Xi, np.zeros(4), -u * Xi])
        rows.append(np.r_[np.zeros(4), Xi, -v * Xi])
    _, _, vt = np.linalg.svd(np.array(rows))
    P = np.linalg.inv(T2) @ vt[-1].reshape(3, 4) @ T3
    return P / np.linalg.norm(P)


def same_up_to_sign(A, B):
    A = A / np.linalg.norm(A)
    B = B / np.linalg.norm(B)
    return min(np.abs(A - B).max(), np.abs(A + B).max())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dlt_equals_numpy_svd_on_noisy_data(seed):
    P = look_at_projection(angles=(0.3 + seed, -0.2, 0.5 * seed))
    X = ball_target(40, seed=seed)
    rng = np.random.default_rng(seed)
    x = project_numpy(P, X) + rng.normal(0, 0.5, (40, 2))
    assert same_up_to_sign(np.asarray(dlt(X, x)), numpy_dlt(X, x)) < 1e-9


def test_dlt_exact_without_noise_and_sign_convention():
    P = look_at_projection()
    X = ball_target(8, seed=3)
    x = project_numpy(P, X)
    Pd = np.asarray(dlt(X, x))
    assert same_up_to_sign(Pd, P) < 1e-10
    assert np.isclose(np.linalg.norm(Pd), 1.0)
    depth = np.c_[X, np.ones(len(X))] @ Pd[2]
    assert (depth > 0).all()
    np.testing.assert_allclose(project_numpy(Pd, X), x, atol=1e-7)


def test_dlt_minimal_six_points_jit_and_float32():
    P = look_at_projection()
    X = ball_target(6, seed=4)
    x = project_numpy(P, X)
    Pj = np.asarray(jax.jit(dlt)(X, x))
    assert same_up_to_sign(Pj, P) < 1e-8
    P32 = dlt(jnp.asarray(X, jnp.float32), jnp.asarray(x, jnp.float32))
    assert P32.dtype == jnp.float32
    np.testing.assert_allclose(project_numpy(np.asarray(P32, np.float64), X), x, atol=0.05)


def test_dlt_errors():
    P = look_at_projection()
    X = ball_target(10, seed=5)
    x = project_numpy(P, X)
    with pytest.raises(ValueError, match="at least 6"):
        dlt(X[:5], x[:5])
    # shape errors: ValueError naming the argument (or, with the test suite's run-time
    # jaxtyping checks, a TypeCheckError naming it)
    with pytest.raises(BAD_SHAPE, match="same number|parameter 'x'"):
        dlt(X, x[:9])
    with pytest.raises(BAD_SHAPE, match=r"X: expected shape|parameter 'X'"):
        dlt(X[:, :2], x)
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="x: must be finite"):
        dlt(X, bad)
    flat = X.copy()
    flat[:, 2] = 0.0
    with pytest.raises(ValueError, match="coplanar"):
        dlt(flat, project_numpy(P, flat))
    tilted = flat @ np.array([[1, 0, 0.2], [0, 1, -0.1], [0, 0, 1.0]]).T + 5.0
    with pytest.raises(ValueError, match="coplanar"):
        dlt(tilted, project_numpy(P, tilted))
    with pytest.raises(Exception, match="coplanar"):
        jax.jit(dlt)(flat, project_numpy(P, flat)).block_until_ready()
