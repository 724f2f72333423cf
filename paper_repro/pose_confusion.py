"""The paper's pose states on the digital twin: eq. 1 against the paper's pose database
(the threat alone at alpha, gamma in {120, ..., 240} and beta in {0, 30, 60, 90} degrees,
each image's state its gamma group), the confusion matrix of the estimated state against the
true state of twin test views, and how the accuracy depends on the distance cut of eq. 1.

    python paper_repro/pose_confusion.py [--small] [--bags N] [--threat handgun|razor_blade|both]

Writes paper_repro/results/pose_confusion{_small}.{md,json}. A development measurement: no
setting is chosen on it. Every image is a twin render (no GDXray pixel is involved).
"""

import argparse
import json
import math
import pathlib
import sys
import time

import jax
import numpy as np

import xrayjax
from xrayjax import active, pipelines, sim
from xrayjax.evaluation import confusion_matrix, iou

RESULTS = pathlib.Path(__file__).resolve().parent / "results"
THETA = 0.3
STEP_DEG = 10.0
# Bag seeds, disjoint from those of every other script (paper_repro/*.py): the bags
# FIRST_SEED[kind] + 1, + 2, ...
FIRST_SEED = {"handgun": 31000, "razor_blade": 32000}
# Distance cuts of eq. 1 reported (the twin recipe's own cut is among them).
CUTS = (0.4, 0.5, 0.6, 0.7, 0.8, math.inf)
# Rows and columns of the matrix: the paper's states (ND is never a true state here: every
# view holds the threat; a view without a detection is estimated ND).
LABELS = active.PAPER_STATES


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def estimated_state(view: dict, cut: float) -> str:
    """The state of a view's strongest detection at a distance cut: its nearest reference's
    state when within the cut, ND when above it or without a detection."""
    if view["nearest_state"] is None or not view["distance"] <= cut:
        return "ND"
    return view["nearest_state"]


def view_rows(system, references, seed: int, kind: str) -> list[dict]:
    """One row per stage angle (every STEP_DEG) of the twin bag `seed`: the paper angles and
    true state of the threat, the strongest detection's score, overlap with the threat's box,
    nearest reference (eq. 1, set distance) and its state."""
    bag = sim.make_bag(jax.random.key(seed), threat=kind, textures="procedural")
    views = pipelines.BagViews(system, bag, seed)
    rows = []
    for gamma_deg in np.arange(0.0, 360.0, STEP_DEG):
        _, _, truth, d = views.get(gamma_deg)
        g = np.deg2rad(gamma_deg)
        angles = [float(a) for a in sim.paper_pose_angles(bag, system.rig, g)]
        row = {
            "seed": seed,
            "stage_deg": float(gamma_deg),
            "paper_angles_deg": angles,
            "true_state": active.paper_state_of_gamma(angles[2]),
            "visibility": float(sim.visibility(bag, system.rig, g)),
            "score": None,
            "iou": None,
            "nearest": None,
            "nearest_state": None,
            "nearest_angles_deg": None,
            "distance": None,
        }
        kept = np.flatnonzero(np.asarray(d.scores) >= system.threshold)
        if kept.size:
            k = int(kept[np.argmax(np.asarray(d.scores)[kept])])
            est, _ = references.estimate(d.features_of(k))
            nearest = int(np.argmin(est.distances))
            row.update(
                score=float(d.scores[k]),
                iou=float(iou(d.boxes[k], truth)),
                nearest=nearest + 1,
                nearest_state=references.states[nearest],
                nearest_angles_deg=[
                    float(a) for a in np.degrees(np.asarray(references.angles[nearest], float))
                ],
                distance=float(est.distances[nearest]),
            )
        rows.append(row)
    return rows


def unsided(state: str) -> str:
    """The state without its side: DE1, DE2 -> DE; D1, D2 -> D; GP and ND as they are."""
    return state.rstrip("12")


def summary(rows: list[dict], cut: float) -> dict:
    """The confusion matrix at a cut and the accuracies: over all views, over the views with
    a detection, over those whose strongest detection is on the threat (a_o > THETA), and
    over all views with the sides merged (`unsided`)."""
    true = [r["true_state"] for r in rows]
    est = [estimated_state(r, cut) for r in rows]
    detected = [i for i, r in enumerate(rows) if r["score"] is not None]
    on_threat = [i for i in detected if rows[i]["iou"] > THETA]

    def accuracy(idx):
        return sum(true[i] == est[i] for i in idx) / len(idx) if idx else None

    return {
        "cut": None if cut == math.inf else cut,
        "matrix": confusion_matrix(true, est, LABELS).tolist(),
        "accuracy": accuracy(range(len(rows))),
        "accuracy_detected": accuracy(detected),
        "accuracy_on_threat": accuracy(on_threat),
        "accuracy_unsided": sum(unsided(t) == unsided(e) for t, e in zip(true, est, strict=True))
        / len(rows),
        "accepted": sum(e != "ND" for e in est),
        "views": len(rows),
        "detected": len(detected),
        "on_threat": len(on_threat),
    }


def run_kind(kind: str, args, report: dict) -> None:
    t0 = time.time()
    system = pipelines.twin_system(kind, quick=args.small, verbose=True)
    train_s = time.time() - t0
    t1 = time.time()
    poses = pipelines.paper_poses()
    references = pipelines.paper_reference_poses(kind, system.rig, system.model, math.inf)
    reference_s = time.time() - t1
    skipped = pipelines.paper_poses_skipped(references)
    log(f"{kind}: {len(references)} of {len(poses)} paper reference poses, {reference_s:.0f} s")
    n_bags = args.bags or (1 if args.small else 3)
    t1 = time.time()
    rows = []
    for i in range(n_bags):
        seed = FIRST_SEED[kind] + 1 + i
        rows += view_rows(system, references, seed, kind)
        log(f"{kind}: bag {seed} done, {time.time() - t1:.0f} s")
    views_s = time.time() - t1
    recipe_cut = pipelines.twin_recipe(kind, quick=args.small).pose_max_distance
    cuts = sorted(set(CUTS) | {recipe_cut})
    report["threats"][kind] = {
        "score_threshold": system.threshold,
        "recipe_cut": recipe_cut,
        "bags": [FIRST_SEED[kind] + 1 + i for i in range(n_bags)],
        "references": references.rows(),
        "skipped_poses": [list(p) for p in skipped],
        "by_cut": [summary(rows, c) for c in cuts],
        "views": rows,
        "runtime_s": {
            "train": train_s,
            "references": reference_s,
            "views": views_s,
            "total": time.time() - t0,
        },
    }


def matrix_lines(s: dict) -> list[str]:
    lines = [
        "| true \\ estimated | " + " | ".join(LABELS) + " | views |",
        "|---|" + "---|" * (len(LABELS) + 1),
    ]
    for label, row in zip(LABELS, s["matrix"], strict=True):
        lines.append(f"| {label} | " + " | ".join(str(v) for v in row) + f" | {sum(row)} |")
    return lines


def percent(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def write(report: dict, args) -> None:
    suffix = "_small" if args.small else ""
    lines = [
        "# The paper's pose states on the digital twin (eq. 1, the paper's pose database)",
        "",
        "Reference poses: the procedural threat alone, noise-free, at the paper's 100 poses "
        "(alpha, gamma in 120..240, beta in 0..90 degrees; our convention of the angles, "
        "`sim.paper_pose_scene`), each image's state its gamma group (D1 = 120, DE1 = 150, "
        "GP = 180, DE2 = 210, D2 = 240), SIFT with the detector's settings. Test views: twin "
        f"bags (procedural textures) at stage angles every {STEP_DEG:g} degrees. True state: "
        "the gamma group of the threat's paper pose in the view (`sim.paper_pose_angles`, "
        "`active.paper_state_of_gamma`: the back of the plate is a replica of its front). "
        "Estimated state: the nearest reference (set distance) of the strongest detection "
        "at or above the score threshold, ND when none or when its distance is above the cut. "
        "For a plate upright in the view (alpha = 180) seen in parallel projection, turns by "
        "+theta and -theta about the vertical give the same image (its width shrinks by "
        "cos theta either way): DE1 and DE2, D1 and D2 differ only by the perspective and the "
        "plate's thickness, so the accuracy is also given with the two sides merged. "
        "A development measurement: no setting is chosen on it."
        + (" Quick detectors (`twin_system(quick=True)`)." if args.small else ""),
        "",
    ]
    for kind, r in report["threats"].items():
        rt = r["runtime_s"]
        by_cut = {math.inf if s["cut"] is None else s["cut"]: s for s in r["by_cut"]}
        main = by_cut[r["recipe_cut"]]
        lines += [
            f"## {kind}",
            "",
            f"Bags {', '.join(str(b) for b in r['bags'])}: {main['views']} views, "
            f"{main['detected']} with a detection at score >= {r['score_threshold']:g}, "
            f"{main['on_threat']} of them on the threat (a_o > {THETA}). "
            f"{len(r['references'])} reference poses"
            + (
                f" ({len(r['skipped_poses'])} renders without keypoints left out)"
                if r["skipped_poses"]
                else ""
            )
            + f". Times: twin system (detector, its own references, Q) {rt['train']:.0f} s, "
            f"paper references {rt['references']:.0f} s, "
            f"views {rt['views']:.0f} s.",
            "",
            f"### Confusion matrix at the twin recipe's distance cut {r['recipe_cut']:g} "
            "(rows true, columns estimated)",
            "",
            *matrix_lines(main),
            "",
            "### Accuracy against the distance cut",
            "",
            "| cut | accepted | accuracy, all views | views with a detection | "
            "detection on the threat | all views, sides merged |",
            "|---|---|---|---|---|---|",
        ]
        for s in r["by_cut"]:
            lines.append(
                f"| {'none' if s['cut'] is None else format(s['cut'], 'g')} | {s['accepted']} | {percent(s['accuracy'])} | "
                f"{percent(s['accuracy_detected'])} | {percent(s['accuracy_on_threat'])} | "
                f"{percent(s['accuracy_unsided'])} |"
            )
        lines += [
            "",
            "Without a cut (every detection gets a pose):",
            "",
            *matrix_lines(by_cut[math.inf]),
            "",
        ]
    lines += [
        "(accuracy: share of views whose estimated state is the true state; a view without a "
        "detection counts as wrong, its true state is never ND)",
        "",
    ]
    md = RESULTS / f"pose_confusion{suffix}.md"
    md.write_text("\n".join(lines))
    (RESULTS / f"pose_confusion{suffix}.json").write_text(json.dumps(report, indent=1))
    log(f"wrote {md}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="quick detectors, 1 bag per threat")
    parser.add_argument("--bags", type=int, default=None, help="bags per threat")
    parser.add_argument("--threat", default="both", choices=("handgun", "razor_blade", "both"))
    args = parser.parse_args(argv)
    if args.bags is not None and args.bags < 1:
        parser.error(f"--bags: expected a positive number, got {args.bags}")
    kinds = ("handgun", "razor_blade") if args.threat == "both" else (args.threat,)
    report = {
        "package_versions": xrayjax.package_versions(),
        "small": args.small,
        "step_deg": STEP_DEG,
        "labels": list(LABELS),
        "threats": {},
    }
    for kind in kinds:
        run_kind(kind, args, report)
    write(report, args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
