"""calibrate_rig recovers the digital twin's rig, off-axis targets and tilted stage axes."""

import logging
import math

import cv2
import jax
import numpy as np
import pytest
from jaxtyping import TypeCheckError
from test_calibration_scenes import project_numpy

from xrayjax.calibration import MarkerDetection, StageRig, calibrate_rig
from xrayjax.sim import Rig

BAD_SHAPE = (ValueError, TypeCheckError)
GAMMAS = np.deg2rad(np.arange(0.0, 180.0, 10.0))  # 18 views


def rodrigues(w):
    theta = np.linalg.norm(w)
    if theta == 0:
        return np.eye(3)
    k = w / theta
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(theta) * Kx + (1 - math.cos(theta)) * Kx @ Kx


def rotation_angle(R1, R2):
    return math.degrees(math.acos(np.clip((np.trace(R1.T @ R2) - 1) / 2, -1, 1)))


def target(n=50, seed=0):
    return np.random.default_rng(seed).uniform(-40.0, 40.0, (n, 3))


def test_stage_rig_equals_the_twins_projection():
    rig = Rig(offset_mm=(1.5, -0.8))
    K = np.asarray(rig.intrinsics())
    R0, t0 = (np.asarray(a) for a in rig.pose(0.0))
    # rotation vector of R0 = V (a quarter turn about x)
    model = StageRig(
        f=K[0, 0], u0=K[0, 2], v0=K[1, 2], rotation=[math.pi / 2, 0, 0], translation=t0
    )
    np.testing.assert_allclose(rodrigues(np.array([math.pi / 2, 0, 0])), R0, atol=1e-12)
    X = target(10)
    for gamma in (0.0, 0.7, -2.0):
        np.testing.assert_allclose(
            project_numpy(np.asarray(model.projection(gamma)), X),
            project_numpy(np.asarray(rig.projection(gamma)), X),
            atol=1e-8,
        )


def test_calibrate_rig_recovers_the_twin(caplog):
    rig = Rig(offset_mm=(1.5, -0.8))
    X = target()
    rng = np.random.default_rng(1)
    offsets = np.r_[0.0, rng.normal(0.0, np.deg2rad(0.2), len(GAMMAS) - 1)]
    noise = 0.1
    xs = [
        project_numpy(np.asarray(rig.projection(g + o)), X) + rng.normal(0, noise, (len(X), 2))
        for g, o in zip(GAMMAS, offsets, strict=True)
    ]
    fit = calibrate_rig(xs, GAMMAS, X)
    assert bool(fit.success)
    assert float(fit.rms) == pytest.approx(noise * math.sqrt(2), rel=0.1)
    K = np.asarray(rig.intrinsics())
    R0, t0 = (np.asarray(a) for a in rig.pose(0.0))
    truth = {"f": K[0, 0], "u0": K[0, 2], "v0": K[1, 2]}
    # intrinsics: within 4 sigma and (absolute) 0.5% / 5 px
    for name, value in truth.items():
        est, std = float(getattr(fit.rig, name)), float(getattr(fit.rig_std, name))
        assert abs(est - value) < 4 * std, name
    assert abs(float(fit.rig.f) / K[0, 0] - 1) < 5e-3
    assert abs(float(fit.rig.u0) - K[0, 2]) < 5 and abs(float(fit.rig.v0) - K[1, 2]) < 5
    # stage-to-source pose, axis (the twin's: the object's z through its origin), offsets
    # (the pose's angles trade against the principal point: 0.1 degree per 3 px here)
    rotation_std = math.degrees(np.linalg.norm(np.asarray(fit.rig_std.rotation)))
    assert rotation_angle(rodrigues(np.asarray(fit.rig.rotation)), R0) < 4 * rotation_std
    assert rotation_angle(rodrigues(np.asarray(fit.rig.rotation)), R0) < 0.5
    t_err = np.abs(np.asarray(fit.rig.translation) - t0)
    assert (t_err < 4 * np.asarray(fit.rig_std.translation)).all() and t_err.max() < 5.0
    axis = np.asarray(fit.rig.axis())
    assert math.degrees(math.acos(min(axis[2], 1.0))) < 0.05
    assert (np.abs(np.asarray(fit.rig.axis_offset)) < 4 * np.asarray(fit.rig_std.axis_offset)).all()
    d_off = np.abs(np.asarray(fit.angle_offsets) - offsets)
    assert (d_off[1:] < 4 * np.asarray(fit.angle_offsets_std)[1:]).all()
    assert np.rad2deg(d_off).max() < 0.1
    # every P_i reprojects held-out points like the twin's, within 0.1 px RMS
    held = np.random.default_rng(2).uniform(-40, 40, (100, 3))
    for i, (g, o) in enumerate(zip(GAMMAS, offsets, strict=True)):
        a = project_numpy(np.asarray(fit.projections[i]), held)
        b = project_numpy(np.asarray(rig.projection(g + o)), held)
        assert np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))) < 0.1
    assert fit.view_rms.shape == (18,) and (np.asarray(fit.view_rms) < 0.3).all()
    assert fit.covariance.shape == (30, 30)
    # new data of the same shapes and new tolerances reuse the compiled fit
    caplog.set_level(logging.WARNING, logger="jax")
    with jax.log_compiles():
        again = calibrate_rig([x + 0.05 for x in xs], GAMMAS, X, rtol=1e-6, atol=1e-6, max_rms=2.0)
    assert not [r for r in caplog.records if "Compiling" in r.getMessage()]
    assert float(again.rms) == pytest.approx(float(fit.rms), abs=1e-3)


def test_off_axis_target_tilted_axis_partial_visibility():
    # truth written with NumPy: X -> Ra(gamma) (X - c) + c -> R0 X + t0 -> K
    f, u0, v0 = 1400.0, 330.0, 250.0
    K = np.array([[f, 0, u0], [0, f, v0], [0, 0, 1.0]])
    R0 = rodrigues(np.array([1.5, 0.05, -0.03]))
    t0 = np.array([4.0, -6.0, 900.0])
    a = np.array([0.02, -0.03, 1.0])
    a /= np.linalg.norm(a)
    c = np.array([7.0, -5.0, 0.0])
    c -= a * (a @ c)  # a point of the axis, normal to it
    X = target(50, seed=3)
    rng = np.random.default_rng(4)
    xs, ids = [], []
    for g in GAMMAS:
        Xr = (X - c) @ rodrigues(g * a).T + c
        P = K @ np.c_[R0, t0]
        visible = np.sort(rng.choice(len(X), 42, replace=False))
        xs.append(project_numpy(P, Xr[visible]) + rng.normal(0, 0.1, (42, 2)))
        ids.append(visible)
    rig0 = StageRig(
        f=1350.0, u0=320.0, v0=240.0, rotation=[1.55, 0.0, 0.0], translation=[0, 0, 880.0]
    )
    fit = calibrate_rig(xs, GAMMAS, X, rig0=rig0, marker_ids=ids, fit_angle_offsets=False)
    assert bool(fit.success)
    est_axis = np.asarray(fit.rig.axis())
    assert math.degrees(math.acos(min(est_axis @ a, 1.0))) < 0.05
    frame_c = np.asarray(fit.rig.pose(0.0)[1])  # t(0) = t0 for any axis position
    np.testing.assert_allclose(frame_c, t0, atol=5.0)
    assert abs(float(fit.rig.f) - f) < 4 * float(fit.rig_std.f)
    # the axis point: c_est on the fitted axis, compared as the closest point to c
    e = np.asarray(jax.jit(lambda r: r.axis())(fit.rig))
    assert e.shape == (3,)
    frame = np.asarray(fit.rig.pose(math.pi)[1]) - np.asarray(fit.rig.pose(0.0)[1])
    # t(pi) - t(0) = R0 (c - Ra(pi) c) - 0 = 2 R0 c for c normal to the axis
    np.testing.assert_allclose(frame, 2 * R0 @ c, atol=0.5)
    assert (np.asarray(fit.angle_offsets) == 0).all()


def test_calibrate_rig_errors():
    X = target(10)
    xs = [np.zeros((10, 2))] * 3
    with pytest.raises(ValueError, match="one marker set per angle"):
        calibrate_rig(xs, GAMMAS[:2], X)
    with pytest.raises(ValueError, match="at least 2 views"):
        calibrate_rig(xs[:1], GAMMAS[:1], X)
    with pytest.raises(ValueError, match="all 10 markers"):
        calibrate_rig([np.zeros((9, 2))] * 2, GAMMAS[:2], X)
    with pytest.raises(ValueError, match=r"marker_ids\[1\]: indices"):
        calibrate_rig(xs[:2], GAMMAS[:2], X, marker_ids=[np.arange(10), np.arange(1, 11)])
    bad = np.zeros((10, 2))
    bad[4] = np.nan
    with pytest.raises(ValueError, match=r"marker_sets\[1\]: must be finite"):
        calibrate_rig([np.zeros((10, 2)), bad], GAMMAS[:2], X)
    with pytest.raises(ValueError, match="without rig0 every view needs >= 6"):
        calibrate_rig(
            [np.zeros((5, 2))] * 2, GAMMAS[:2], X, marker_ids=[np.arange(5), np.arange(5)]
        )
    with pytest.raises(BAD_SHAPE, match=r"target|parameter 'target'"):
        calibrate_rig(xs[:2], GAMMAS[:2], X[:, :2])
    images = [np.zeros((40, 60), np.uint8)] * 2
    with pytest.raises(ValueError, match="rig0: matching the markers of images needs"):
        calibrate_rig(images, GAMMAS[:2], X)
    rig0 = StageRig(f=1000.0, u0=30.0, v0=20.0, rotation=[1.5, 0, 0], translation=[0, 0, 500.0])
    with pytest.raises(ValueError, match=r"images\[0\]: only 0 markers matched"):
        calibrate_rig(images, GAMMAS[:2], X, rig0)
    with pytest.raises(BAD_SHAPE, match="intrinsics"):
        calibrate_rig(xs[:2], GAMMAS[:2], X, intrinsics="tilted")
    # marker areas from the marker radius and the nominal rig: r f / z = 2 mm x 2 = 4 px
    low, high = MarkerDetection(marker_radius=2.0).areas(rig0)
    assert low == pytest.approx(math.pi * 1.2**2) and high == pytest.approx(math.pi * 6.0**2)
    assert MarkerDetection(min_area=9.0).areas(rig0) == (9.0, 2000.0)


def tilted_detector_views(X, gammas, offsets, rng, noise=0.1):
    # A point source at the origin, the stage axis (object z) 700 mm away, a detector plane
    # 1000 mm away tilted by 6 degrees, with 0.2 x 0.206 mm pixels whose axes are 0.3
    # degrees off orthogonal: pixels from ray-plane intersections (NumPy only).
    R0 = rodrigues(np.array([math.pi / 2, 0.0, 0.0]))
    t0 = np.array([2.0, -1.5, 700.0])
    tilt = rodrigues(np.deg2rad(6.0) * np.array([0.6, 0.8, 0.0]))
    e_u = tilt @ np.array([1.0, 0.0, 0.0])
    skewed = np.array([-math.sin(np.deg2rad(0.3)), math.cos(np.deg2rad(0.3)), 0.0])
    e_v = tilt @ skewed
    d0 = np.array([3.0, -2.0, 1000.0])  # detector point of pixel (u_c, v_c)
    pitch, centre = np.array([0.2, 0.206]), np.array([330.0, 250.0])
    xs, Ps = [], []
    for g, o in zip(gammas, offsets, strict=True):
        Xs = rodrigues(np.array([0.0, 0.0, g + o])).dot(X.T).T @ R0.T + t0
        # lambda Xs = d0 + a e_u + b e_v
        ab = np.stack([np.linalg.solve(np.c_[e_u, e_v, -p], -d0)[:2] for p in Xs])
        xs.append(ab / pitch + centre + rng.normal(0.0, noise, ab.shape))
        # the same map as a matrix: [a, b, 1] ~ inv([e_u e_v d0]) Xs
        A = np.diag([1 / pitch[0], 1 / pitch[1], 1.0]) @ np.linalg.inv(np.c_[e_u, e_v, d0])
        A[:2] += centre[:, None] * A[2]
        Rz = rodrigues(np.array([0.0, 0.0, g + o]))
        Ps.append(A @ np.c_[R0 @ Rz, t0])
    return xs, np.stack(Ps)


def test_general_intrinsics_recover_a_tilted_non_square_detector():
    X = target()
    rng = np.random.default_rng(5)
    offsets = np.r_[0.0, rng.normal(0.0, np.deg2rad(0.2), len(GAMMAS) - 1)]
    xs, Ps = tilted_detector_views(X, GAMMAS, offsets, rng)
    # the exact pixels follow the matrices (the model is exact for a tilted flat detector)
    noise_free, _ = tilted_detector_views(
        X[:5], GAMMAS[:1], offsets[:1], np.random.default_rng(0), 0
    )
    np.testing.assert_allclose(noise_free[0], project_numpy(Ps[0], X[:5]), atol=1e-9)
    K = cv2.decomposeProjectionMatrix(Ps[0])[0]
    K = K / K[2, 2]
    assert abs(K[1, 1] / K[0, 0] - 1.0) > 0.02 and abs(K[0, 1]) > 5.0  # far from square
    fit = calibrate_rig(xs, GAMMAS, X, intrinsics="general")
    assert bool(fit.success)
    assert float(fit.rms) == pytest.approx(0.1 * math.sqrt(2), rel=0.1)
    truth = {
        "f": K[0, 0],
        "aspect": K[1, 1] / K[0, 0],
        "skew": K[0, 1],
        "u0": K[0, 2],
        "v0": K[1, 2],
    }
    # within 4 sigma and absolute bounds: 0.5% of f, 1e-3 in aspect, 1 px of skew and 0.2%
    # of f for the principal point (it trades against the pose angles; the 6 degree tilt
    # moves it by about 500 px from the detector centre)
    pp = 0.002 * K[0, 0]
    tolerance = {"f": 0.005 * K[0, 0], "aspect": 1e-3, "skew": 1.0, "u0": pp, "v0": pp}
    for name, value in truth.items():
        est, std = float(getattr(fit.rig, name)), float(getattr(fit.rig_std, name))
        assert abs(est - value) < 4 * std and abs(est - value) < tolerance[name], (name, est, value)
    held = np.random.default_rng(6).uniform(-40, 40, (100, 3))
    for i in range(len(GAMMAS)):
        a = project_numpy(np.asarray(fit.projections[i]), held)
        b = project_numpy(Ps[i], held)
        assert np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))) < 0.1
    assert fit.covariance.shape == (32, 32)
    # the square-pixel model cannot follow this detector
    square = calibrate_rig(xs, GAMMAS, X)
    assert float(square.rms) > 5 * float(fit.rms)


RIG_FLOAT32_SCRIPT = """
import numpy as np, jax.numpy as jnp
from test_calibration_rig import GAMMAS, target
from test_calibration_scenes import project_numpy
from xrayjax.calibration import calibrate_rig
from xrayjax.sim import Rig
rig = Rig(offset_mm=(1.5, -0.8))
X = target()
rng = np.random.default_rng(1)
xs = [project_numpy(np.asarray(rig.projection(g), np.float64), X) + rng.normal(0, 0.1, (len(X), 2))
      for g in GAMMAS]
fit = calibrate_rig([x.astype(np.float32) for x in xs], GAMMAS.astype(np.float32),
                    X.astype(np.float32))
assert fit.projections.dtype == jnp.float32, fit.projections.dtype
print(float(fit.rms), bool(fit.success), float(fit.rig.f), float(fit.rig.u0), float(fit.rig.v0))
"""


def test_calibrate_rig_in_float32_without_x64():
    """The whole rig fit in float32 (x64 off) agrees with the float64 fit of the same data."""
    import os
    import pathlib
    import subprocess
    import sys

    env = dict(os.environ, JAX_ENABLE_X64="0", JAX_PLATFORMS="cpu")
    here = pathlib.Path(__file__).parent
    out = subprocess.run(
        [sys.executable, "-c", RIG_FLOAT32_SCRIPT],
        env=env,
        cwd=here,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    rms32, success, f32, u32, v32 = out.stdout.split()
    rig = Rig(offset_mm=(1.5, -0.8))
    X = target()
    rng = np.random.default_rng(1)
    xs = [
        project_numpy(np.asarray(rig.projection(g)), X) + rng.normal(0, 0.1, (len(X), 2))
        for g in GAMMAS
    ]
    fit = calibrate_rig(xs, GAMMAS, X)
    assert success == "True"
    assert float(rms32) == pytest.approx(float(fit.rms), abs=1e-3)
    # float32 parameters within a fraction of their one-sigma uncertainty of the float64 fit
    for name, value in (("f", f32), ("u0", u32), ("v0", v32)):
        std = float(getattr(fit.rig_std, name))
        assert abs(float(value) - float(getattr(fit.rig, name))) < 0.25 * std, name
