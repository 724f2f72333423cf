"""Training views over clutter (`TrainConfig.clutter_copies`): the superposition against its
closed form, the views it adds, and what it changes for an object seen over clutter."""

from dataclasses import replace

import numpy as np
import pytest
from test_detection_aism import textured_object
from test_detection_threshold import blobs

from xrayjax.detection import (
    DetectConfig,
    TrainConfig,
    match_codebook,
    object_transmission,
    over_clutter,
    train_aism,
)


def clutter(seed, shape=(420, 520), n=260):
    """A bag-like clutter image: many overlapping dark and bright blobs and bars."""
    return blobs(seed, shape, n)


def test_over_clutter_is_the_product_of_transmissions():
    view = np.full((60, 80), 200, np.uint8)
    view[20:40, 30:50] = 50  # transmission 50 / 200 = 0.25
    mask = view < 100
    flat = (np.full((100, 120), 160, np.uint8), np.ones((100, 120), bool))
    got = over_clutter(object_transmission(view, mask), mask, [flat], np.random.default_rng(0))
    want = np.full(view.shape, 160, np.uint8)
    want[20:40, 30:50] = 40  # 160 x 0.25
    np.testing.assert_array_equal(got, want)
    # A patch is taken from the clutter at a random place: on a ramp, the product with the
    # view's transmission is the ramp's patch times it.
    ramp = np.tile(np.arange(120, dtype=np.uint8)[None, :] + 100, (100, 1))
    got = over_clutter(
        object_transmission(view, mask),
        mask,
        [(ramp, np.ones(ramp.shape, bool))],
        np.random.default_rng(1),
    )
    x0 = int(got[0, 0]) - 100
    patch = ramp[:60, x0 : x0 + 80].astype(np.float64)
    t = np.where(mask, 0.25, 1.0)
    np.testing.assert_array_equal(got, np.round(patch * t).astype(np.uint8))


def test_over_clutter_needs_background_under_the_object():
    view = np.full((60, 80), 200, np.uint8)
    view[20:40, 30:50] = 50
    mask = view < 100
    gray = np.full((100, 120), 160, np.uint8)
    assert (
        over_clutter(
            object_transmission(view, mask),
            mask,
            [(gray, np.zeros(gray.shape, bool))],
            np.random.default_rng(0),
        )
        is None
    )
    # A clutter image smaller than the view is mirrored out to its size.
    small = (np.full((30, 40), 120, np.uint8), np.ones((30, 40), bool))
    got = over_clutter(object_transmission(view, mask), mask, [small], np.random.default_rng(0))
    assert got.shape == view.shape and got[0, 0] == 120 and got[30, 40] == 30


def test_clutter_copies_add_views_of_flat_crops_only():
    crop, _ = textured_object(1)
    config = TrainConfig(object_size=None, codebook_size=60, max_occurrences=8)
    negatives = [clutter(5)]
    plain = train_aism([crop], config, negatives=negatives)
    copied = train_aism([crop], replace(config, clutter_copies=2), negatives=negatives)
    assert plain.n_views == 1 and copied.n_views == 3
    # A crop cut from clutter (no flat background) is not superposed on more clutter.
    tight = clutter(6, (150, 200), 120)
    both = TrainConfig(object_size=None, codebook_size=60, max_occurrences=8, clutter_copies=2)
    assert train_aism([crop, tight], both, negatives=negatives).n_views == 3 + 1


def test_clutter_copies_let_the_object_over_clutter_match_the_codebook():
    crop, box = textured_object(1)
    negatives = [clutter(s) for s in (11, 12, 13)]
    base = TrainConfig(object_size=None, codebook_size=200, max_occurrences=16)
    plain = train_aism([crop], base, negatives=negatives)
    copied = train_aism([crop], replace(base, clutter_copies=6), negatives=negatives)
    # The object over clutter of another bag (transmissions multiply).
    scene = clutter(21).astype(np.float64)
    y0, x0 = 120, 150
    t = crop.astype(np.float64) / 225.0
    h, w = crop.shape
    scene[y0 : y0 + h, x0 : x0 + w] *= np.clip(t, 0, 1)
    scene = np.round(scene).astype(np.uint8)
    x1, y1, x2, y2 = box + np.array([x0, y0, x0, y0])
    config = DetectConfig(max_side=None)
    fractions = []
    for model in (plain, copied):
        f = model.sift(scene)
        on = (f.positions[:, 0] > x1) & (f.positions[:, 0] < x2)
        on &= (f.positions[:, 1] > y1) & (f.positions[:, 1] < y2)
        feat, _, _ = match_codebook(model, f.descriptors[on], config)
        fractions.append(np.unique(feat).size / on.sum())
    assert fractions[1] > fractions[0] + 0.2  # measured: 0.19 and 0.47


@pytest.mark.parametrize("bad", [-1, True])
def test_clutter_copies_errors(bad):
    crop, _ = textured_object(1)
    with pytest.raises(ValueError, match="TrainConfig.clutter_copies: expected an integer >= 0"):
        train_aism(
            [crop], TrainConfig(object_size=None, clutter_copies=bad), negatives=[clutter(5)]
        )
    with pytest.raises(ValueError, match="config.clutter_copies: .* no negatives"):
        train_aism([crop], TrainConfig(object_size=None, clutter_copies=2))
