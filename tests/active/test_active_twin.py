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
    free = detect(system.model, image, dataclasses.replace(system.detect_config, min_support=1))
    assert min(_distinct_keypoints(free)) < floor
    # The detections are those of `detect` with the system's settings, and cached per angle.
    again = detect(system.model, image, system.detect_config)
    np.testing.assert_allclose(d.boxes, again.boxes)
    np.testing.assert_allclose(d.scores, again.scores)
    assert views.get(170.0 + 360.0)[3] is d and views.angles == [170.0]
