"""Active-vision inspection of digital-twin bags: the learned Q matrix (the twin's Table 1),
strategies compared (single view, random-active and Q-active, with and without geometric
validation; cf. the paper's Figs. 10 and 12), and the distances d0 (eq. 5) and d1 (eq. 6)
between detections of the same threat and of false alarms across views.

    python paper_repro/active_twin.py [--small] [--bags N] [--threat handgun|razor_blade|both]

Writes paper_repro/results/active_twin{_small}.{md,json} and active_twin_d0d1.png. Every
image is a twin render (no GDXray pixel is involved).
"""

import argparse
import dataclasses
import itertools
import json
import pathlib
import sys
import time

import jax
import numpy as np

import xrayjax
from xrayjax import geometry as xg, pipelines, sim
from xrayjax.evaluation import iou

RESULTS = pathlib.Path(__file__).resolve().parent / "results"
THETA = 0.3
STRATEGIES = (
    ("single view", "single", False),
    ("random-active", "random", False),
    ("random-active + validation", "random", True),
    ("Q-active", "q", False),
    ("Q-active + validation", "q", True),
)
# Bag seeds: the test (and development) bags of paper_repro/aism_twin.py with the threat, and
# threat-free bags not used for training. The validation tolerances (InspectionConfig's
# defaults) were chosen from the d0 / d1 distributions of the development split.
SPLITS = {
    "test": {"handgun": 2100, "razor_blade": 3100, None: 7000},
    "dev": {"handgun": 2000, "razor_blade": 3000, None: 7100},
}


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def score(result, truth_of_view) -> tuple[int, int, int]:
    """(TP, FP, FN) of an inspection: its final detections against the threat's box in the
    final view (a_o > THETA, one-to-one: the best-overlapping detection may be the TP)."""
    has_threat = truth_of_view is not None
    if result.final_view is None:
        return 0, 0, int(has_threat)
    boxes = result.final_boxes
    if not has_threat:
        return 0, boxes.shape[0], 0
    truth = truth_of_view(result.final_view)
    overlaps = np.array([float(iou(b, truth)) for b in boxes])
    tp = int(overlaps.max() > THETA)
    return tp, boxes.shape[0] - tp, 1 - tp


def pair_distances(views: pipelines.BagViews, angles, threshold):
    """d0 between the strongest-kept detections of all pairs of the given views, labelled
    by whether both overlap the threat; d1 for all triples likewise."""
    dets = []
    for g in angles:
        image, P, truth, d = views.get(g)
        keep = d.scores >= threshold
        boxes = d.boxes[keep][:5]
        centres = 0.5 * (boxes[:, :2] + boxes[:, 2:])
        real = np.array([truth is not None and float(iou(b, truth)) > THETA for b in boxes], bool)
        sizes = np.sqrt(np.prod(boxes[:, 2:] - boxes[:, :2], axis=1))
        dets.append((P, centres, real, sizes))
    d0 = []
    for (Pi, ci, ri, si), (Pj, cj, rj, sj) in itertools.combinations(dets, 2):
        if not (ci.size and cj.size):
            continue
        F = xg.fundamental_from_projections(Pi, Pj)
        D = np.maximum(
            np.asarray(xg.epipolar_distance_matrix(F, ci, cj)),
            np.asarray(xg.epipolar_distance_matrix(F.T, cj, ci)).T,
        )
        for a, b in itertools.product(range(len(ci)), range(len(cj))):
            size = 0.5 * (si[a] + sj[b])
            d0.append((float(D[a, b]), bool(ri[a] and rj[b]), float(size)))
    d1 = []
    for (Pi, ci, ri, si), (Pj, cj, rj, sj), (Pk, ck, rk, sk) in itertools.combinations(dets, 3):
        if not (ci.size and cj.size and ck.size):
            continue
        T = xg.trifocal_from_projections(Pi, Pj, Pk)
        D = np.asarray(xg.trifocal_distance_tensor(T, ci, cj, ck))
        for a, b, c in itertools.product(range(len(ci)), range(len(cj)), range(len(ck))):
            size = (si[a] + sj[b] + sk[c]) / 3
            d1.append((float(D[a, b, c]), bool(ri[a] and rj[b] and rk[c]), float(size)))
    return d0, d1


def run_kind(kind, args, report):
    t0 = time.time()
    system = pipelines.twin_system(kind, quick=args.small, verbose=True)
    c = system.inspection
    report["inspection"][kind] = {
        "eps0": c.eps0,
        "eps1": c.eps1,
        "relative": c.relative,
        "nd_move": c.nd_move,
        "new_step_deg": c.new_step_deg,
        "recipe": f"recipes/twin-{kind}.toml",
    }
    report["q"][kind] = {
        "table": system.diagram.table(system.q),
        "policy": system.diagram.policy(system.q),
        "q": np.asarray(system.q).round(4).tolist(),
        "states": list(system.diagram.states),
        "actions_deg": list(system.diagram.actions_deg),
    }
    n_bags = args.bags or (3 if args.small else 10)
    n_free = max(1, n_bags // 2)
    totals = {name: np.zeros(3, int) for name, _, _ in STRATEGIES}
    views_used = {name: [] for name, _, _ in STRATEGIES}
    d0_all, d1_all, rows = [], [], []
    seeds = SPLITS[args.split]
    bags = [(seeds[kind] + 1 + i, kind) for i in range(n_bags)]
    bags += [(seeds[None] + 1 + i, None) for i in range(n_free)]
    for seed, threat in bags:
        bag = sim.make_bag(jax.random.key(seed), threat=threat, textures="procedural")
        views = pipelines.BagViews(system, bag, seed)
        start = float(np.random.default_rng(seed).choice(np.arange(0.0, 360.0, 10.0)))
        for name, strategy, validate in STRATEGIES:
            config = dataclasses.replace(system.inspection, strategy=strategy, validate=validate)
            rng = np.random.default_rng(seed + 17)
            result, _, truths = pipelines.inspect_bag(system, views, start, config, rng)
            truth_of = None if threat is None else (lambda v, truths=truths: truths[v])
            tp, fp, fn = score(result, truth_of)
            totals[name] += (tp, fp, fn)
            views_used[name].append(len(result.steps))
            rows.append(
                {
                    "seed": seed,
                    "threat": threat,
                    "strategy": name,
                    "start_deg": start,
                    "views": [s.gamma_deg for s in result.steps],
                    "states": [s.state for s in result.steps],
                    "tp_fp_fn": [tp, fp, fn],
                }
            )
        d0, d1 = pair_distances(views, views.angles, system.threshold)
        d0_all += d0
        d1_all += d1
        log(f"{kind}: bag {seed} ({threat or 'no threat'}) done, {time.time() - t0:.0f} s")
    table = []
    for name, _, _ in STRATEGIES:
        tp, fp, fn = (int(v) for v in totals[name])
        pr = tp / (tp + fp) if tp + fp else 1.0
        re = tp / (tp + fn) if tp + fn else 0.0
        f1 = 2 * pr * re / (pr + re) if pr + re else 0.0
        table.append(
            {
                "strategy": name,
                "Pr": 100 * pr,
                "Re": 100 * re,
                "F1": 100 * f1,
                "TP": tp,
                "FP": fp,
                "FN": fn,
                "mean views": float(np.mean(views_used[name])),
            }
        )
    report["strategies"][kind] = {
        "bags with threat": n_bags,
        "threat-free bags": n_free,
        "threshold": system.threshold,
        "table": table,
        "runtime_s": time.time() - t0,
    }
    report["inspections"][kind] = rows
    report["d0"][kind] = d0_all
    report["d1"][kind] = d1_all


def percentiles(values, digits=1):
    if not values:
        return "-"
    p = np.percentile(values, [10, 50, 90])
    return f"{p[0]:.{digits}f} / {p[1]:.{digits}f} / {p[2]:.{digits}f} (n = {len(values)})"


def write(report, args):
    suffix = ("_small" if args.small else "") + ("_dev" if args.split == "dev" else "")
    lines = [
        f"# Active-vision inspection of digital-twin bags ({args.split} bags)",
        "",
        "Twin bags with procedural textures; detector trained on twin renders of the threat "
        "alone; states from the pose estimate against twin reference poses; the transition "
        "model from stage scans of the threat alone (10 degree steps, tilts -20..20 degrees); "
        "reward 100 P(GP) - 1 per rotation, discount 0.8, GP terminal. An inspection starts at "
        f"a stage angle drawn from the bag seed; it is scored on its final detections (a_o > {THETA}). "
        "Every strategy sees the same images of a bag. Validation keeps detections with "
        "epipolar partners (two views, d0 < eps0 px + relative x the detections' size) or "
        "trifocal partners (three or more views, d1 < eps1 px + relative x size); after a view "
        "with no detection the stage goes to the next position by `nd_move` (new: an unseen "
        "position of the `new_step_deg` grid). Settings from the recipes:",
        "",
        "| threat | eps0 (px) | eps1 (px) | relative | nd_move | new_step_deg | recipe |",
        "|---|---|---|---|---|---|---|",
        *(
            f"| {k} | {c['eps0']:g} | {c['eps1']:g} | {c['relative']:g} | {c['nd_move']} | "
            f"{c['new_step_deg']:g} | `{c['recipe']}` |"
            for k, c in report["inspection"].items()
        ),
        "",
    ]
    for kind, q in report["q"].items():
        lines += [f"## {kind}: Q matrix (percent of its largest entry)", "", q["table"], ""]
        lines.append(
            "Next best view: " + ", ".join(f"{s} -> {a:+g} deg" for s, a in q["policy"].items())
        )
        lines.append("")
        st = report["strategies"][kind]
        lines += [
            f"### {kind}: strategies ({st['bags with threat']} bags with the threat, "
            f"{st['threat-free bags']} without; score threshold {st['threshold']:g}; "
            f"{st['runtime_s']:.0f} s)",
            "",
            "| strategy | Pr | Re | F1 | TP | FP | FN | mean views |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in st["table"]:
            lines.append(
                f"| {r['strategy']} | {r['Pr']:.1f} | {r['Re']:.1f} | {r['F1']:.1f} | {r['TP']} | "
                f"{r['FP']} | {r['FN']} | {r['mean views']:.2f} |"
            )
        lines.append("")
        d0, d1 = report["d0"][kind], report["d1"][kind]
        lines += [
            f"### {kind}: d0 and d1 between detections of different views (10th / 50th / 90th percentile, px)",
            "",
            "| distance | both (all) detections on the threat | any false alarm |",
            "|---|---|---|",
            f"| d0 (eq. 5), px | {percentiles([d for d, r, _ in d0 if r])} | {percentiles([d for d, r, _ in d0 if not r])} |",
            f"| d1 (eq. 6), px | {percentiles([d for d, r, _ in d1 if r])} | {percentiles([d for d, r, _ in d1 if not r])} |",
            f"| d0 / detection size | {percentiles([d / z for d, r, z in d0 if r], 2)} | {percentiles([d / z for d, r, z in d0 if not r], 2)} |",
            f"| d1 / detection size | {percentiles([d / z for d, r, z in d1 if r], 2)} | {percentiles([d / z for d, r, z in d1 if not r], 2)} |",
            "",
            "(detection size: the square root of the box area, averaged over the detections involved)",
            "",
        ]
    md = RESULTS / f"active_twin{suffix}.md"
    md.write_text("\n".join(lines))
    (RESULTS / f"active_twin{suffix}.json").write_text(json.dumps(report, indent=1))
    log(f"wrote {md}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = list(report["d0"])
    fig, axes = plt.subplots(len(kinds), 2, figsize=(9, 3.2 * len(kinds)), squeeze=False)
    for row, kind in enumerate(kinds):
        for col, (name, values) in enumerate(
            (("d0", report["d0"][kind]), ("d1", report["d1"][kind]))
        ):
            ax = axes[row, col]
            bins = np.logspace(-1, 3, 41)
            for real, label, color in (
                (True, "threat", "tab:green"),
                (False, "false alarm", "tab:red"),
            ):
                vals = [min(max(d, 0.11), 999) for d, r, _ in values if r == real]
                if vals:
                    ax.hist(vals, bins=bins, alpha=0.6, label=label, color=color)
            ax.set_xscale("log")
            ax.set_xlabel(f"{name} (px)")
            ax.set_title(f"{kind}: {name}", fontsize=9)
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(RESULTS / f"active_twin_d0d1{suffix}.png", dpi=100)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="quick detector, 3 bags per threat")
    parser.add_argument("--bags", type=int, default=None, help="bags with a threat per kind")
    parser.add_argument("--threat", default="both", choices=("handgun", "razor_blade", "both"))
    parser.add_argument(
        "--split", default="test", choices=tuple(SPLITS), help="test bags or development bags"
    )
    args = parser.parse_args(argv)
    kinds = ("handgun", "razor_blade") if args.threat == "both" else (args.threat,)
    report = {k: {} for k in ("inspection", "q", "strategies", "inspections", "d0", "d1")}
    report["package_versions"] = xrayjax.package_versions()
    for kind in kinds:
        run_kind(kind, args, report)
    write(report, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
