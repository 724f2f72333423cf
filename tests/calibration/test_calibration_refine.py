"""Refinement of P: image pipeline accuracy on held-out points, robust losses, monotone cost,
agreement with scipy.optimize.least_squares, failure reporting and error paths."""

import logging

import equinox as eqx
import jax
import numpy as np
import optimistix as optx
import pytest
import scipy.optimize
from jaxtyping import TypeCheckError
from test_calibration_scenes import ball_target, look_at_projection, project_numpy, render_blobs

from xrayjax.calibration import detect_markers, dlt, match_markers, refine_projection

BAD_SHAPE = (ValueError, TypeCheckError)
SHAPE = (480, 640)


def rms(a, b):
    return float(np.sqrt(np.mean(np.sum((np.asarray(a) - np.asarray(b)) ** 2, axis=-1))))


def test_image_pipeline_reprojects_held_out_points_within_a_tenth_of_a_pixel():
    P = look_at_projection()
    X = ball_target(50, seed=11, P=P, shape=SHAPE)
    image = render_blobs(SHAPE, project_numpy(P, X), noise=0.01, seed=12)
    centres, _ = detect_markers(image, "dark")
    P_nominal = look_at_projection(principal=(326.0, 236.0), angles=(0.31, -0.21, 0.5))
    det, idx = match_markers(centres, X, P_nominal, max_distance=10.0, iterations=2)
    assert len(idx) == 50
    fit = refine_projection(dlt(X[idx], centres[det]), X[idx], centres[det])
    assert bool(fit.success) and fit.result == optx.RESULTS.successful
    assert float(fit.rms) < 0.08  # the detection noise, per point
    held_out = np.random.default_rng(13).uniform(-40, 40, (200, 3))
    assert rms(project_numpy(np.asarray(fit.P), held_out), project_numpy(P, held_out)) < 0.1
    np.testing.assert_allclose(
        fit.residuals, project_numpy(np.asarray(fit.P), X[idx]) - centres[det], atol=1e-8
    )


def corrupted(seed, n=60, fraction=0.1, noise=0.2):
    P = look_at_projection(angles=(0.2, 0.1 * seed, -0.3))
    X = ball_target(n, seed=seed)
    rng = np.random.default_rng(seed)
    clean = project_numpy(P, X) + rng.normal(0, noise, (n, 2))
    x = clean.copy()
    bad = rng.choice(n, int(fraction * n), replace=False)
    x[bad] += rng.uniform(8, 30, (len(bad), 2)) * rng.choice([-1, 1], (len(bad), 2))
    inlier = np.ones(n, bool)
    inlier[bad] = False
    return P, X, x, inlier


@pytest.mark.parametrize("seed", [0, 1])
def test_robust_losses_resist_ten_percent_outliers(seed):
    P, X, x, inlier = corrupted(seed)
    P0 = dlt(X, x)
    inlier_rms = {}
    for loss in ("l2", "huber", "cauchy"):
        fit = refine_projection(P0, X, x, loss)
        inlier_rms[loss] = rms(project_numpy(np.asarray(fit.P), X[inlier]), x[inlier])
        if loss != "l2":
            assert bool(fit.success)
            assert np.array_equal(np.asarray(fit.inliers), inlier)  # flags exactly the outliers
            held = np.random.default_rng(5).uniform(-40, 40, (100, 3))
            assert rms(project_numpy(np.asarray(fit.P), held), project_numpy(P, held)) < 0.35
    assert inlier_rms["huber"] < 0.5 and inlier_rms["cauchy"] < 0.5
    assert inlier_rms["l2"] > 2.0 * max(inlier_rms["huber"], inlier_rms["cauchy"])


def huber(e, c=1.0):
    return np.where(e <= c, 0.5 * e**2, c * e - 0.5 * c**2)


def cauchy(e, c=1.0):
    return 0.5 * c**2 * np.log1p((e / c) ** 2)


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_refinement_never_increases_the_cost(seed):
    P, X, x, _ = corrupted(seed, fraction=0.1)
    rng = np.random.default_rng(seed)
    starts = [np.asarray(dlt(X, x)), P * (1 + rng.normal(0, 2e-3, P.shape))]
    for P0 in starts:
        for loss, rho in (("l2", lambda e: 0.5 * e**2), ("huber", huber), ("cauchy", cauchy)):
            fit = refine_projection(P0, X, x, loss)
            before = rho(np.linalg.norm(project_numpy(P0, X) - x, axis=1)).sum()
            after = rho(np.linalg.norm(project_numpy(np.asarray(fit.P), X) - x, axis=1)).sum()
            assert after <= before * (1 + 1e-12)


def test_matches_scipy_least_squares():
    P, X, x, _ = corrupted(5, fraction=0.0, noise=0.5)
    P0 = np.asarray(dlt(X, x)) * (1 + 1e-3 * np.random.default_rng(6).normal(size=(3, 4)))
    # scipy: the same cost over a plain 11-parameter chart (P[2, 3] fixed), written with NumPy
    scale = P0[2, 3]

    Xh = np.c_[X, np.ones(len(X))]

    def residuals(p):
        Pp = np.append(p, scale).reshape(3, 4)
        return (project_numpy(Pp, X) - x).ravel()

    def jacobian(p):
        # analytic: u = a.Xh / c.Xh, v = b.Xh / c.Xh, c[3] fixed
        Pp = np.append(p, scale).reshape(3, 4)
        w = Xh @ Pp[2]
        uv = project_numpy(Pp, X)
        J = np.zeros((len(X), 2, 12))
        J[:, 0, 0:4] = Xh / w[:, None]
        J[:, 1, 4:8] = Xh / w[:, None]
        J[:, 0, 8:12] = -uv[:, :1] * Xh / w[:, None]
        J[:, 1, 8:12] = -uv[:, 1:] * Xh / w[:, None]
        return J.reshape(-1, 12)[:, :11]

    ref = scipy.optimize.least_squares(
        residuals, P0.ravel()[:11], jac=jacobian, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15
    )
    P_ref = np.append(ref.x, scale).reshape(3, 4)
    fit = refine_projection(P0, X, x)
    assert abs(float(fit.rms) - rms(project_numpy(P_ref, X), x)) < 1e-6
    assert rms(project_numpy(np.asarray(fit.P), X), project_numpy(P_ref, X)) < 1e-5


def test_poor_or_failed_fits_are_not_successes():
    P, X, x, _ = corrupted(7, fraction=0.0, noise=2.0)
    fit = refine_projection(dlt(X, x), X, x)
    assert fit.result == optx.RESULTS.successful
    assert float(fit.rms) > 1.0 and not bool(fit.success)  # converged but poor
    assert bool(refine_projection(dlt(X, x), X, x, max_rms=5.0).success)
    stopped = refine_projection(P * (1 + 1e-2), X, x, max_steps=1, max_rms=100.0)
    assert stopped.result != optx.RESULTS.successful and not bool(stopped.success)


def test_jit_and_no_retrace(caplog):
    P, X, x, _ = corrupted(8, fraction=0.0, noise=0.2)
    P0 = dlt(X, x)
    f64 = refine_projection(P0, X, x)
    jitted = eqx.filter_jit(lambda P0, X, x: refine_projection(P0, X, x).rms)
    assert float(jitted(P0, X, x)) == pytest.approx(float(f64.rms), abs=1e-9)
    caplog.set_level(logging.WARNING, logger="jax")
    with jax.log_compiles():
        for shift in (0.1, 0.2):  # new data of the same shapes: no new compilation
            refine_projection(P0, X, x + shift)
    assert not [r for r in caplog.records if "Compiling" in r.getMessage()]


FLOAT32_SCRIPT = """
import numpy as np, jax.numpy as jnp
from test_calibration_scenes import ball_target, look_at_projection, project_numpy
from xrayjax.calibration import dlt, refine_projection
P = look_at_projection()
X = ball_target(40, seed=1)
x = project_numpy(P, X) + np.random.default_rng(2).normal(0, 0.2, (40, 2))
fit = refine_projection(dlt(X, x), X, x)
assert fit.P.dtype == jnp.float32, fit.P.dtype
print(float(fit.rms), bool(fit.success))
"""


def test_float32_without_x64():
    import os
    import pathlib
    import subprocess
    import sys

    env = dict(os.environ, JAX_ENABLE_X64="0", JAX_PLATFORMS="cpu")
    here = pathlib.Path(__file__).parent
    out = subprocess.run(
        [sys.executable, "-c", FLOAT32_SCRIPT], env=env, cwd=here, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    rms32, success = out.stdout.split()
    P = look_at_projection()
    X = ball_target(40, seed=1)
    x = project_numpy(P, X) + np.random.default_rng(2).normal(0, 0.2, (40, 2))
    fit = refine_projection(dlt(X, x), X, x)
    assert float(rms32) == pytest.approx(float(fit.rms), abs=2e-3)
    assert success == "True"


def test_refine_errors():
    P, X, x, _ = corrupted(9, fraction=0.0)
    with pytest.raises(BAD_SHAPE, match="loss"):
        refine_projection(P, X, x, "l1")
    with pytest.raises(BAD_SHAPE, match=r"P0|parameter 'P0'"):
        refine_projection(P[:2], X, x)
    with pytest.raises(ValueError, match="at least 6"):
        refine_projection(P, X[:5], x[:5])
    with pytest.raises(BAD_SHAPE, match="same number|parameter 'x'"):
        refine_projection(P, X, x[:-1])
    bad = x.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match="x: must be finite"):
        refine_projection(P, X, bad)
    with pytest.raises(ValueError, match="loss_scale"):
        refine_projection(P, X, x, "huber", loss_scale=0.0)
