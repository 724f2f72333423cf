"""Joint rig calibration timings: optimistix Levenberg-Marquardt (xrayjax.calibrate_rig)
against scipy.optimize.least_squares (method "lm", the same residuals, Jacobian by finite
differences and by jax.jacfwd) and against cv2.calibrateCamera on the pinhole special case
(independent pose per view), in one run.

    python benchmarks/calibration.py              # 18 views x 50 markers
    python benchmarks/calibration.py --small      # 6 views x 20 markers, fewer repeats
    python benchmarks/calibration.py --ablation   # also: the solver settings one at a time

Writes cold (first call, compilation included) and warm (median) times and the final RMS
reprojection error of each method side by side to its sections of benchmarks/README.md and to
benchmarks/results/calibration*.json (`--no-write`: print only).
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

import _report  # noqa: E402
import cv2  # noqa: E402
import equinox as eqx  # noqa: E402
import lineax as lx  # noqa: E402
import numpy as np  # noqa: E402
import optimistix as optx  # noqa: E402
import scipy.optimize  # noqa: E402

from xrayjax.calibration import (  # noqa: E402
    calibrate_rig,
    pointwise_rig_residuals,
    rig_jacobian,
    rig_problem,
    rig_residuals,
    rig_solver,
)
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


def optimistix_solve(solver, fn=rig_residuals, jac="fwd"):
    @eqx.filter_jit
    def solve(q0, problem):
        sol = optx.least_squares(
            fn, solver, q0, problem, options=dict(jac=jac), max_steps=256, throw=False
        )
        return sol.value, sol.stats["num_steps"], sol.result

    return solve


PACKAGES = ("scipy", "optimistix", "lineax", "equinox")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="a quick run")
    parser.add_argument("--ablation", action="store_true", help="solver settings one at a time")
    _report.add_arguments(parser)
    cli = parser.parse_args(argv)
    small = cli.small or os.environ.get("XRAYJAX_SMALL") == "1"
    argv = None if argv is None else ["benchmarks/calibration.py", *argv]
    n_views, n_markers, repeat = (6, 20, 5) if small else (18, 50, 15)
    report = _report.Report(
        "calibration",
        "Calibration (`benchmarks/calibration.py`)",
        f"Joint fit of one stage rig (intrinsics, stage-to-source pose, stage axis and its "
        f"position, one angle offset per view: {12 + n_views} parameters) to {n_views} views x "
        f"{n_markers} markers of the twin's rig (0.1 px noise, per-view angle errors of 0.2 "
        "degrees), all from the same per-view DLT start. `calibrate_rig` is the whole public "
        "call (input checks, batched DLT start, whitened-Jacobian preconditioning, "
        "Levenberg-Marquardt, covariance and summaries); the other rows solve the same whitened "
        "residuals (`rig_problem`) from the same start: the optimistix solver of "
        "`calibrate_rig` alone (`rig_solver`), the stock `optx.LevenbergMarquardt` "
        "(`rtol = atol = 1e-8`, `jacfwd` through every point), and "
        '`scipy.optimize.least_squares(method="lm")` at its default tolerances with finite '
        "differences, with a jitted `jax.jacfwd` Jacobian (the baseline of the ratios) and with "
        "the structured Jacobian of `calibrate_rig` (`rig_jacobian`). `cv2.calibrateCamera` "
        f"fits the pinhole special case with a free pose per view (6 x {n_views} + 3 "
        "parameters, from a 1% / 5 px perturbed K), so its RMS is lower by construction. Warm "
        f"times are medians of {repeat} runs interleaved across the methods; cold includes "
        "compilation (after the script's set-up has compiled the shared pieces). One BLAS "
        "thread (`OPENBLAS_NUM_THREADS=1`).",
        small,
        extra_packages=PACKAGES,
        argv=argv,
    )
    twin, X, gammas, xs = problem(n_views, n_markers)

    # the public function from its own DLT start; the others solve the same whitened
    # problem (rig_problem: calibrate_rig's) from the same (DLT) start
    prob, q0 = rig_problem(xs, gammas, X)
    lm = optimistix_solve(rig_solver(1e-4, 1e-4))
    stock = optimistix_solve(
        optx.LevenbergMarquardt(rtol=1e-8, atol=1e-8, linear_solver=lx.Normal(lx.Cholesky())),
        pointwise_rig_residuals,
    )

    residual = jax.jit(lambda q: pointwise_rig_residuals(q, prob).ravel())
    jacfwd = jax.jit(lambda q: jax.jacfwd(pointwise_rig_residuals)(q, prob).reshape(-1, q.shape[0]))
    structured = jax.jit(lambda q: rig_jacobian(q, prob))

    def scipy_lm(jac):
        # scipy's default tolerances (ftol = xtol = gtol = 1e-8)
        return lambda: scipy.optimize.least_squares(
            lambda q: np.asarray(residual(q)),
            np.asarray(q0),
            jac="2-point" if jac is None else (lambda q: np.asarray(jac(q))),
            method="lm",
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

    rows = {
        "xrayjax `calibrate_rig` (whole call)": lambda: jax.block_until_ready(
            calibrate_rig(xs, gammas, X)
        ),
        "optimistix LM of `calibrate_rig` alone": lambda: jax.block_until_ready(lm(q0, prob)),
        "`optx.LevenbergMarquardt`, stock": lambda: jax.block_until_ready(stock(q0, prob)),
        "scipy lm, finite-difference Jacobian": scipy_lm(None),
        "scipy lm, `jax.jacfwd` Jacobian (baseline)": scipy_lm(jacfwd),
        "scipy lm, structured Jacobian of `calibrate_rig`": scipy_lm(structured),
        "`cv2.calibrateCamera` (pinhole, pose per view)": opencv,
    }
    names = list(rows)
    out, cold, warm = run_all(rows, repeat)
    final = {names[0]: (float(out[names[0]].rms), int(out[names[0]].steps))}
    for name in names[1:3]:
        q, steps, _ = out[name]
        final[name] = (rms(pointwise_rig_residuals(q, prob)), int(steps))
    for name in names[3:6]:
        final[name] = (rms(out[name].fun), int(out[name].nfev))
    _, K, dist, rvecs, tvecs = out[names[6]]
    errors = [
        cv2.projectPoints(X, r, t, K, dist)[0].reshape(-1, 2) - x
        for r, t, x in zip(rvecs, tvecs, xs, strict=True)
    ]
    final[names[6]] = (rms(np.concatenate(errors)), None)
    base = warm[names[4]]
    table = []
    for name in names:
        r, steps = final[name]
        table.append(
            [
                name,
                f"{cold[name]:.2f}",
                f"{1e3 * warm[name]:.1f}",
                f"{base / warm[name]:.2f}x",
                f"{r:.9f}",
                "" if steps is None else str(steps),
            ]
        )
        report.figures[name.replace("`", "")] = {
            "cold_s": cold[name],
            "warm_s": warm[name],
            "speed_vs_scipy_jacfwd": base / warm[name],
            "rms_px": r,
            "steps_or_nfev": steps,
        }
    report.table(
        None,
        [
            "method",
            "cold (s)",
            "warm (ms)",
            "speed vs scipy jacfwd",
            "final RMS (px)",
            "steps / nfev",
        ],
        table,
    )
    difference = final[names[0]][0] - final[names[4]][0]
    report.figures["rms_calibrate_rig_minus_scipy_jacfwd_px"] = difference
    whole, solver = base / warm[names[0]], base / warm[names[1]]
    report.note(
        f"Final RMS (per point, sqrt(mean |residual|^2)): `calibrate_rig` - scipy (jacfwd) = "
        f"{difference:.1e} px. Target (warm time at most scipy's with the exact Jacobian, the "
        f"same RMS): the solver alone {solver:.2f}x, the whole call {whole:.2f}x "
        f"({'met' if solver >= 1 else 'not met'} by the solver, "
        f"{'met' if whole >= 1 else 'not met'} by the whole call)."
    )
    report.write(not cli.no_write)
    if cli.ablation:
        ablation(prob, q0, repeat, final[names[4]][0], small, argv, not cli.no_write)
    return 0


def ablation(prob, q0, repeat, reference, small, argv, write):
    """The optimistix solve with one setting changed at a time (same whitened problem)."""
    report = _report.Report(
        "calibration-ablation",
        "Calibration: the solver's settings (`benchmarks/calibration.py --ablation`)",
        "The optimistix solve of `calibrate_rig`'s whitened problem (as in the calibration "
        "section, same views, start and repeats) with one setting changed at a time: first "
        "damping, tolerances, the Jacobian (structured, `jacfwd` through every point, "
        "`jacrev`), the linear solve, the trust-region variant. `RMS - scipy jacfwd` is "
        "against scipy's fit with the exact Jacobian in the same run; step counts are exact.",
        small,
        extra_packages=PACKAGES,
        argv=argv,
    )
    variants = {
        "chosen: damping 1e-3, tol 1e-4, structured Jacobian, Cholesky": (
            rig_solver(1e-4, 1e-4),
            rig_residuals,
            "fwd",
        ),
        "stock LevenbergMarquardt (damping 1), tol 1e-8": (
            rig_solver(1e-8, 1e-8, 1.0),
            rig_residuals,
            "fwd",
        ),
        "damping 1 (stock), tol 1e-4": (rig_solver(1e-4, 1e-4, 1.0), rig_residuals, "fwd"),
        "damping 1e-3, tol 1e-8": (rig_solver(1e-8, 1e-8), rig_residuals, "fwd"),
        "damping 1e-3, tol 1e-6": (rig_solver(1e-6, 1e-6), rig_residuals, "fwd"),
        "damping 1e-6, tol 1e-4": (rig_solver(1e-4, 1e-4, 1e-6), rig_residuals, "fwd"),
        "jacfwd through every point instead of the structured Jacobian": (
            rig_solver(1e-4, 1e-4),
            pointwise_rig_residuals,
            "fwd",
        ),
        "Jacobian by jacrev (options jac='bwd')": (rig_solver(1e-4, 1e-4), rig_residuals, "bwd"),
        "QR of the damped Jacobian instead of Cholesky": (
            eqx.tree_at(lambda s: s.descent.linear_solver, rig_solver(1e-4, 1e-4), lx.QR()),
            rig_residuals,
            "fwd",
        ),
        "IndirectLevenbergMarquardt (trust radius, lambda_0 = 1), tol 1e-4": (
            optx.IndirectLevenbergMarquardt(rtol=1e-4, atol=1e-4),
            rig_residuals,
            "fwd",
        ),
    }
    rows = {}
    for name, (solver, fn, jac) in variants.items():
        solve = optimistix_solve(solver, fn, jac)
        rows[name] = lambda solve=solve: jax.block_until_ready(solve(q0, prob))
    out, cold, warm = run_all(rows, repeat)
    table = []
    for name in rows:
        q, steps, result = out[name]
        r = rms(pointwise_rig_residuals(q, prob)) - reference
        converged = bool(result == optx.RESULTS.successful)
        ok = "" if converged else " (not converged)"
        table.append(
            [name, f"{cold[name]:.2f}", f"{1e3 * warm[name]:.1f}", f"{int(steps)}{ok}", f"{r:.1e}"]
        )
        report.figures[name] = {
            "cold_s": cold[name],
            "warm_s": warm[name],
            "steps": int(steps),
            "converged": converged,
            "rms_minus_scipy_jacfwd_px": r,
        }
    report.table(
        None,
        ["optimistix variant", "cold (s)", "warm (ms)", "steps", "RMS - scipy jacfwd (px)"],
        table,
    )
    report.write(write)


if __name__ == "__main__":
    raise SystemExit(main())
