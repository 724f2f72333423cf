"""Detection of calibration markers (dark balls, bright holes) in X-ray images."""

from typing import Literal

import cv2
import numpy as np
from jaxtyping import Float
from numpy.typing import ArrayLike

Polarity = Literal["dark", "bright"]


def _as_image(image: ArrayLike) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[-1] in (3, 4):
        # identical-channel RGB(A) re-encodes of gray images: take the mean of the colour channels
        image = image[..., :3].mean(axis=-1)
    if image.ndim != 2:
        raise ValueError(f"image: expected a 2D gray image (H, W), got shape {image.shape}")
    if image.shape[0] < 3 or image.shape[1] < 3:
        raise ValueError(f"image: too small, got shape {image.shape}")
    if not (np.issubdtype(image.dtype, np.number) or image.dtype == bool):
        raise ValueError(f"image: expected a numeric array, got dtype {image.dtype}")
    image = image.astype(np.float64)
    if not np.all(np.isfinite(image)):
        raise ValueError("image: must be finite (got NaN or inf)")
    return image


def noise_sigma(image: Float[ArrayLike, "h w"]) -> float:
    """Robust estimate of the standard deviation of white pixel noise: the median absolute
    deviation of horizontal pixel differences, scaled by `1.4826 / sqrt(2)`.
    """
    d = np.diff(np.asarray(image, dtype=np.float64), axis=1).ravel()
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def detect_markers(
    image: Float[ArrayLike, "h w"],
    polarity: Polarity = "dark",
    *,
    min_area: float = 4.0,
    max_area: float = 2000.0,
    min_contrast: float = 0.05,
    threshold: float | None = None,
    max_elongation: float = 2.0,
    exclude_border: bool = True,
    background_size: int | None = None,
) -> tuple[Float[np.ndarray, "n 2"], Float[np.ndarray, " n"]]:
    """Sub-pixel centres of round calibration markers: dark balls (`polarity="dark"`) or
    bright holes of a plate (`"bright"`).

    Intensities are first scaled to the image's range (its 0.1 and 99.9 percentiles map to 0
    and 1), so contrasts are fractions of that range. A morphological opening with a disk
    larger than the largest marker estimates the background; the contrast map (signal minus
    background) is segmented at `threshold`, and its connected components are kept when
    their area lies in `[min_area, max_area]` pixels, their peak contrast is at least
    `min_contrast`, their elongation (major over minor axis of the second moments) is at
    most `max_elongation` and (with `exclude_border`) they do not touch the image border.
    The centre is the contrast-weighted centroid over the component grown by two pixels,
    after subtracting the contrast level of a surrounding ring.

    **Arguments:**

    - `image`: `(H, W)` gray image (any numeric dtype).
    - `polarity`: `"dark"` markers on a brighter background, or `"bright"` ones.
    - `min_area`, `max_area`: accepted segmented area, pixels.
    - `min_contrast`: least peak contrast, as a fraction of the intensity range.
    - `threshold`: segmentation level of the contrast map; default
      `max(min_contrast / 2, 4 sigma)`, sigma the noise level (`noise_sigma`).
    - `max_elongation`: largest accepted ratio of the principal axes.
    - `exclude_border`: drop components touching the image border (their centroids are cut).
    - `background_size`: diameter of the opening disk, pixels; default 1.5 times the diameter
      of a disk of `max_area` plus 3.

    **Returns:** `(centres, quality)`: `(n, 2)` centres `(x, y)` = (column, row) in pixels,
    with the centre of pixel `[r, c]` at `(c, r)`, sorted by row then column; and `(n,)`
    qualities, the peak contrast over the noise level (a signal-to-noise ratio).
    """
    if polarity not in ("dark", "bright"):
        raise ValueError(f"polarity: expected 'dark' or 'bright', got {polarity!r}")
    if not 0 < min_area <= max_area:
        raise ValueError(
            f"min_area, max_area: expected 0 < min_area <= max_area, got {min_area}, {max_area}"
        )
    if not min_contrast > 0:
        raise ValueError(f"min_contrast: expected > 0, got {min_contrast}")
    if not max_elongation >= 1:
        raise ValueError(f"max_elongation: expected >= 1, got {max_elongation}")
    image_in = image
    image = _as_image(image)
    lo, hi = np.percentile(image, [0.1, 99.9])
    if hi <= lo:
        return np.zeros((0, 2)), np.zeros(0)
    signal = (image - lo) / (hi - lo)
    if polarity == "dark":
        signal = 1.0 - signal
    if background_size is None:
        background_size = int(np.ceil(1.5 * 2.0 * np.sqrt(max_area / np.pi))) + 3
    background_size = int(background_size) | 1
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (background_size, background_size))
    smooth = cv2.GaussianBlur(signal.astype(np.float32), (0, 0), 1.0)
    background = cv2.morphologyEx(smooth, cv2.MORPH_OPEN, disk, borderType=cv2.BORDER_REFLECT)
    contrast = signal - background.astype(np.float64)
    contrast_smooth = smooth.astype(np.float64) - background.astype(np.float64)
    # 8-bit images of smooth scenes can have a zero difference MAD: floor sigma at the
    # quantisation noise of one grey level (1/sqrt(12) of a step).
    step = 1.0 / (hi - lo) if np.issubdtype(np.asarray(image_in).dtype, np.integer) else 1e-6
    sigma = max(noise_sigma(signal), step / np.sqrt(12.0))
    if threshold is None:
        threshold = max(0.5 * min_contrast, 4.0 * sigma)
    mask = (contrast_smooth > threshold).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    h, w = image.shape
    grow = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    ring_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
    centres, quality = [], []
    for k in range(1, count):
        x0, y0, bw, bh, area = stats[k]
        if not min_area <= area <= max_area:
            continue
        if exclude_border and (x0 == 0 or y0 == 0 or x0 + bw == w or y0 + bh == h):
            continue
        m = 6
        xa, ya = max(x0 - m, 0), max(y0 - m, 0)
        xb, yb = min(x0 + bw + m, w), min(y0 + bh + m, h)
        component = (labels[ya:yb, xa:xb] == k).astype(np.uint8)
        patch = contrast[ya:yb, xa:xb]
        peak = float(contrast_smooth[ya:yb, xa:xb][component > 0].max())
        if peak < min_contrast:
            continue
        rows, cols = np.nonzero(component)
        cov = np.cov(np.stack([cols, rows]).astype(np.float64)) if area > 1 else np.eye(2)
        evals = np.linalg.eigvalsh(np.atleast_2d(cov))
        if evals[0] <= 0 or np.sqrt(evals[-1] / evals[0]) > max_elongation:
            continue
        region = cv2.dilate(component, grow) > 0
        ring = (cv2.dilate(component, ring_kernel) > 0) & ~region
        # pixels of other markers must not enter the ring or the region
        other = (labels[ya:yb, xa:xb] != k) & (labels[ya:yb, xa:xb] != 0)
        region &= ~other
        ring &= ~(cv2.dilate(other.astype(np.uint8), grow) > 0)
        level = float(np.median(patch[ring])) if ring.any() else 0.0
        weights = np.where(region, np.maximum(patch - level, 0.0), 0.0)
        total = weights.sum()
        if not total > 0:
            continue
        yy, xx = np.mgrid[ya:yb, xa:xb]
        centres.append([(weights * xx).sum() / total, (weights * yy).sum() / total])
        quality.append(peak / sigma)
    if not centres:
        return np.zeros((0, 2)), np.zeros(0)
    centres = np.asarray(centres)
    quality = np.asarray(quality)
    order = np.lexsort((centres[:, 0], centres[:, 1]))
    return centres[order], quality[order]
