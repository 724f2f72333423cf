"""`paper_repro/pose_confusion.py`: the estimated state of a view at a distance cut, the
confusion matrix and accuracies of its summary (against a brute-force count), and its bags'
seeds (disjoint from every other script's)."""

import itertools
import math

import numpy as np
import pytest

from xrayjax import active, pipelines


def _view(true, nearest, distance, iou):
    detected = nearest is not None
    return {
        "true_state": true,
        "nearest_state": nearest,
        "distance": distance,
        "score": 3.0 if detected else None,
        "iou": iou if detected else None,
    }


def test_estimated_state_at_a_cut(pose_confusion):
    est = pose_confusion.estimated_state
    assert est(_view("GP", "GP", 0.5, 0.8), 0.6) == "GP"
    assert est(_view("GP", "GP", 0.6, 0.8), 0.6) == "GP"  # at the cut: accepted
    assert est(_view("GP", "D1", 0.61, 0.8), 0.6) == "ND"
    assert est(_view("GP", None, None, None), math.inf) == "ND"
    assert est(_view("GP", "D2", 5.0, 0.8), math.inf) == "D2"


def test_summary_against_a_brute_force_count(pose_confusion):
    rng = np.random.default_rng(0)
    states = [s for s in active.PAPER_STATES if s != "ND"]
    rows = []
    for _ in range(200):
        detected = rng.random() < 0.7
        rows.append(
            _view(
                str(rng.choice(states)),
                str(rng.choice(states)) if detected else None,
                float(rng.uniform(0.3, 0.9)) if detected else None,
                float(rng.uniform(0.0, 1.0)),
            )
        )
    labels = list(pose_confusion.LABELS)
    assert set(labels) == set(active.PAPER_STATES)
    for cut in (0.5, 0.7, math.inf):
        s = pose_confusion.summary(rows, cut)
        est = [
            "ND" if r["nearest_state"] is None or r["distance"] > cut else r["nearest_state"]
            for r in rows
        ]
        m = np.asarray(s["matrix"])
        for (i, a), (j, b) in itertools.product(enumerate(labels), repeat=2):
            assert m[i, j] == sum(
                r["true_state"] == a and e == b for r, e in zip(rows, est, strict=True)
            )
        assert m[labels.index("ND")].sum() == 0 and m.sum() == len(rows) == s["views"]
        right = [r["true_state"] == e for r, e in zip(rows, est, strict=True)]
        assert s["accuracy"] == pytest.approx(np.mean(right))
        det = [i for i, r in enumerate(rows) if r["score"] is not None]
        on = [i for i in det if rows[i]["iou"] > pose_confusion.THETA]
        assert s["detected"] == len(det) and s["on_threat"] == len(on)
        assert s["accuracy_detected"] == pytest.approx(np.mean([right[i] for i in det]))
        assert s["accuracy_on_threat"] == pytest.approx(np.mean([right[i] for i in on]))
        assert s["accepted"] == sum(e != "ND" for e in est)
        merged = {"DE1": "DE", "DE2": "DE", "D1": "D", "D2": "D", "GP": "GP", "ND": "ND"}
        assert s["accuracy_unsided"] == pytest.approx(
            np.mean([merged[r["true_state"]] == merged[e] for r, e in zip(rows, est, strict=True)])
        )
        assert s["cut"] == (None if cut == math.inf else cut)
    lines = pose_confusion.matrix_lines(pose_confusion.summary(rows, 0.7))
    assert len(lines) == 2 + len(labels) and lines[0].count("|") == len(labels) + 3


def test_bags_are_disjoint_from_every_other_script(pose_confusion):
    """Its bags (up to 100 per threat) share no seed with the other scripts' bags (their
    bases with up to 1000 bags each) or the twin recipe's training and negative bags."""
    ours = {base + 1 + i for base in pose_confusion.FIRST_SEED.values() for i in range(100)}
    others = {1000 + i for i in range(10)}  # the recipe's negatives and calibration bags
    for kind in ("handgun", "razor_blade"):
        others |= set(pipelines.twin_recipe(kind).clutter_seeds)
    bases = [2000, 2100, 3000, 3100, 7000, 7100]  # aism_twin.py, active_twin.py
    bases += [21001, 21101, 22001, 22101, 27001, 27101]  # paper_experiment.py
    others |= {b + i for b in bases for i in range(1000)}
    assert not ours & others
