"""paper_repro/paper_experiment.py: the choice of settings on development sequences, and the
quick run of the whole protocol on the twin."""

import json

import numpy as np
import pytest
from scripted_sequences import TRUTH, N, sequence, view

from xrayjax import pipelines


def test_choose_separates_true_detections_from_false_alarms(paper_experiment):
    # True detections score 5 in every view; the threat-free bag holds a false alarm of
    # score 1 in every view: only a threshold above 1 and at most 5 keeps F1 = 1.
    threat = sequence([view([TRUTH[0]], [5.0], ["GP"]) for _ in range(N)], name="t")
    far = [400.0, 300.0, 450.0, 380.0]
    free = sequence([view([far], [1.0], ["GP"]) for _ in range(N)], truth=None, name="f")
    settings, grid = paper_experiment.choose([threat, free], pipelines.paper_policy(), True)
    t = settings["plain"]["score_threshold"]
    assert 1.0 < t <= 5.0
    assert grid["best_plain"]["f1_all"] == pytest.approx(1.0)
    assert grid["best_plain"]["false_alarms"] == 0.0
    # A threshold that keeps the false alarms is worse on the grid.
    worse = [g for g in grid["plain"] if g["score_threshold"] <= 1.0]
    assert worse and all(g["f1_all"] < 1.0 for g in worse)
    assert 1.0 < settings["G"]["score_threshold"] <= 5.0


def test_paper_policy_is_table2_first():
    policy = pipelines.paper_policy()
    assert {s: r[0] for s, r in policy.items()} == {
        "DE1": -30.0,
        "D1": 60.0,
        "DE2": 30.0,
        "D2": -60.0,
        "ND": 60.0,
    }


@pytest.mark.slow
def test_quick_run_of_the_protocol(paper_experiment, tmp_path):
    paper_experiment.main(
        ["--small", "--out", str(tmp_path), "--cache", str(tmp_path / "cache"), "--bootstrap", "50"]
    )
    report = json.loads((tmp_path / "paper_experiment_small.json").read_text())
    for kind in ("handgun", "razor_blade"):
        rows = report[kind]["rows"]
        assert list(rows) == ["single view", "Q-active", "R-active", "Q-active + G", "R-active + G"]
        n_p = rows["single view"]["prf"][0]["n_p"]
        assert n_p == 36  # one bag with the threat, every view a start
        for label, r in rows.items():
            p = r["prf"][0]
            assert p["n_p"] == n_p and 0 <= p["tp"] <= n_p
            assert 1.0 <= r["mean_views"] <= (1.0 if label == "single view" else 8.0)
            lo, hi = r["intervals"][0]["f1"]
            assert lo <= p["f1"] + 1e-12 and p["f1"] <= hi + 1e-12
            # Recall falls as the overlap threshold rises (eq. 7).
            tps = [x["tp"] for x in r["prf"]]
            assert tps == sorted(tps, reverse=True)
        cm = np.array(report[kind]["confusion"]["matrix"])
        assert cm.sum() == 36
        (bag,) = report[kind]["views_found"]  # the bag with the threat, with its exposure
        assert 0 <= bag["good_views"] <= bag["scan_views"] == 6
        assert 0.0 <= bag["contrast_median"] <= bag["contrast_max"]
    assert (tmp_path / "paper_experiment_small.md").read_text().count("| Q-active + G |") == 2


def test_a_run_of_one_threat_keeps_the_others_tables(paper_experiment, tmp_path):
    path = tmp_path / "paper_experiment_family.json"
    assert paper_experiment.keep_other_threats({}, path) == []  # no earlier file
    earlier = {
        "packages": {"xrayjax": "0.0.1"},
        "handgun": {"rows": {"Q-active": 1}, "bags": [1, 2]},
        "razor_blade": {"rows": {"Q-active": 2}, "bags": [3, 4]},
    }
    path.write_text(json.dumps(earlier))
    report = {"razor_blade": {"rows": {"Q-active": 3}, "bags": [5, 6]}}
    assert paper_experiment.keep_other_threats(report, path) == ["handgun"]
    assert report["handgun"] == earlier["handgun"] | {"packages": {"xrayjax": "0.0.1"}}
    assert report["razor_blade"] == {"rows": {"Q-active": 3}, "bags": [5, 6]}  # this run's
    both = {"handgun": {}, "razor_blade": {}}
    assert paper_experiment.keep_other_threats(both, path) == [] and both["handgun"] == {}


def test_choosing_for_one_threat_keeps_the_others_recipe(paper_experiment, tmp_path):
    path = tmp_path / "protocol.toml"
    split = {"development": {"handgun": [1, 2]}, "test": {"handgun": [3, 4]}}
    old = {"name": "p", "split": split, "handgun": {"plain": {"score_threshold": 1.5}}}
    pipelines.write_recipe(path, old)
    data = {
        "name": "p",
        "split": {"development": {"razor_blade": [5]}, "test": {"razor_blade": [6]}},
        "razor_blade": {"plain": {"score_threshold": 0.5}},
    }
    kept = paper_experiment.keep_other_recipe_threats(data, path, ("razor_blade",))
    assert kept == ["handgun"]
    assert data["handgun"] == {"plain": {"score_threshold": 1.5}}
    assert data["split"]["development"] == {"razor_blade": [5], "handgun": [1, 2]}
    assert data["split"]["test"] == {"razor_blade": [6], "handgun": [3, 4]}
    # a threat chosen again is this run's
    again = {"name": "p", "split": {"development": {}, "test": {}}, "handgun": {"plain": {}}}
    assert paper_experiment.keep_other_recipe_threats(again, path, ("handgun",)) == []
    assert again["handgun"] == {"plain": {}}
    assert paper_experiment.keep_other_recipe_threats({}, tmp_path / "none.toml", ()) == []
