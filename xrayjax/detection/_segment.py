"""Segmentation of a training object from its crop's flat background."""

from typing import Any

import cv2
import numpy as np

from ._image import to_gray8


def background_level(gray: np.ndarray) -> float:
    """Median gray value of the crop's outer ring (two pixels wide)."""
    ring = np.concatenate(
        [gray[:2].ravel(), gray[-2:].ravel(), gray[:, :2].ravel(), gray[:, -2:].ravel()]
    )
    return float(np.median(ring))


def flat_background(gray: np.ndarray, valid: np.ndarray | None = None) -> bool:
    """Whether a crop's outer ring (two pixels wide, the `valid` pixels of it) is flat: at
    least 90% of it within 20 gray levels of its median (`gray` blurred or not)."""
    valid = np.ones(gray.shape, bool) if valid is None else valid
    rings = [(gray[:2], valid[:2]), (gray[-2:], valid[-2:])]
    rings += [(gray[:, :2], valid[:, :2]), (gray[:, -2:], valid[:, -2:])]
    ring = np.concatenate([g[v] for g, v in rings]).astype(np.float64)
    return ring.size > 0 and bool(np.mean(np.abs(ring - np.median(ring)) < 20) >= 0.9)


def object_transmission(gray: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Transmission of a crop's object, for X-ray compositing: gray / the crop's
    background level, clipped to [0, 1], and 1 away from the object (beyond a 3-pixel
    margin around `mask`), where the crop is background."""
    t = np.clip(gray.astype(np.float64) / max(background_level(gray), 1.0), 0.0, 1.0)
    near = cv2.dilate(np.asarray(mask).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    return np.where(near, t, 1.0)


def segment_object(crop: Any, min_fraction: float = 0.15) -> np.ndarray:
    """Mask of the object in a training crop: the dark object against a bright background.

    Threat objects absorb strongly, so the object is the set of pixels darker than a
    threshold halfway (Otsu) between the darkest pixels and the crop's bright background;
    of the dark connected components the largest is kept together with every one at least
    `min_fraction` of its area (a gun may fall apart into barrel and grip). Pixels at or
    near 0 that touch the crop border (the area outside the detector, seen in some GDXray
    crops) are not object. Holes are filled. When the crop's outer ring is not flat (the
    crop was cut tightly from clutter, as in GDXray's B0079 and B0081), the object is
    taken to fill the crop: the mask is the whole crop less the area outside the detector.

    **Arguments:**

    - `crop`: the training crop (any input `to_gray8` accepts).
    - `min_fraction`: smallest area of a further component, relative to the largest.

    **Returns:**

    `(H, W)` bool mask; all True when no dark object stands out (a crop that is all object).
    """
    gray = to_gray8(crop, "crop")
    blur = cv2.GaussianBlur(gray, (5, 5), 0)
    dark_level = float(np.percentile(blur, 1))
    light_level = float(np.percentile(blur, 99))
    if light_level - dark_level < 20:
        return np.ones(gray.shape, bool)
    # The area outside the detector: saturated black regions touching the border.
    outside = blur <= 3
    if outside.any():
        n, lab = cv2.connectedComponents(outside.astype(np.uint8), connectivity=8)
        border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
        border = border[border > 0]
        outside = np.isin(lab, border)
        outside = cv2.dilate(outside.astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
    valid = ~outside
    if not flat_background(blur, valid):
        return valid
    values = blur[valid]
    if values.size < 16:
        return np.ones(gray.shape, bool)
    otsu, _ = cv2.threshold(values.reshape(1, -1), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    threshold = min(float(otsu), dark_level + 0.5 * (background_level(blur) - dark_level))
    dark = (blur < threshold) & valid
    k = max(3, int(0.01 * max(gray.shape)) | 1)
    dark = cv2.morphologyEx(dark.astype(np.uint8), cv2.MORPH_OPEN, np.ones((k, k), np.uint8))
    n, lab, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
    if n <= 1:
        return np.ones(gray.shape, bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = 1 + np.nonzero(areas >= min_fraction * areas.max())[0]
    mask = np.isin(lab, keep).astype(np.uint8)
    # Fill holes: everything not reachable from the border through background.
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    filled = np.zeros_like(mask)
    cv2.drawContours(filled, contours, -1, 1, thickness=cv2.FILLED)
    return filled > 0
