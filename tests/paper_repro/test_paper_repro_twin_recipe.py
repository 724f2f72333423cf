"""`paper_repro/aism_twin.py` chooses the twin detector's recipe on its development bags; it
and the twin system (`xrayjax.pipelines.twin_system`, used by `active_twin.py` and `xrayjax
demo`) both take it from `xrayjax.pipelines.twin_recipe`, which reads recipes/twin-<threat>.toml
(the system's boxes stay the votes' mean: see the recipe's notes). The files' splits are the
scripts' bags."""

import dataclasses

import pytest

from xrayjax import pipelines, sim


@pytest.mark.parametrize("kind", sim.THREATS)
def test_aism_twin_trains_and_detects_with_the_twin_recipe(aism_twin, kind):
    recipe = pipelines.twin_recipe(kind)
    assert aism_twin.RECIPE[kind] == recipe
    single_view = aism_twin.detect_config(kind, "procedural")
    assert dataclasses.replace(single_view, keypoint_box_weight=0.0) == recipe.detect
    assert aism_twin.NEGATIVE_SEEDS == recipe.negative_seeds
    assert aism_twin.clutter_seeds(kind, small=False) == recipe.clutter_seeds


def test_aism_twin_bags_are_disjoint(aism_twin):
    """Training, negative, calibration, development and test bags of the procedural run
    (one seed each, no bag skipped) never share a seed."""
    last = aism_twin.NEGATIVE_SEEDS[-1]
    threat_free = set(aism_twin.NEGATIVE_SEEDS) | set(
        range(last + 1, last + 1 + aism_twin.CALIBRATION_BAGS)
    )
    groups = [threat_free]
    for kind in sim.THREATS:
        dev = aism_twin.DEV_SEEDS[kind]
        test = aism_twin.SEEDS[kind]
        groups += [
            set(aism_twin.clutter_seeds(kind, small=False)),
            set(range(dev + 1, dev + 1 + aism_twin.N_DEV_BAGS)),
            set(range(test + 1, test + 9)),
        ]
    assert all(groups)
    assert len(set().union(*groups)) == sum(len(g) for g in groups)


@pytest.mark.parametrize("kind", sim.THREATS)
def test_recipe_files_name_the_scripts_bags(aism_twin, active_twin, kind):
    split = pipelines.load_recipe(f"twin-{kind}")["split"]
    detector, threshold = split["detector"], split["score_threshold"]
    dev, test = aism_twin.DEV_SEEDS[kind], aism_twin.SEEDS[kind]
    assert detector["development"] == list(range(dev + 1, dev + 1 + aism_twin.N_DEV_BAGS))
    assert detector["test"] == list(range(test + 1, test + 9))  # its 8 test bags
    last = aism_twin.NEGATIVE_SEEDS[-1]
    calibration = [
        *aism_twin.NEGATIVE_SEEDS,
        *range(last + 1, last + 1 + aism_twin.CALIBRATION_BAGS),
    ]
    assert detector["development_threat_free"] == calibration
    for name in ("dev", "test"):
        seeds = active_twin.SPLITS[name]
        key = "development" if name == "dev" else "test"
        assert threshold[key] == list(range(seeds[kind] + 1, seeds[kind] + 11))  # 10 bags
        assert threshold[f"{key}_threat_free"] == list(range(seeds[None] + 1, seeds[None] + 6))
