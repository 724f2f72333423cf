"""`paper_repro/threat_realism.py`: its outline, mask, attenuation and distance statistics
against closed forms and independent computations, and a small run (two blades, two crops
per set) that writes only its report and a figure of twin renders."""

import json
import math

import numpy as np
import pytest
from scipy.spatial.distance import jensenshannon


def _square(side, pad=20):
    mask = np.zeros((side + 2 * pad, side + 2 * pad), bool)
    mask[pad : pad + side, pad : pad + side] = True
    return mask


def test_outline_of_shapes_against_closed_forms(threat_realism):
    side = 120
    square = threat_realism.outline(_square(side))
    assert square["isoperimetric"] == pytest.approx(4 / math.pi, rel=1e-9)
    assert square["solidity"] == pytest.approx(1.0, rel=1e-9)
    assert square["holes"] == 0
    # an L: a square less a quarter; its hull cuts the notch's corner: 4a^2 - a^2 / 2
    a = 60
    ell = _square(2 * a)
    ell[20 : 20 + a, 20 + a : 20 + 2 * a] = False
    out = threat_realism.outline(ell)
    assert out["solidity"] == pytest.approx(3 * a * a / (4 * a * a - a * a / 2), rel=0.04)
    # holes: two counted, one below 0.5% of the area not
    holed = _square(side)
    holed[40:60, 40:60] = False
    holed[80:100, 90:110] = False
    holed[120:123, 120:123] = False
    assert threat_realism.outline(holed)["holes"] == 2
    yy, xx = np.mgrid[:200, :200]
    disc = (xx - 100) ** 2 + (yy - 100) ** 2 <= 70**2
    assert 1.0 < threat_realism.outline(disc)["isoperimetric"] < 1.2  # 8-connected contour


def test_masks_and_attenuation_of_a_synthetic_crop(threat_realism):
    crop = np.full((200, 260), 230, np.uint8)
    crop[40:160, 30:120] = 20  # near-opaque: attenuation log(230 / 20) = 2.44
    crop[60:140, 160:230] = 150  # a lighter object: log(230 / 150) = 0.43
    opaque = threat_realism.object_mask(crop, "opaque")
    assert opaque[50:150, 40:110].all() and not opaque[:, 140:].any()
    isolated = threat_realism.object_mask(crop, "isolated")
    assert isolated[50:150, 40:110].all() and isolated[70:130, 170:220].all()
    assert not isolated[:30].any() and not isolated[:, 245:].any()
    s = threat_realism.image_statistics(crop, "opaque", mm_per_pixel=0.5)
    assert s["attenuation_median"] == pytest.approx(math.log(230 / 20), abs=1e-9)
    assert s["opaque_share"] == pytest.approx(1.0)
    assert s["area_mm2"] == pytest.approx(s["area_px"] * 0.25)
    # the blurred edge crosses the opaque level within a pixel inside the object
    assert 118 * 88 <= s["area_px"] <= 120 * 90
    assert s["holes"] == 0 and s["solidity"] > 0.97
    assert threat_realism.image_statistics(np.full((64, 64), 230, np.uint8), "opaque") is None
    with pytest.raises(ValueError, match="rule"):
        threat_realism.object_mask(crop, "dark")


def test_distances_against_independent_computations(threat_realism):
    rng = np.random.default_rng(3)
    p, q = rng.random(12), rng.random(12)
    js = threat_realism.js_divergence(p, q)
    assert js == pytest.approx(jensenshannon(p, q, base=2) ** 2, rel=1e-9)
    assert threat_realism.js_divergence(p, p) == pytest.approx(0.0, abs=1e-12)
    assert threat_realism.js_divergence([1, 0], [0, 1]) == pytest.approx(1.0)
    descriptors = rng.normal(size=(300, 8))
    centres = rng.normal(size=(5, 8))
    brute = np.array([np.argmin([np.sum((d - c) ** 2) for c in centres]) for d in descriptors])
    np.testing.assert_array_equal(
        threat_realism.word_histogram(descriptors, centres), np.bincount(brute, minlength=5)
    )


def test_small_run_writes_its_report_and_twin_figure_only(threat_realism, gdxray_root, tmp_path):
    out = tmp_path / "results"
    args = ["--small", "--members", "2", "--crops", "2", "--threat", "razor_blade"]
    assert threat_realism.main([*args, "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "threat_realism_members_small.png",
        "threat_realism_small.json",
        "threat_realism_small.md",
    ]
    report = json.loads((out / "threat_realism_small.json").read_text())
    assert report["gdxray"] and "xraylib" in report["package_versions"]
    r = report["threats"]["razor_blade"]
    assert r["sets"]["B0051"]["images"] == 2
    assert r["sets"]["twin family (isolated)"]["images"] == 2
    for row in r["comparisons"]:
        twin, real = r["sets"][row["twin"]], r["sets"][row["real"]]
        for name, st in row["statistics"].items():
            if name in threat_realism.SCALARS and st["ratio"] is not None:
                assert st["ratio"] == pytest.approx(twin[name]["median"] / real[name]["median"])
    assert 0.0 <= r["codebook"]["split_half"] <= 1.0
    # a blade seen edge-on keeps a sliver of its face-on area
    assert 0.0 < r["edge_on"]["family"]["median"]["median"] < 0.1
