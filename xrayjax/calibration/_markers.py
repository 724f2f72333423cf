"""Detection of calibration markers (dark balls, bright holes) in X-ray images."""

from typing import Literal

import cv2
import numpy as np
from jaxtyping import Float, Real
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


def noise_sigma(image: Real[ArrayLike, "h w"]) -> float:
    """Robust estimate of the standard deviation of white pixel noise: the median absolute
    deviation of horizontal pixel differences, scaled by `1.4826 / sqrt(2)`.
    """
    d = np.diff(np.asarray(image, dtype=np.float64), axis=1).ravel()
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def _round(rows, cols, max_elongation):
    # ratio of the principal axes of the pixel set's second moments
    if len(rows) < 2:
        return True
    evals = np.linalg.eigvalsh(np.cov(np.stack([cols, rows]).astype(np.float64)))
    return bool(evals[0] > 0 and np.sqrt(evals[-1] / evals[0]) <= max_elongation)


def _ring_background(dx, dy, values):
    # Background model fitted to the ring around a marker: a plane gives the direction u of
    # the steepest change, then `1, u, v, u^2, u^3` (v across it) is fitted by least squares,
    # once more without the outliers (a neighbour's halo). The cubic along u follows the
    # curved profile of a frame edge or a tube's limb under the marker; a plane cannot.
    # Returns a function of (dx, dy).
    A = np.stack([np.ones_like(dx), dx, dy], axis=1).astype(np.float64)
    plane, *_ = np.linalg.lstsq(A, values, rcond=None)
    theta = np.arctan2(plane[2], plane[1])
    c, s = np.cos(theta), np.sin(theta)

    def basis(x, y):
        u, v = c * x + s * y, -s * x + c * y
        return np.stack([np.ones_like(u), u, v, u**2, u**3], axis=-1)

    B = basis(dx, dy)
    keep = np.ones(len(values), dtype=bool)
    coef = np.zeros(B.shape[1])
    for _ in range(2):
        if keep.sum() < 2 * B.shape[1]:
            break
        coef, *_ = np.linalg.lstsq(B[keep], values[keep], rcond=None)
        r = values - B @ coef
        mad = np.median(np.abs(r[keep] - np.median(r[keep]))) + 1e-12
        keep = np.abs(r) <= 3.0 * 1.4826 * mad
    return lambda x, y: basis(x, y) @ coef


def _window_centroid(signal, labels, k, cols, rows, area, rounds=3):
    # Background-subtracted, intensity-weighted centroid in a circular window around the
    # marker, re-centred a few times: a window symmetric about the centre truncates the blob
    # symmetrically (no bias). The background is fitted to a surrounding ring
    # (`_ring_background`), so an intensity gradient under the marker does not pull the
    # centre. Edge pixels of the window count by their covered fraction; pixels of other
    # markers are left out.
    h, w = signal.shape
    radius = np.sqrt(area / np.pi) + 2.0
    cx, cy = cols.mean(), rows.mean()
    for _ in range(rounds):
        r_out = radius + 4.0
        xa, xb = max(int(np.floor(cx - r_out)), 0), min(int(np.ceil(cx + r_out)) + 1, w)
        ya, yb = max(int(np.floor(cy - r_out)), 0), min(int(np.ceil(cy + r_out)) + 1, h)
        yy, xx = np.mgrid[ya:yb, xa:xb]
        dist = np.hypot(xx - cx, yy - cy)
        lab = labels[ya:yb, xa:xb]
        free = (lab == 0) | (lab == k)
        patch = signal[ya:yb, xa:xb]
        ring = free & (dist > radius + 1.0) & (dist <= r_out)
        if ring.sum() >= 12:
            model = _ring_background(xx[ring] - cx, yy[ring] - cy, patch[ring])
            background = model(xx - cx, yy - cy)
        else:
            background = np.full_like(patch, np.median(patch[ring]) if ring.any() else 0.0)
        cover = np.clip(radius + 0.5 - dist, 0.0, 1.0) * free
        weights = cover * np.maximum(patch - background, 0.0)
        total = weights.sum()
        if not total > 0:
            return None
        cx, cy = (weights * xx).sum() / total, (weights * yy).sum() / total
    return [cx, cy]


def detect_markers(
    image: Real[ArrayLike, "h w *channels"],
    polarity: Polarity = "dark",
    *,
    min_area: float = 4.0,
    max_area: float = 2000.0,
    min_contrast: float = 0.05,
    threshold: float | None = None,
    max_elongation: float = 1.5,
    exclude_border: bool = True,
    background_size: int | None = None,
) -> tuple[Float[np.ndarray, "n 2"], Float[np.ndarray, " n"]]:
    """Sub-pixel centres of round calibration markers: dark balls (`polarity="dark"`) or
    bright holes of a plate (`"bright"`).

    A morphological closing (dark markers) or opening (bright ones) with a disk larger than
    the largest marker estimates the background B; the contrast is the relative deviation
    `|I - B| / B` (B floored at 5% of the image's 99.9th percentile), so it does not depend on
    the display scale: a ball that absorbs 20% of the beam has contrast 0.2 in a linear image.
    The contrast map (smoothed by a Gaussian of 1 pixel) is segmented at `threshold`; each
    connected component is split again at half its peak contrast, and these cores are kept
    when
    their area lies in `[min_area, max_area]` pixels, their peak contrast is at least
    `min_contrast`, their elongation (major over minor axis of the second moments) is at
    most `max_elongation` and (with `exclude_border`) they do not touch the image border.
    The centre is the intensity-weighted centroid in a circular window (the core's equivalent
    radius plus two pixels), re-centred three times so that the window is symmetric about the
    marker, after subtracting a background fitted (with outlier rejection) to a surrounding
    ring: a cubic along the direction of steepest change, linear across it, so that a marker
    on an intensity gradient or a frame's edge is not pulled sideways.
    Touching markers merge into one elongated core, which `max_elongation` rejects.

    **Arguments:**

    - `image`: `(H, W)` gray image (any numeric dtype).
    - `polarity`: `"dark"` markers on a brighter background, or `"bright"` ones.
    - `min_area`, `max_area`: accepted area at half the peak contrast, pixels.
    - `min_contrast`: least peak (relative) contrast.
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
    integer = np.issubdtype(np.asarray(image).dtype, np.integer)
    image = _as_image(image)
    top = float(np.percentile(image, 99.9))
    if background_size is None:
        background_size = int(np.ceil(1.5 * 2.0 * np.sqrt(max_area / np.pi))) + 3
    background_size = int(background_size) | 1
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (background_size, background_size))
    smooth = cv2.GaussianBlur(image.astype(np.float32), (0, 0), 1.0)
    # closing removes dark markers narrower than the disk, opening bright ones
    operation = cv2.MORPH_CLOSE if polarity == "dark" else cv2.MORPH_OPEN
    background = cv2.morphologyEx(smooth, operation, disk, borderType=cv2.BORDER_REFLECT)
    background = background.astype(np.float64)
    scale = np.maximum(background, 0.05 * top) if top > 0 else np.ones_like(background)
    sign = -1.0 if polarity == "dark" else 1.0
    contrast_smooth = sign * (smooth.astype(np.float64) - background) / scale
    # 8-bit images of smooth scenes can have a zero difference MAD: floor sigma at the
    # quantisation noise of one grey level (1/sqrt(12) of a step).
    typical = float(np.median(scale))
    floor = (1.0 if integer else 1e-6 * max(top, 1e-12)) / np.sqrt(12.0)
    sigma = max(noise_sigma(image), floor) / typical
    if threshold is None:
        threshold = max(0.5 * min_contrast, 4.0 * sigma)
    mask = (contrast_smooth > threshold).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    h, w = image.shape
    # Each component is re-segmented at half its peak contrast: the cores are the markers (a
    # marker touching a neighbour through the low threshold comes apart). A core that is not
    # round (a marker on a dark band, two touching markers) is split again at a higher level
    # of its own peak, up to 90%, before it is given up.
    cores = np.zeros((h, w), dtype=np.int32)
    peaks = []
    for k in range(1, count):
        x0, y0, bw, bh, _ = stats[k]
        values = contrast_smooth[y0 : y0 + bh, x0 : x0 + bw]
        pending = [(labels[y0 : y0 + bh, x0 : x0 + bw] == k, 0.5)]
        while pending:
            region, level = pending.pop()
            peak = float(values[region].max())
            if peak < min_contrast:
                continue
            n_core, core_labels = cv2.connectedComponents(
                (region & (values > level * peak)).astype(np.uint8), connectivity=8
            )
            for c in range(1, n_core):
                sub = core_labels == c
                rows, cols = np.nonzero(sub)
                if level < 0.85 and not _round(rows, cols, max_elongation):
                    pending.append((sub, level + 0.1))
                    continue
                peaks.append((float(values[sub].max()), rows + y0, cols + x0))
                cores[y0 : y0 + bh, x0 : x0 + bw][sub] = len(peaks)
    centres, quality = [], []
    for k, (peak, rows, cols) in enumerate(peaks, start=1):
        area = len(rows)
        if not min_area <= area <= max_area or peak < min_contrast:
            continue
        if exclude_border and (
            rows.min() == 0 or cols.min() == 0 or rows.max() == h - 1 or cols.max() == w - 1
        ):
            continue
        if not _round(rows, cols, max_elongation):
            continue
        centre = _window_centroid(sign * image, cores, k, cols, rows, area)
        if centre is None:
            continue
        centres.append(centre)
        quality.append(peak / sigma)
    if not centres:
        return np.zeros((0, 2)), np.zeros(0)
    centres = np.asarray(centres)
    quality = np.asarray(quality)
    order = np.lexsort((centres[:, 0], centres[:, 1]))
    return centres[order], quality[order]
