"""Decoding GDXray image files into 2-D uint8 arrays."""

import os
import pathlib

import cv2
import numpy as np
from jaxtyping import UInt8

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
"""File suffixes (lower case) read as images, in order of preference when one image is
stored in several formats."""


def _to_uint8(image: np.ndarray, path: pathlib.Path) -> np.ndarray:
    if image.dtype == np.uint8:
        return image
    if image.dtype == np.uint16:
        # round(v * 255 / 65535) = round(v / 257), computed exactly in integers.
        return ((image.astype(np.uint32) + 128) // 257).astype(np.uint8)
    raise ValueError(f"{path}: unsupported pixel type {image.dtype} (expected 8- or 16-bit)")


def read_image(path: str | os.PathLike) -> UInt8[np.ndarray, "h w"]:
    """Reads an image file as a 2-D 8-bit gray image.

    8-bit gray images are returned unchanged. Colour images (3 channels, BGR as OpenCV
    decodes them; a 4th alpha channel is dropped) become gray with OpenCV's weights
    `0.299 R + 0.587 G + 0.114 B`, so GDXray's JPEGs with three identical channels keep
    their values. 16-bit images are scaled by the fixed rule `round(v * 255 / 65535)`
    (0 -> 0, 65535 -> 255; no contrast stretching), before any colour conversion.

    **Arguments:**

    - `path`: a PNG, JPEG, BMP or TIFF file.

    **Returns:**

    A uint8 array `(H, W)` (rows, columns).

    **Raises:**

    `FileNotFoundError` when the file is missing; `ValueError` when it cannot be decoded
    or has an unsupported pixel type or channel count.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"image file not found: {path}")
    # imdecode from bytes works for any file name (imread fails silently on some).
    data = np.fromfile(path, dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise ValueError(f"{path}: not a readable image file")
    image = _to_uint8(image, path)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    elif image.ndim == 3 and image.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        image = cv2.cvtColor(image, code)
    elif image.ndim != 2:
        raise ValueError(f"{path}: unsupported image shape {image.shape}")
    return np.ascontiguousarray(image)
