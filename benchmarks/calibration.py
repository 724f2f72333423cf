"""Joint rig calibration timings: optimistix Levenberg-Marquardt (xrayjax.calibrate_rig)
against scipy.optimize.least_squares (method "lm", the same residuals, Jacobian by finite
differences and by jax.jacfwd) and against cv2.calibrateCamera on the pinhole special case
(independent pose per view), in one run.

    python benchmarks/calibration.py            # 18 views x 50 markers
    python benchmarks/calibration.py --small    # 6 views x 20 markers, fewer repeats

Prints cold (first call, compilation included) and warm (median) times and the final RMS
reprojection error of each method side by side.
"""

import argparse
import os
import time

# One BLAS thread: on a 2-core machine, idle-spinning OpenBLAS threads (after NumPy/scipy
# linear algebra) slow down XLA's CPU thread pool by up to 10x and make timings meaningless.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import cv2  # noqa: E402
import equinox as eqx  # noqa: E402
import numpy as np  # noqa: E402
import optimistix as optx  # noqa: E402
import scipy.optimize  # noqa: E402

from xrayjax.calibration import calibrate_rig  # noqa: E402
from xrayjax.calibration._refine import NORMAL_CHOLESKY  # noqa: E402
from xrayjax.calibration._rig import _preconditioned, _rig_problem, _rig_residuals  # noqa: E402
from xrayjax.sim import Rig  # noqa: E402


def problem(n_views, n_markers, noise=0.1, seed=0):
    rig = Rig(offset_mm=(1.5, -0.8))
    rng = np.random.default_rng(seed)
    X = rng.uniform(-40.0, 40.0, (n_markers, 3))
    gammas = np.deg2rad(np.arange(n_views) * 180.0 / n_views)
    offsets = np.r_[0.0, rng.normal(0.0, np.deg2rad(0.2), n_views - 1)]
    xs = []
    for g, o in zip(gammas, offsets, strict=True):
        P = np.asarray(rig.projection(g + o))
        h = np.c_[X, np.ones(n_markers)] @ P.T
        xs.append(h[:, :2] / h[:, 2:] + rng.normal(0.0, noise, (n_markers, 2)))
    return rig, X, gammas, xs


def run_all(methods, repeat):
    """Cold time of each method, then `repeat` warm rounds interleaved across the methods
    (so that load from other work on the machine hits them alike); medians."""
    outputs, cold, warm = {}, {}, {name: [] for name in methods}
    for name, fn in methods.items():
        t0 = time.perf_counter()
        outputs[name] = fn()
        cold[name] = time.perf_counter() - t0
    for _ in range(repeat):
        for name, fn in methods.items():
            t0 = time.perf_counter()
            fn()
            warm[name].append(time.perf_counter() - t0)
    return outputs, cold, {name: float(np.median(t)) for name, t in warm.items()}


def rms(residuals):
    r = np.asarray(residuals).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(r**2, axis=1))))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="a quick run")
    small = parser.parse_args().small or os.environ.get("XRAYJAX_SMALL") == "1"
    n_views, n_markers, repeat = (6, 20, 3) if small else (18, 50, 7)
    twin, X, gammas, xs = problem(n_views, n_markers)
    print(f"{n_views} views x {n_markers} markers, noise 0.1 px; medians of {repeat} warm runs")

    # the public function from its own DLT start; the others solve the same preconditioned
    # problem from the same (DLT) start
    p0, args, _ = _rig_problem(xs, gammas, X, None, None, True, True, True)
    args = _preconditioned(p0, args)
    solver = optx.LevenbergMarquardt(rtol=1e-8, atol=1e-8, linear_solver=NORMAL_CHOLESKY)

    @eqx.filter_jit
    def lm_only(p0, args):
        sol = optx.least_squares(_rig_residuals, solver, p0, args, throw=False)
        return sol.value, sol.stats["num_steps"]

    residual = jax.jit(lambda p: _rig_residuals(p, args).ravel())
    jacobian = jax.jit(lambda p: jax.jacfwd(_rig_residuals)(p, args).reshape(-1, p.shape[0]))

    def scipy_fd():
        return scipy.optimize.least_squares(
            lambda p: np.asarray(residual(p)), np.asarray(p0), method="lm", xtol=1e-10, ftol=1e-10
        )

    def scipy_jac():
        return scipy.optimize.least_squares(
            lambda p: np.asarray(residual(p)),
            np.asarray(p0),
            jac=lambda p: np.asarray(jacobian(p)),
            method="lm",
            xtol=1e-10,
            ftol=1e-10,
        )

    # cv2.calibrateCamera: pinhole K (fx = fy, principal point) and a free pose per view;
    # a non-planar target needs an intrinsic guess (the twin's nominal K, perturbed).
    K0 = np.asarray(twin.intrinsics()).copy()
    K0[0, 2] += 5.0
    K0[1, 2] -= 5.0
    K0[0, 0] *= 1.01
    K0[1, 1] *= 1.01
    h, w = twin.image_shape
    flags = (
        cv2.CALIB_USE_INTRINSIC_GUESS
        | cv2.CALIB_FIX_ASPECT_RATIO
        | cv2.CALIB_ZERO_TANGENT_DIST
        | cv2.CALIB_FIX_K1
        | cv2.CALIB_FIX_K2
        | cv2.CALIB_FIX_K3
    )
    obj = [X.astype(np.float32)] * n_views
    img = [x.astype(np.float32) for x in xs]
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)

    def opencv():
        return cv2.calibrateCamera(
            obj, img, (w, h), K0.copy(), np.zeros(5), flags=flags, criteria=criteria
        )

    names = (
        "xrayjax calibrate_rig (optimistix LM, DLT start)",
        "optimistix LM alone (same residuals and start)",
        "scipy lm, finite-difference Jacobian",
        "scipy lm, jax.jacfwd Jacobian",
        "cv2.calibrateCamera (pinhole, pose per view)",
    )
    methods = dict(
        zip(
            names,
            (
                lambda: jax.block_until_ready(calibrate_rig(xs, gammas, X)),
                lambda: jax.block_until_ready(lm_only(p0, args)),
                scipy_fd,
                scipy_jac,
                opencv,
            ),
            strict=True,
        )
    )
    out, cold, warm = run_all(methods, repeat)
    fit = out[names[0]]
    p, steps = out[names[1]]
    _, K, dist, rvecs, tvecs = out[names[4]]
    errors = [
        cv2.projectPoints(X, r, t, K, dist)[0].reshape(-1, 2) - x
        for r, t, x in zip(rvecs, tvecs, xs, strict=True)
    ]
    final = {
        names[0]: (float(fit.rms), int(fit.steps)),
        names[1]: (rms(_rig_residuals(p, args)), int(steps)),
        names[2]: (rms(out[names[2]].fun), int(out[names[2]].nfev)),
        names[3]: (rms(out[names[3]].fun), int(out[names[3]].nfev)),
        names[4]: (rms(np.concatenate(errors)), 0),
    }
    base = warm[names[2]]
    print()
    print("| method | cold (s) | warm (ms) | speed vs scipy FD | final RMS (px) | steps / nfev |")
    print("|---|---|---|---|---|---|")
    for name in names:
        r, steps = final[name]
        print(
            f"| {name} | {cold[name]:.2f} | {1e3 * warm[name]:.1f} | {base / warm[name]:.2f}x "
            f"| {r:.6f} | {steps} |"
        )
    print()
    print(
        f"RMS difference calibrate_rig - scipy (jacfwd): {final[names[0]][0] - final[names[3]][0]:.2e}"
        " px. RMS is per point, sqrt(mean |residual|^2). cv2's pinhole model has more freedom "
        "(6 pose parameters per view instead of one angle offset), so a lower RMS."
    )


if __name__ == "__main__":
    main()
