"""The compositing of GDXray crops into bags (`paper_repro/aism_gdxray.py`), on synthetic
images: the pasted object's box and transmission, the visibility and avoid rules, and the
`None` that makes the caller draw again."""

import numpy as np
import pytest


def _crop():
    """A 40 x 20 object of gray 50 on a flat gray-200 background (transmission 0.25)."""
    crop = np.full((60, 80), 200, np.uint8)
    crop[20:40, 20:60] = 50
    return crop


def test_composite_box_and_transmission(aism_gdxray):
    bag = np.full((300, 400), 240, np.uint8)
    image, box = aism_gdxray.composite(bag, _crop(), 80.0, np.random.default_rng(0))
    x1, y1, x2, y2 = box
    # The object's longer side is scaled to 80 px (40 -> 80: factor 2, so 80 x 40).
    assert x2 - x1 == pytest.approx(80, abs=1)
    assert y2 - y1 == pytest.approx(40, abs=1)
    # Inside: the bag's gray times the object's transmission 50 / 200.
    inner = image[int(y1) + 3 : int(y2) - 3, int(x1) + 3 : int(x2) - 3]
    np.testing.assert_array_equal(inner, round(240 * 0.25))
    # Outside the box (and its margin of a few pixels) the bag is unchanged.
    outside = np.ones(bag.shape, bool)
    outside[int(y1) - 4 : int(y2) + 4, int(x1) - 4 : int(x2) + 4] = False
    np.testing.assert_array_equal(image[outside], bag[outside])


def test_composite_keeps_clear_of_avoid_and_opaque_parts(aism_gdxray):
    bag = np.full((300, 400), 240, np.uint8)
    bag[:, 250:] = 30  # opaque on the right
    avoid = np.array([[0.0, 0.0, 120.0, 300.0]])  # the left part holds a don't-care object
    for seed in range(10):
        _, box = aism_gdxray.composite(bag, _crop(), 80.0, np.random.default_rng(seed), avoid)
        # The crop (object and background) is clear of the avoid box, and at least half of
        # the 80 px wide object lies on the bright part left of 250 (median gray > 90).
        assert box[0] >= 120.0
        assert box[2] < 250.0 + 40.0


def test_composite_without_a_place_returns_none(aism_gdxray):
    dark = np.full((300, 400), 30, np.uint8)
    assert aism_gdxray.composite(dark, _crop(), 80.0, np.random.default_rng(0)) is None
    bright = np.full((300, 400), 240, np.uint8)
    everywhere = np.array([[0.0, 0.0, 400.0, 300.0]])
    assert (
        aism_gdxray.composite(bright, _crop(), 80.0, np.random.default_rng(0), everywhere) is None
    )


def test_composite_crop_larger_than_bag(aism_gdxray):
    with pytest.raises(ValueError, match="crop larger than bag"):
        aism_gdxray.composite(
            np.full((50, 50), 240, np.uint8), _crop(), 80.0, np.random.default_rng(0)
        )
