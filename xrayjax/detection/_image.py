"""Image input: conversion to 8-bit gray and the fixed working pixel scale."""

from typing import Any

import cv2
import numpy as np


def to_gray8(image: Any, name: str = "image") -> np.ndarray:
    """Convert an image to a 2-D uint8 array, the input SIFT works on.

    Accepted: 2-D gray or `(H, W, 3|4)` colour (RGB order assumed, converted to gray);
    uint8 as is, uint16 divided by 257 (full range kept), bool to 0/255, floating point
    with values in [0, 1] (an X-ray transmission image) times 255.

    **Arguments:**

    - `image`: array-like image.
    - `name`: the argument name used in error messages.

    **Returns:**

    The `(H, W)` uint8 image.
    """
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] in (3, 4):
        dtype = img.dtype
        gray = img[:, :, :3].astype(np.float64) @ np.array([0.299, 0.587, 0.114])
        img = (
            gray.astype(dtype)
            if np.issubdtype(dtype, np.floating)
            else np.round(gray).astype(dtype)
        )
    if img.ndim != 2:
        raise ValueError(
            f"{name}: expected a 2-D gray or (H, W, 3) colour image, got shape {img.shape}"
        )
    if img.shape[0] == 0 or img.shape[1] == 0:
        raise ValueError(f"{name}: the image is empty (shape {img.shape})")
    if img.dtype == np.uint8:
        return img
    if img.dtype == np.bool_:
        return img.astype(np.uint8) * 255
    if img.dtype == np.uint16:
        return ((img.astype(np.uint32) + 128) // 257).astype(np.uint8)
    if np.issubdtype(img.dtype, np.floating):
        if not np.all(np.isfinite(img)):
            raise ValueError(f"{name}: the image contains non-finite values")
        lo, hi = float(img.min()), float(img.max())
        if lo < 0.0 or hi > 1.0:
            raise ValueError(
                f"{name}: floating-point images must hold values in [0, 1], got [{lo:g}, {hi:g}]"
            )
        return np.round(img * 255.0).astype(np.uint8)
    raise ValueError(
        f"{name}: unsupported dtype {img.dtype} (expected uint8, uint16, bool or float)"
    )


def optical_density8(image: Any) -> np.ndarray:
    """The optical density `-ln((g + 1) / 256)` of the 8-bit gray image `g` (`to_gray8`),
    rescaled to 8 bits: 0 for the open beam (gray 255), 255 for gray 0.

    Attenuations add along a ray, so in optical density an object lying over clutter is
    the clutter plus the object: its edges keep their contrast, where in gray levels they
    are scaled down by the clutter's transmission.
    """
    gray = to_gray8(image).astype(np.float64)
    density = -np.log((gray + 1.0) / 256.0)
    return np.round(density * (255.0 / np.log(256.0))).astype(np.uint8)


def shrink_to(image: np.ndarray, max_side: int | None) -> tuple[np.ndarray, float]:
    """Shrink `image` so that its longer side is at most `max_side` pixels (never enlarged).

    **Returns:**

    `(resized, factor)` with `factor` = new pixels per original pixel (1.0 when unchanged).
    """
    if max_side is None:
        return image, 1.0
    h, w = image.shape[:2]
    factor = min(1.0, float(max_side) / max(h, w))
    if factor >= 1.0:
        return image, 1.0
    size = (max(1, round(w * factor)), max(1, round(h * factor)))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA), factor


def working_image(
    image: np.ndarray, max_side: int | None, upscale: float = 1.0, name: str = "upscale"
) -> tuple[np.ndarray, float]:
    """The image at the detector's working pixel scale: shrunk by `shrink_to(image,
    max_side)`, then enlarged by `upscale` (>= 1, bicubic; 1: not at all).

    **Returns:**

    `(resized, factor)` with `factor` = working pixels per original pixel. A bad `upscale`
    is reported under `name`.
    """
    if not (np.isfinite(upscale) and upscale >= 1.0):
        raise ValueError(f"{name}: expected a finite factor >= 1, got {upscale}")
    small, factor = shrink_to(image, max_side)
    if upscale == 1.0:
        return small, factor
    h, w = small.shape[:2]
    size = (max(1, round(w * upscale)), max(1, round(h * upscale)))
    big = cv2.resize(small, size, interpolation=cv2.INTER_CUBIC)
    return big, factor * size[0] / w


def crop_around(image: np.ndarray, box: Any, margin: float = 0.2) -> np.ndarray:
    """The part of `image` inside `box` `(x1, y1, x2, y2)` grown by `margin` of the box's
    size plus 4 pixels on each side, clipped to the image (a training crop around an object).
    """
    box = np.asarray(box, float).reshape(-1)
    if box.shape != (4,) or not np.all(np.isfinite(box)) or box[2] < box[0] or box[3] < box[1]:
        raise ValueError(
            f"box: expected finite (x1, y1, x2, y2) with x1 <= x2, y1 <= y2, got {box}"
        )
    if not margin >= 0:
        raise ValueError(f"margin: expected >= 0, got {margin}")
    x1, y1, x2, y2 = box
    mw, mh = margin * (x2 - x1) + 4, margin * (y2 - y1) + 4
    h, w = image.shape[:2]
    r0, r1 = int(max(y1 - mh, 0)), int(min(y2 + mh + 1, h))
    c0, c1 = int(max(x1 - mw, 0)), int(min(x2 + mw + 1, w))
    if r1 <= r0 or c1 <= c0:
        raise ValueError(f"box: {box.tolist()} lies outside the {h} x {w} image")
    return image[r0:r1, c0:c1]
