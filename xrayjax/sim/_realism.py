"""Image statistics that compare twin bags with real X-ray baggage scenes."""

import numpy as np
from jaxtyping import ArrayLike, UInt8

# A bag pixel is darker than this fraction of the background level.
_BAG_FRACTION = 0.92
NEAR_BLACK = 30
"""Gray levels below this count as near-black (metal, dense electronics)."""
MATCHED_BAG_SIDE = 400
"""`bag_statistics` rescales an image so that the square root of the bag's area is this
many pixels before counting SIFT keypoints (densities then compare bags of matched size)."""
HISTOGRAM_BINS = 16
"""Bins of `bag_statistics`' gray-level histogram over [0, 256)."""


def bag_mask(image: UInt8[ArrayLike, "h w"]) -> np.ndarray:
    """The bag region of an 8-bit X-ray image with a bright background.

    Pixels darker than 0.92 of the background level (the 99.5th percentile of gray, at least
    235, as the bag may fill the frame), closed
    morphologically, with holes filled; regions under 1% of the image are dropped.

    **Returns:** boolean mask `(h, w)`.
    """
    import cv2

    gray = np.asarray(image)
    if gray.ndim != 2 or gray.dtype != np.uint8:
        raise ValueError(f"image: expected a 2D uint8 image, got {gray.dtype} {gray.shape}")
    background = max(float(np.percentile(gray, 99.5)), 235.0)
    dark = (gray < _BAG_FRACTION * background).astype(np.uint8)
    k = max(3, int(round(min(gray.shape) / 40)) | 1)
    closed = cv2.morphologyEx(dark, cv2.MORPH_CLOSE, np.ones((k, k), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(closed, connectivity=8)
    keep = np.zeros(n, bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= 0.01 * gray.size
    mask = keep[labels].astype(np.uint8)
    # fill holes: background reachable from the border stays background
    flood = mask.copy()
    pad = np.zeros((gray.shape[0] + 2, gray.shape[1] + 2), np.uint8)
    outside = (mask == 0).astype(np.uint8)
    for y, x in ((0, 0), (0, gray.shape[1] - 1), (gray.shape[0] - 1, 0)):
        if outside[y, x]:
            cv2.floodFill(flood, pad, (x, y), 2)
    if outside[-1, -1]:
        cv2.floodFill(flood, pad, (gray.shape[1] - 1, gray.shape[0] - 1), 2)
    return flood != 2


def bag_statistics(image: UInt8[ArrayLike, "h w"]) -> dict:
    """Realism statistics of the bag region of an 8-bit X-ray image.

    **Returns:** a dict with `area` (bag pixels), `mean`, `median`, `q10`, `q90` (gray levels
    of the bag region), `histogram` (`HISTOGRAM_BINS` shares of bag pixels over [0, 256)),
    `near_black` (share of bag pixels below `NEAR_BLACK`), `keypoints_per_10k` (OpenCV SIFT
    keypoints inside the bag per 10^4 bag pixels, after rescaling the image so that the
    square root of the bag area is `MATCHED_BAG_SIDE` pixels) and `keypoints_per_10k_native`
    (the same at the image's own resolution).
    """
    import cv2

    gray = np.asarray(image)
    mask = bag_mask(gray)
    area = int(mask.sum())
    if area == 0:
        raise ValueError("image: no bag region found (the image has no dark region)")
    values = gray[mask].astype(float)
    hist, _ = np.histogram(values, bins=HISTOGRAM_BINS, range=(0, 256))
    sift = cv2.SIFT_create()

    def density(img, msk):
        keypoints = sift.detect(img, None)
        inside = sum(
            1
            for kp in keypoints
            if msk[
                min(int(round(kp.pt[1])), msk.shape[0] - 1),
                min(int(round(kp.pt[0])), msk.shape[1] - 1),
            ]
        )
        return 1e4 * inside / max(int(msk.sum()), 1)

    scale = MATCHED_BAG_SIDE / np.sqrt(area)
    size = (max(8, int(round(gray.shape[1] * scale))), max(8, int(round(gray.shape[0] * scale))))
    mode = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    scaled = cv2.resize(gray, size, interpolation=mode)
    scaled_mask = cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
    return {
        "area": area,
        "mean": float(values.mean()),
        "median": float(np.median(values)),
        "q10": float(np.percentile(values, 10)),
        "q90": float(np.percentile(values, 90)),
        "histogram": hist / hist.sum(),
        "near_black": float(np.mean(values < NEAR_BLACK)),
        "keypoints_per_10k": density(scaled, scaled_mask),
        "keypoints_per_10k_native": density(gray, mask),
    }
