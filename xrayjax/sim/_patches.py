"""Clutter textures cut from real GDXray baggage scenes (read at run time, never stored)."""

import functools
import pathlib

import numpy as np

# Series of the subset whose scenes have ground-truth boxes (so the threat can be avoided).
SCENE_SERIES = ("B0009", "B0011", "B0014", "B0016", "B0017")
# Object-plane size of a pixel of GDXray's 612 x 452 baggage scenes (estimated, mm/px).
SCENE_MM_PER_PIXEL = 0.8
_PATCH = (96, 128)
_MARGIN = 24  # pixels kept clear around the ground-truth boxes
# The bag's own fabric and clothes under the items: the local minimum of the attenuation over
# a disc of this diameter (px, about 49 mm), smoothed; items smaller than it keep their full
# attenuation (a Gaussian background would hollow out dense items and lose their dark levels).
_BACKGROUND_PX = 61
_TAPER_PX = 16  # a patch fades to zero over this many pixels at its border


def _detail(atten: np.ndarray) -> np.ndarray:
    """Attenuation above the bag's fabric and clothes: items and folds kept whole.

    The background is the minimum of `atten` over a disc of `_BACKGROUND_PX`, smoothed by a
    Gaussian of a quarter of that; the result is softened by a Gaussian of 0.7 px (the 8 x 8
    block artefacts of the stored images).
    """
    import cv2

    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (_BACKGROUND_PX,) * 2)
    base = cv2.erode(atten.astype(np.float32), disc)
    base = cv2.GaussianBlur(base, (0, 0), _BACKGROUND_PX / 4).astype(float)
    detail = np.clip(atten - np.minimum(base, atten), 0.0, None)
    return cv2.GaussianBlur(detail.astype(np.float32), (0, 0), 0.7).astype(float)


@functools.cache
def _scenes(root: str):
    """Detail and fabric attenuation of each scene (display units), pixels a patch may cover."""
    from xrayjax.data import GDXray

    from ._realism import bag_mask

    data = GDXray(root)
    out = []
    for series in SCENE_SERIES:
        try:
            numbers = data.image_numbers(series)
            truth = data.ground_truth(series)
        except (FileNotFoundError, ValueError):
            continue
        for k in numbers:
            image = data.load_image(series, k)
            atten = -np.log(np.clip(image.astype(float), 1.0, 255.0) / 255.0)
            detail = _detail(atten)
            base = np.clip(atten - detail, 0.0, None)
            allowed = bag_mask(image)
            for box in truth.get(k, np.zeros((0, 4))):
                x1, y1, x2, y2 = (int(round(v)) for v in box)
                allowed[
                    max(0, y1 - _MARGIN) : y2 + _MARGIN + 1, max(0, x1 - _MARGIN) : x2 + _MARGIN + 1
                ] = False
            out.append((series, detail, base, allowed))
    return tuple(out)


def gdxray_patches(root: str | pathlib.Path, rng: np.random.Generator, n: int) -> list:
    """`n` clutter textures `(96, 128)` from real baggage scenes, in display units.

    Patches lie inside the bag region of GDXray scenes with ground truth, at least 24 px
    away from the threat's box, and hold structure (items, zips, cables, folds). The bag's
    fabric under the items (the local minimum of the attenuation over a 61 px disc,
    smoothed) is split off, so dense items keep their full attenuation.

    **Returns:** a list of `(detail, fabric)` pairs of `(96, 128)` arrays, `-log(g / 255)`
    of the items above the fabric and of the fabric (empty when no scene is found).
    """
    scenes = _scenes(str(root))
    if not scenes:
        return []
    rows, cols = _PATCH
    patches = []
    for _ in range(50 * n):
        if len(patches) == n:
            break
        _, detail, base, allowed = scenes[rng.integers(len(scenes))]
        h, w = detail.shape
        if h <= rows or w <= cols:
            continue
        y, x = rng.integers(0, h - rows), rng.integers(0, w - cols)
        if not allowed[y : y + rows, x : x + cols].all():
            continue
        patch = detail[y : y + rows, x : x + cols]
        if np.mean(patch > 0.15) < 0.04:  # nearly empty
            continue
        fabric = base[y : y + rows, x : x + cols]
        if rng.random() < 0.5:
            patch, fabric = patch[:, ::-1], fabric[:, ::-1]
        patches.append((patch, fabric))
    return patches


def _taper(n: int) -> np.ndarray:
    """Raised-cosine weights of `n` samples: 0 at both ends, 1 from `_TAPER_PX` inwards."""
    i = np.arange(n)
    d = np.minimum(i, n - 1 - i)
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(d / _TAPER_PX, 0.0, 1.0))
