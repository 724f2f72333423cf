"""paper_repro/family_razor_dev.py: its recipe variants and its measure."""

import types

import numpy as np
import pytest

from xrayjax import pipelines


def test_a_variant_replaces_only_its_settings(family_razor_dev, tmp_path):
    base = pipelines.twin_recipe("razor_blade", recipe=family_razor_dev.RECIPE)
    changes = {"members": 5, "detect.min_support": 2, "train.codebook_size": 700}
    path = family_razor_dev.variant_recipe(changes, tmp_path, "a variant")
    got = pipelines.twin_recipe("razor_blade", recipe=path)
    assert (got.members, got.detect.min_support, got.train.codebook_size) == (5, 2, 700)
    # everything else is the recipe's, its rig included
    assert got.make_rig().energy_kev == base.make_rig().energy_kev
    assert (
        got.train.rotations == base.train.rotations
        and got.detect.bandwidth == base.detect.bandwidth
    )


def test_the_threshold_lets_one_false_alarm_through(family_razor_dev, monkeypatch):
    # Scripted detections: each "image" is its (scores, boxes).
    def fake_detect(model, image, config):
        scores, boxes = image
        return types.SimpleNamespace(scores=np.asarray(scores), boxes=np.asarray(boxes))

    monkeypatch.setattr(family_razor_dev, "detect", fake_detect)
    truth = np.array([0.0, 0.0, 10.0, 10.0])
    on, off = [0.0, 0.0, 10.0, 10.0], [50.0, 50.0, 60.0, 60.0]
    seed = family_razor_dev.THREAT_BAGS[0]
    views = [
        (7101, False, ([3.0, 1.0], [off, off]), None),  # threat-free: scores 3 and 1
        (7102, False, ([2.0], [off]), None),  # threat-free: 2 (the second highest)
        (seed, True, ([2.5, 0.5], [on, off]), truth),  # true, above 2
        (seed, True, ([2.0], [on]), truth),  # true but at 2: not above it
        (seed, True, ([4.0], [off]), truth),  # strongest is a false alarm
        (seed, True, ([], np.zeros((0, 4))), truth),  # nothing
    ]
    r = family_razor_dev.score(None, None, views)
    assert r["threshold"] == pytest.approx(2.0) and r["threshold"] > 2.0
    assert (r["true_views"], r["false_alarms"], r["threat_views"]) == (1, 1, 4)
    assert r["per_bag"][str(seed)] == 1
