"""The twin system's detection settings: what its inspections see is `detect` with them."""

import dataclasses

import jax
import numpy as np
import pytest

from xrayjax import active, sim
from xrayjax.detection import detect


def _distinct_keypoints(d) -> list[int]:
    return [np.unique(np.asarray(d.votes.features)[s]).size for s in d.support]


@pytest.fixture(scope="module")
def razor_system():
    return active.twin_system("razor_blade", quick=True)


def test_bag_views_detect_with_the_systems_support_floor(razor_system):
    system = razor_system
    floor = system.detect_config.min_support
    assert system.detect_config.threshold == 0.0  # the inspection applies system.threshold
    bag = sim.make_bag(jax.random.key(3105), threat="razor_blade", textures="procedural")
    views = active.BagViews(system, bag, 3105)
    image, P, truth, d = views.get(170.0)
    assert image.shape == system.rig.image_shape and P.shape == (3, 4) and truth.shape == (4,)
    # Every detection an inspection sees has the floor's distinct supporting keypoints,
    # counted from its votes; without the floor, weaker modes are there.
    assert d.boxes.shape[0] and min(_distinct_keypoints(d)) >= floor
    np.testing.assert_array_equal(d.distinct_support(), _distinct_keypoints(d))
    free = detect(system.model, image, dataclasses.replace(system.detect_config, min_support=1))
    assert min(_distinct_keypoints(free)) < floor
    # The detections are those of `detect` with the system's settings, and cached per angle.
    again = detect(system.model, image, system.detect_config)
    np.testing.assert_allclose(d.boxes, again.boxes)
    np.testing.assert_allclose(d.scores, again.scores)
    assert views.get(170.0 + 360.0)[3] is d and views.angles == [170.0]


def test_twin_system_trains_and_detects_with_its_recipe(razor_system):
    recipe = active.twin_recipe("razor_blade", quick=True)
    assert razor_system.model.config == recipe.train
    assert razor_system.detect_config == recipe.detect
    assert razor_system.references.library.max_distance == recipe.pose_max_distance


def test_quick_recipe_trains_less_and_detects_the_same():
    for kind in sim.THREATS:
        full, quick = active.twin_recipe(kind), active.twin_recipe(kind, quick=True)
        assert quick.detect == full.detect
        assert full.train_poses[: len(quick.train_poses)] == quick.train_poses
        assert len(quick.train.rotations) < len(full.train.rotations)
        assert quick.train.codebook_size < full.train.codebook_size
        assert quick.clutter_seeds == quick.negative_seeds == ()
        assert full.clutter_seeds and full.negative_seeds


def test_twin_recipe_rejects_an_unknown_threat():
    with pytest.raises(ValueError, match="kind: expected one of"):
        active.twin_recipe("knife")
