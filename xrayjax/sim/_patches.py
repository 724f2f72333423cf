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


@functools.cache
def _scenes(root: str):
    """Detail attenuation of each scene (display units) and the pixels a patch may cover."""
    import cv2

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
            # remove the slowly varying bag fabric and clothes: keep items and folds
            smooth = cv2.GaussianBlur(atten.astype(np.float32), (0, 0), 12.0).astype(float)
            detail = np.clip(atten - np.minimum(smooth, atten), 0.0, None)
            # soften the 8 x 8 block artefacts of the stored images
            detail = cv2.GaussianBlur(detail.astype(np.float32), (0, 0), 0.7).astype(float)
            allowed = bag_mask(image)
            for box in truth.get(k, np.zeros((0, 4))):
                x1, y1, x2, y2 = (int(round(v)) for v in box)
                allowed[
                    max(0, y1 - _MARGIN) : y2 + _MARGIN + 1, max(0, x1 - _MARGIN) : x2 + _MARGIN + 1
                ] = False
            out.append((series, detail, allowed))
    return tuple(out)


def gdxray_patches(root: str | pathlib.Path, rng: np.random.Generator, n: int) -> list:
    """`n` clutter textures (display-unit attenuation, `(96, 128)`) from real baggage scenes.

    Patches lie inside the bag region of GDXray scenes with ground truth, at least 24 px
    away from the threat's box, and hold structure (items, zips, cables, folds); the smooth
    part of the bag's attenuation is removed first (a Gaussian of 12 px).

    **Returns:** a list of `(96, 128)` arrays (empty when no scene is found).
    """
    scenes = _scenes(str(root))
    if not scenes:
        return []
    rows, cols = _PATCH
    patches = []
    for _ in range(50 * n):
        if len(patches) == n:
            break
        _, detail, allowed = scenes[rng.integers(len(scenes))]
        h, w = detail.shape
        if h <= rows or w <= cols:
            continue
        y, x = rng.integers(0, h - rows), rng.integers(0, w - cols)
        if not allowed[y : y + rows, x : x + cols].all():
            continue
        patch = detail[y : y + rows, x : x + cols]
        if np.mean(patch > 0.15) < 0.04:  # nearly empty
            continue
        if rng.random() < 0.5:
            patch = patch[:, ::-1]
        patches.append(np.ascontiguousarray(patch))
    return patches
