"""Active-vision timings: the jitted multi-view consistency (d0 over all view pairs, d1 over
all triples) against a NumPy version with per-pair and per-triple loops, and value iteration
in JAX against a NumPy loop, in one run.

    python benchmarks/active.py            # 6 views x 20 detections, 100 states x 12 actions
    python benchmarks/active.py --small    # a quick run

Writes medians (warm; the compile time apart) and the ratios against the baselines to its
section of benchmarks/README.md and to benchmarks/results/active.json (`--no-write`: print only).
"""

import argparse
import itertools
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import _report  # noqa: E402

from xrayjax import (  # noqa: E402
    active,
    sim,
)


def median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def fundamental_numpy(P_i, P_j):
    """F = [e_j]_x P_j P_i^+ (H&Z eq. 9.1)."""
    c = np.linalg.svd(P_i)[2][-1]
    e = P_j @ c
    ex = np.array([[0, -e[2], e[1]], [e[2], 0, -e[0]], [-e[1], e[0], 0]])
    return ex @ P_j @ np.linalg.pinv(P_i)


def trifocal_numpy(P1, P2, P3):
    """T_i^{qr} = (-1)^(i+1) det[~a^i; b^q; c^r] (H&Z eq. 17.12)."""
    T = np.zeros((3, 3, 3))
    for i in range(3):
        rest = np.delete(P1, i, axis=0)
        for q in range(3):
            for r in range(3):
                T[i, q, r] = (-1) ** i * np.linalg.det(np.vstack([rest, P2[q], P3[r]]))
    return T


def consistency_numpy(Ps, xs, valid, eps0, eps1):
    """The rule of `multiview_consistency` in NumPy: F and T of every pair / triple from
    the closed forms, distances vectorised over detections, loops over the views; d1 by the
    point-line-point transfer through the line perpendicular to the epipolar line."""
    v, n = valid.shape
    h = np.concatenate([xs, np.ones((v, n, 1))], axis=-1)
    Fs = {(i, j): fundamental_numpy(Ps[i], Ps[j]) for i, j in itertools.permutations(range(v), 2)}

    def d0(F, a, b):
        lines = a @ F.T  # (n, 3), lines in the second view
        return np.abs(lines @ b.T) / np.hypot(lines[:, :1], lines[:, 1:2])

    epi = np.zeros((v, n), bool)
    ok = {}
    for i, j in itertools.permutations(range(v), 2):
        D = np.maximum(d0(Fs[i, j], h[i], h[j]), d0(Fs[j, i], h[j], h[i]).T)
        ok[i, j] = (D < eps0) & valid[i][:, None] & valid[j][None, :]
        epi[i] |= ok[i, j].any(axis=1)
    tri = np.zeros((v, n), bool)
    for i, j, k in itertools.combinations(range(v), 3):
        T = trifocal_numpy(Ps[i], Ps[j], Ps[k])
        line = h[i] @ Fs[i, j].T  # epipolar lines of x_i in view j, (n, 3)
        a, b = line[:, None, 0], line[:, None, 1]
        xj, yj = xs[j][None, :, 0], xs[j][None, :, 1]
        perp = np.stack([b + 0 * xj, -a + 0 * xj, -b * xj + a * yj], axis=-1)  # (n, n, 3)
        x_hat = np.einsum("ap,abq,pqr->abr", h[i], perp, T)
        x_hat = x_hat[..., :2] / x_hat[..., 2:]
        D = np.linalg.norm(x_hat[:, :, None, :] - xs[k][None, None, :, :], axis=-1)
        good = (D < eps1) & ok[i, j][:, :, None] & ok[j, k][None, :, :] & ok[i, k][:, None, :]
        tri[i] |= good.any(axis=(1, 2))
        tri[j] |= good.any(axis=(0, 2))
        tri[k] |= good.any(axis=(0, 1))
    return tri & valid


def value_iteration_numpy(p, r, discount, tol=1e-10):
    q = np.zeros_like(r)
    while True:
        new = r + discount * p @ q.max(axis=1)
        if np.max(np.abs(new - q)) <= tol:
            return new
        q = new


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="a quick run")
    _report.add_arguments(parser)
    args = parser.parse_args(argv)
    views, dets = (4, 8) if args.small else (6, 20)
    states, actions = (20, 6) if args.small else (100, 12)
    repeat = 5 if args.small else 20
    rng = np.random.default_rng(0)
    rig = sim.Rig()
    Ps = np.stack([np.asarray(rig.projection(np.deg2rad(15.0 * k))) for k in range(views)])
    X = rng.uniform(-60, 60, size=(dets // 2, 3))
    xs = []
    for P in Ps:
        x = np.c_[X, np.ones(len(X))] @ P.T
        true = x[:, :2] / x[:, 2:] + rng.normal(scale=1.0, size=(len(X), 2))
        xs.append(np.r_[true, rng.uniform([0, 0], [672, 552], size=(dets - len(X), 2))])
    xs, valid = np.stack(xs), np.ones((views, dets), bool)

    pairs = views * (views - 1) // 2
    triples = len(list(itertools.combinations(range(views), 3)))
    report = _report.Report(
        "active",
        "Active vision (`benchmarks/active.py`)",
        f"The jitted multi-view consistency (`multiview_consistency`: d0, eq. 5, over all {pairs} "
        f"view pairs and d1, eq. 6, over all {triples} triples of {views} views x {dets} "
        "detections) against NumPy (the baseline: F and T of every pair / triple from the closed "
        "forms, distances vectorised over the detections, loops over the views), and "
        f"`value_iteration` ({states} states x {actions} actions, discount 0.9, tolerance 1e-10) "
        f"against a NumPy loop of the same sweeps. float64; medians of {repeat} warm calls "
        f"(NumPy: {max(3, repeat // 4)}), the compile time apart.",
        args.small,
        argv=None if argv is None else ["benchmarks/active.py", *argv],
    )

    t0 = time.perf_counter()
    jax.block_until_ready(active.multiview_consistency(Ps, xs, valid, 3.0, 5.0).keep)
    compile_s = time.perf_counter() - t0
    t_jax = median_time(lambda: active.multiview_consistency(Ps, xs, valid, 3.0, 5.0).keep, repeat)
    keep = np.asarray(active.multiview_consistency(Ps, xs, valid, 3.0, 5.0).keep)
    t_np = median_time(lambda: consistency_numpy(Ps, xs, valid, 3.0, 5.0), max(3, repeat // 4))
    same = bool(np.array_equal(keep, consistency_numpy(Ps, xs, valid, 3.0, 5.0)))
    rows = [
        [
            f"`multiview_consistency`, {views} views x {dets} detections",
            f"{1e3 * t_jax:.2f} ms (compile {compile_s:.1f} s)",
            f"{1e3 * t_np:.1f} ms",
            f"{t_np / t_jax:.1f}x",
            "same kept detections" if same else "DIFFERENT kept detections",
        ]
    ]
    report.figures["multiview_consistency"] = {
        "views": views,
        "detections": dets,
        "jax_s": t_jax,
        "compile_s": compile_s,
        "numpy_s": t_np,
        "ratio": t_np / t_jax,
        "same_answer": same,
    }

    p = rng.random((states, actions, states)) ** 4
    p /= p.sum(-1, keepdims=True)
    r = rng.normal(size=(states, actions))
    t0 = time.perf_counter()
    jax.block_until_ready(active.value_iteration(p, r, 0.9).q)
    compile_s = time.perf_counter() - t0
    t_jax = median_time(lambda: active.value_iteration(p, r, 0.9).q, repeat)
    t_np = median_time(lambda: value_iteration_numpy(p, r, 0.9), max(3, repeat // 4))
    err = float(
        np.max(
            np.abs(
                np.asarray(active.value_iteration(p, r, 0.9).q) - value_iteration_numpy(p, r, 0.9)
            )
        )
    )
    rows.append(
        [
            f"`value_iteration`, {states} states x {actions} actions",
            f"{1e3 * t_jax:.2f} ms (compile {compile_s:.1f} s)",
            f"{1e3 * t_np:.1f} ms",
            f"{t_np / t_jax:.1f}x",
            f"max difference of Q {err:.1e}",
        ]
    )
    report.figures["value_iteration"] = {
        "states": states,
        "actions": actions,
        "jax_s": t_jax,
        "compile_s": compile_s,
        "numpy_s": t_np,
        "ratio": t_np / t_jax,
        "max_abs_diff_q": err,
    }
    report.table(None, ["task", "xrayjax (jit)", "NumPy (baseline)", "ratio", "agreement"], rows)
    report.write(not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
