"""Marker detection on synthetic images with known sub-pixel centres."""

import numpy as np
import pytest
from jaxtyping import TypeCheckError
from test_calibration_scenes import render_blobs

from xrayjax.calibration import detect_markers, noise_sigma

BAD_SHAPE = (ValueError, TypeCheckError)
SHAPE = (240, 320)


def random_centres(n, seed, margin=12, separation=14):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        c = rng.uniform([margin, margin], [SHAPE[1] - margin, SHAPE[0] - margin])
        if all(np.linalg.norm(c - o) >= separation for o in out):
            out.append(c)
    return np.array(out)


def nearest(found, truth):
    d = np.linalg.norm(found[:, None] - truth[None], axis=-1)
    return d.min(axis=0), d.argmin(axis=0)


@pytest.mark.parametrize("polarity", ["dark", "bright"])
def test_detects_all_blobs_with_subpixel_centres(polarity):
    truth = random_centres(40, seed=1)
    image = render_blobs(SHAPE, truth, polarity=polarity, noise=0.01, seed=2)
    centres, quality = detect_markers(image, polarity)
    assert centres.shape == (40, 2) and quality.shape == (40,)
    dist, _ = nearest(centres, truth)
    assert np.sqrt(np.mean(dist**2)) < 0.05
    assert dist.max() < 0.15
    assert np.all(np.diff(centres[:, 1]) >= 0)  # sorted by row
    assert (quality > 10).all()


def test_uint8_image_and_gaussian_blurred_disks():
    truth = random_centres(25, seed=3, separation=20)
    yy, xx = np.mgrid[: SHAPE[0], : SHAPE[1]]
    image = np.full(SHAPE, 200.0)
    for cx, cy in truth:
        # 4x4 supersampled disk of radius 4 px, 100 grey levels darker
        sub = np.zeros(SHAPE)
        for dy in (-0.375, -0.125, 0.125, 0.375):
            for dx in (-0.375, -0.125, 0.125, 0.375):
                sub += ((xx + dx - cx) ** 2 + (yy + dy - cy) ** 2 <= 16.0) / 16.0
        image -= 100.0 * sub
    rng = np.random.default_rng(4)
    image = np.clip(np.round(image + rng.normal(0, 2.0, SHAPE)), 0, 255).astype(np.uint8)
    centres, _ = detect_markers(image, "dark")
    dist, _ = nearest(centres, truth)
    assert len(centres) == 25
    assert np.sqrt(np.mean(dist**2)) < 0.08


def test_contrast_area_and_border_filters():
    strong = random_centres(12, seed=5, margin=20, separation=24)
    faint = strong[:6] + [10.0, 0.0]
    image = render_blobs(SHAPE, strong[6:], contrast=0.5, noise=0.005, seed=6)
    image += render_blobs(SHAPE, strong[:6] + [0.0, 0.0], contrast=0.04, noise=0.0, background=0.0)
    centres, quality = detect_markers(image, "dark", min_contrast=0.1)
    assert len(centres) == 6
    assert nearest(centres, strong[6:])[0].max() < 0.2
    # with a low contrast limit the faint ones come back, with a lower quality
    centres_all, quality_all = detect_markers(image, "dark", min_contrast=0.02)
    assert len(centres_all) == 12
    d_faint, idx = nearest(centres_all, strong[:6])
    assert d_faint.max() < 0.5
    assert quality_all[idx].max() < quality.min()
    del faint
    # area: a large disk is rejected by max_area, kept with a larger one
    yy, xx = np.mgrid[: SHAPE[0], : SHAPE[1]]
    big = np.where((xx - 160.3) ** 2 + (yy - 120.6) ** 2 < 20.0**2, 0.3, 0.9)
    assert len(detect_markers(big, "dark", max_area=500.0)[0]) == 0
    found, _ = detect_markers(big, "dark", max_area=2000.0)
    np.testing.assert_allclose(found, [[160.3, 120.6]], atol=0.1)
    # border: a blob cut by the image border
    edge = render_blobs(SHAPE, np.array([[1.0, 100.0], [150.0, 100.0]]), noise=0.0)
    assert len(detect_markers(edge, "dark")[0]) == 1
    assert len(detect_markers(edge, "dark", exclude_border=False)[0]) == 2
    # elongation: a line segment is not a marker
    line = np.full(SHAPE, 0.9)
    line[100:103, 100:130] = 0.3
    assert len(detect_markers(line, "dark")[0]) == 0


def test_blank_image_and_noise_sigma():
    rng = np.random.default_rng(7)
    assert detect_markers(np.full(SHAPE, 0.5), "dark")[0].shape == (0, 2)
    noise = rng.normal(0.0, 0.02, SHAPE)
    assert noise_sigma(noise) == pytest.approx(0.02, rel=0.05)
    assert len(detect_markers(0.5 + noise, "dark")[0]) == 0


def test_detect_errors():
    image = render_blobs(SHAPE, random_centres(3, seed=8))
    with pytest.raises(BAD_SHAPE, match="polarity"):
        detect_markers(image, "grey")
    with pytest.raises(BAD_SHAPE, match=r"image: expected a 2D|parameter 'image'"):
        detect_markers(np.zeros((4, 8, 8)))
    bad = image.copy()
    bad[3, 3] = np.nan
    with pytest.raises(ValueError, match="image: must be finite"):
        detect_markers(bad)
    with pytest.raises(ValueError, match="min_area"):
        detect_markers(image, min_area=50.0, max_area=10.0)
    with pytest.raises(ValueError, match="min_contrast"):
        detect_markers(image, min_contrast=0.0)
