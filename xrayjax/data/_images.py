"""Decoding image files into 2-D gray arrays: one decoder for every command and reader."""

import io
import os
import pathlib
import warnings

import cv2
import numpy as np
from jaxtyping import UInt

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
"""File suffixes (lower case) read as images, in order of preference when one image is
stored in several formats."""

_JPEG_START = b"\xff\xd8\xff"


def _to_uint8(image: np.ndarray, name: str) -> np.ndarray:
    if image.dtype == np.uint8:
        return image
    if image.dtype == np.uint16:
        # round(v * 255 / 65535) = round(v / 257), computed exactly in integers.
        return ((image.astype(np.uint32) + 128) // 257).astype(np.uint8)
    raise ValueError(f"{name}: unsupported pixel type {image.dtype} (expected 8- or 16-bit)")


def _jpeg_is_complete(data: bytes) -> str | None:
    """None when the JPEG stream `data` decodes to its end, else why not.

    libjpeg only warns at a premature end of the data and fills the rest of the image with
    gray; Pillow's decoder (the same library, at 1/8 scale, which still reads every
    coefficient) raises instead.
    """
    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as im:
                im.draft(im.mode, (max(1, im.size[0] // 8), max(1, im.size[1] // 8)))
                im.load()
    except Image.DecompressionBombError:
        return None  # too large for Pillow's guard; OpenCV's decoder decides alone
    except (OSError, SyntaxError, ValueError) as error:
        return str(error)
    return None


def decode_image(data: bytes, name: str = "image", *, keep_16bit: bool = False) -> np.ndarray:
    """Decode the bytes of an image file as a 2-D gray image (see `read_image`); `name`
    (the file) starts the error messages."""
    if not data:
        raise ValueError(f"{name}: the file is empty")
    if data[:3] == _JPEG_START:
        why = _jpeg_is_complete(data)
        if why is not None:
            raise ValueError(f"{name}: not a complete JPEG image (truncated or corrupt: {why})")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(
            f"{name}: not a readable image (PNG, JPEG, BMP or TIFF), or truncated or corrupt"
        )
    if image.size == 0:
        raise ValueError(f"{name}: the image has no pixels")
    if not (keep_16bit and image.dtype == np.uint16):
        image = _to_uint8(image, name)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    elif image.ndim == 3 and image.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        image = cv2.cvtColor(image, code)
    elif image.ndim != 2:
        raise ValueError(f"{name}: unsupported image shape {image.shape}")
    return np.ascontiguousarray(image)


def read_image(path: str | os.PathLike, *, keep_16bit: bool = False) -> UInt[np.ndarray, "h w"]:
    """Reads an image file as a 2-D 8-bit gray image.

    8-bit gray images are returned unchanged. Colour images (3 channels, BGR as OpenCV
    decodes them; a 4th alpha channel is dropped) become gray with OpenCV's weights
    `0.299 R + 0.587 G + 0.114 B`, so GDXray's JPEGs with three identical channels keep
    their values. 16-bit images are scaled by the fixed rule `round(v * 255 / 65535)`
    (0 -> 0, 65535 -> 255; no contrast stretching), before any colour conversion, unless
    `keep_16bit`.

    A file that does not decode completely is an error, never a partly gray image: a JPEG
    cut short (which libjpeg decodes with only a warning, the missing rows gray), a PNG,
    BMP or TIFF that its decoder rejects, an empty file or one of another type.

    **Arguments:**

    - `path`: a PNG, JPEG, BMP or TIFF file.
    - `keep_16bit`: return 16-bit images as uint16 (unscaled).

    **Returns:**

    A uint8 array `(H, W)` (rows, columns); uint16 for a 16-bit file with `keep_16bit`.

    **Raises:**

    `FileNotFoundError` when the file is missing; `ValueError` when it cannot be decoded
    completely or has an unsupported pixel type or channel count.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"image file not found: {path}")
    return decode_image(path.read_bytes(), str(path), keep_16bit=keep_16bit)
