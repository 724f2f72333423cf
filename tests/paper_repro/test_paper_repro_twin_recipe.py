"""`paper_repro/aism_twin.py` chooses the twin detector's settings on its development bags;
the twin system (`xrayjax.active.twin_system`, used by `active_twin.py` and `xrayjax demo`)
must train and detect with the same ones (its boxes stay the votes' mean: see its notes)."""

import dataclasses

import pytest

from xrayjax import sim
from xrayjax.active import _twin


@pytest.mark.parametrize(
    "name",
    [
        "TRAIN_POSES",
        "REFERENCE_GAMMAS",
        "TRAIN_SEEDS",
        "N_TRAIN_BAGS",
        "MIN_SUPPORT",
        "POSE_MAX_DISTANCE",
        "DETECT",
    ],
)
def test_twin_system_has_the_settings_of_aism_twin(aism_twin, name):
    assert getattr(_twin, name) == getattr(aism_twin, name)


def test_twin_system_detects_as_aism_twin_but_for_the_keypoint_box(aism_twin):
    assert _twin.NEGATIVE_SEED == aism_twin.SEEDS["negative"]
    for kind in sim.THREATS:
        single_view = aism_twin.detect_config(kind, "procedural")
        assert dataclasses.replace(single_view, keypoint_box_weight=0.0) == _twin._detect_config(
            kind
        )
