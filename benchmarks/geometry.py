"""Multi-view geometry timings: jitted xrayjax against NumPy-vectorised code and a per-pair
Python loop like the reference MATLAB/Python toolboxes', in one run.

    python benchmarks/geometry.py            # 2000 x 2000 pairs, 200^3 triples
    python benchmarks/geometry.py --small    # a quick run

Writes the medians of repeated runs and the ratios against both baselines to its section of
benchmarks/README.md and to benchmarks/results/geometry.json (`--no-write`: print only).
"""

import argparse
import time

import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

import _report  # noqa: E402

from xrayjax import geometry as g  # noqa: E402


def cameras():
    def stage(gamma):
        K = np.array([[4000.0, 0, 1344], [0, 4000, 1104], [0, 0, 1]])
        R = np.asarray(g.rotation_x(-np.pi / 2) @ g.rotation_z(gamma))
        return np.asarray(g.projection_matrix(K, R, np.array([5.0, -3.0, 700.0])))

    return stage(0.0), stage(0.1), stage(-0.2)


def median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def epipolar_numpy(F, a, b):
    lines = np.c_[a, np.ones(len(a))] @ F.T
    num = np.abs(lines @ np.c_[b, np.ones(len(b))].T)
    return num / np.hypot(lines[:, :1], lines[:, 1:2])


def epipolar_loop(F, a, b):
    out = np.empty((len(a), len(b)))
    for i in range(len(a)):
        l = F @ np.array([a[i, 0], a[i, 1], 1.0])  # noqa: E741
        n = np.hypot(l[0], l[1])
        for j in range(len(b)):
            out[i, j] = abs(l[0] * b[j, 0] + l[1] * b[j, 1] + l[2]) / n
    return out


def transfer_numpy(T, a, b):
    """Vectorised perpendicular-line transfer (H&Z alg. 15.1) and eq. 6 distances."""
    M = np.einsum("na,aqr->nqr", np.c_[a, np.ones(len(a))], T)  # (n, 3, 3)
    c = np.stack(
        [
            np.cross(M[:, :, 0], M[:, :, 1]),
            np.cross(M[:, :, 1], M[:, :, 2]),
            np.cross(M[:, :, 2], M[:, :, 0]),
        ],
        1,
    )
    best = np.argmax(np.sum(c**2, -1), 1)
    le = c[np.arange(len(a)), best]  # (n, 3)
    lp = np.stack(
        [
            np.broadcast_to(le[:, None, 1], (len(a), len(b))),
            np.broadcast_to(-le[:, None, 0], (len(a), len(b))),
            -(le[:, None, 1] * b[None, :, 0] - le[:, None, 0] * b[None, :, 1]),
        ],
        -1,
    )  # (n, m, 3)
    xk = np.einsum("nmq,nqr->nmr", lp, M)
    return xk[..., :2] / xk[..., 2:]


def trifocal_numpy(T, a, b, c):
    x = transfer_numpy(T, a, b)
    return np.linalg.norm(x[:, :, None, :] - c[None, None], axis=-1)


def trifocal_loop(T, a, b, c):
    out = np.empty((len(a), len(b), len(c)))
    for i in range(len(a)):
        M = np.einsum("a,aqr->qr", np.array([a[i, 0], a[i, 1], 1.0]), T)
        crosses = [
            np.cross(M[:, 0], M[:, 1]),
            np.cross(M[:, 1], M[:, 2]),
            np.cross(M[:, 2], M[:, 0]),
        ]
        le = max(crosses, key=lambda v: v @ v)
        for j in range(len(b)):
            lp = np.array([le[1], -le[0], -(le[1] * b[j, 0] - le[0] * b[j, 1])])
            xk = lp @ M
            xk = xk[:2] / xk[2]
            for k in range(len(c)):
                out[i, j, k] = np.hypot(xk[0] - c[k, 0], xk[1] - c[k, 1])
    return out


def _jitted_rows(fn, args, reference, repeat, t_np, t_loop):
    """Rows of the jitted `fn` in float32 and float64, against the NumPy time `t_np` and
    the loop time `t_loop`; figures keyed by dtype."""
    rows, figures = [], {}
    for dtype in (np.float32, np.float64):
        typed = [np.asarray(v, dtype) for v in args]
        jitted = jax.jit(fn)
        jax.block_until_ready(jitted(*typed))
        t = median_time(lambda jitted=jitted, typed=typed: jitted(*typed), repeat)
        err = float(np.max(np.abs(np.asarray(jitted(*typed)) - reference)))
        name = np.dtype(dtype).name
        rows.append(
            [
                f"`{fn.__name__}` jit {name}",
                f"{t * 1e3:.1f} ms",
                f"{t_np / t:.1f}x",
                f"{t_loop / t:.0f}x",
                f"{err:.1e} px",
            ]
        )
        figures[name] = {
            "median_s": t,
            "vs_numpy": t_np / t,
            "vs_loop": t_loop / t,
            "max_abs_diff_px": err,
        }
    return rows, figures


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="small sizes for a quick run")
    parser.add_argument("--repeat", type=int, default=7)
    _report.add_arguments(parser)
    args = parser.parse_args(argv)
    n_pairs, n_triples = (400, 40) if args.small else (2000, 200)
    loop_pairs, loop_triples = (100, 12) if args.small else (200, 30)
    report = _report.Report(
        "geometry",
        "Geometry (`benchmarks/geometry.py`)",
        f"All-pairs epipolar distances (eq. 5) for {n_pairs} x {n_pairs} points and trifocal "
        f"distances (eq. 6) for {n_triples}^3 triples, jitted (`jax.jit`), against NumPy-vectorised "
        "code (the baseline) and a per-pair Python loop like the reference toolboxes' (timed once "
        f"on a {loop_pairs}^2 / {loop_triples}^3 block and scaled by the number of pairs / "
        f"triples). Medians of {args.repeat} runs. `max abs diff` is against the float64 NumPy "
        "result.",
        args.small,
        argv=None if argv is None else ["benchmarks/geometry.py", *argv],
    )

    rng = np.random.default_rng(0)
    P1, P2, P3 = cameras()
    X = rng.uniform(-100, 100, size=(max(n_pairs, n_triples), 3))
    xs = [np.asarray(g.project(P, X)) + rng.normal(scale=2, size=(len(X), 2)) for P in (P1, P2, P3)]
    F64 = np.asarray(g.fundamental_from_projections(P1, P2))
    T64 = np.asarray(g.trifocal_from_projections(P1, P2, P3))
    columns = ["task", "median", "vs NumPy", "vs loop", "max abs diff"]
    rows = []

    # Python loop: timed on a sub-block, scaled by the number of pairs (it is linear in them).
    a, b = xs[0][:n_pairs], xs[1][:n_pairs]
    t_np = median_time(lambda: epipolar_numpy(F64, a, b), args.repeat)
    t_loop = (
        median_time(lambda: epipolar_loop(F64, a[:loop_pairs], b[:loop_pairs]), 1)
        * (n_pairs / loop_pairs) ** 2
    )
    rows += [
        [
            "epipolar, NumPy vectorised (baseline)",
            f"{t_np * 1e3:.1f} ms",
            "1",
            f"{t_loop / t_np:.0f}x",
            "",
        ],
        ["epipolar, per-pair loop", f"{t_loop * 1e3:.0f} ms (extrapolated)", "", "1", ""],
    ]
    jitted, epipolar = _jitted_rows(
        g.epipolar_distance_matrix,
        (F64, a, b),
        epipolar_numpy(F64, a, b),
        args.repeat,
        t_np,
        t_loop,
    )
    rows += jitted
    report.figures["epipolar"] = {
        "pairs": n_pairs,
        "numpy_s": t_np,
        "loop_s_extrapolated": t_loop,
        **epipolar,
    }

    a, b, c = xs[0][:n_triples], xs[1][:n_triples], xs[2][:n_triples]
    t_np = median_time(lambda: trifocal_numpy(T64, a, b, c), args.repeat)
    t_loop = (
        median_time(
            lambda: trifocal_loop(T64, a[:loop_triples], b[:loop_triples], c[:loop_triples]), 1
        )
        * (n_triples / loop_triples) ** 3
    )
    rows += [
        [
            "trifocal, NumPy vectorised (baseline)",
            f"{t_np * 1e3:.1f} ms",
            "1",
            f"{t_loop / t_np:.0f}x",
            "",
        ],
        ["trifocal, per-triple loop", f"{t_loop * 1e3:.0f} ms (extrapolated)", "", "1", ""],
    ]
    jitted, trifocal = _jitted_rows(
        g.trifocal_distance_tensor,
        (T64, a, b, c),
        trifocal_numpy(T64, a, b, c),
        args.repeat,
        t_np,
        t_loop,
    )
    rows += jitted
    report.figures["trifocal"] = {
        "triples": n_triples,
        "numpy_s": t_np,
        "loop_s_extrapolated": t_loop,
        **trifocal,
    }
    report.table(None, columns, rows)

    met = [
        f"{task} {dtype}"
        for task in ("epipolar", "trifocal")
        for dtype in ("float32", "float64")
        if report.figures[task][dtype]["vs_numpy"] >= 1
        and report.figures[task][dtype]["vs_loop"] >= 100
    ]
    missed = [
        f"{task} {dtype}"
        for task in ("epipolar", "trifocal")
        for dtype in ("float32", "float64")
        if f"{task} {dtype}" not in met
    ]
    report.note(
        "Target: at least as fast as NumPy-vectorised and at least 100x the loop. "
        + (f"Met by {', '.join(met)}." if met else "")
        + (f" Not met by {', '.join(missed)}." if missed else "")
    )
    report.write(not args.no_write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
