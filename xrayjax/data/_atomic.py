"""Atomic file writes: a file is either its old content or its complete new content."""

import contextlib
import os
import pathlib
import tempfile
from collections.abc import Iterator
from typing import IO, Any

import cv2
import numpy as np

PARTIAL_SUFFIX = ".partial"
"""Suffix of the temporary file an `atomic_write` fills before it takes the target's name
(hidden: its name starts with a dot)."""

WRITE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
"""File suffixes (lower case) `write_image` encodes."""


def _new_file_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file beside `path` for writing; on a normal exit it is flushed to
    disk and renamed to `path` (`os.replace`, atomic on one file system), on any exception
    (a full disk, an interrupt) it is removed and `path` keeps its old content.

    The temporary file is hidden (`.<name>.<random>.partial`) in the target's folder, so
    no reader takes it for an image or a series file. A replaced file keeps its
    permissions; a new one gets the usual ones (0666 less the umask).

    **Arguments:**

    - `path`: the file to write; its folder must exist.
    - `mode`: `"wb"` (bytes) or `"w"` (text, UTF-8).

    **Returns:** a context manager giving the open file.

    **Raises:** `ValueError` for another `mode`; `FileNotFoundError` when the folder is
    missing; `IsADirectoryError` when `path` is a folder.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode: expected 'wb' or 'w', got {mode!r}")
    path = pathlib.Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path} is a folder, not a file")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: its folder {path.parent} does not exist")
    permissions = path.stat().st_mode & 0o777 if path.is_file() else _new_file_mode()
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=PARTIAL_SUFFIX, dir=path.parent)
    temporary = pathlib.Path(name)
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(temporary, permissions)
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):
            temporary.unlink()
        raise


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` to `path` atomically (`atomic_write`)."""
    with atomic_write(path) as handle:
        handle.write(data)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write `text` (UTF-8) to `path` atomically (`atomic_write`)."""
    with atomic_write(path, "w") as handle:
        handle.write(text)


def encode_image(image: np.ndarray, suffix: str) -> bytes:
    """`image` (uint8 or uint16; gray, or BGR / BGRA as OpenCV orders colour) encoded in the
    format of the file suffix `suffix` (one of `WRITE_SUFFIXES`)."""
    suffix = suffix.lower()
    if suffix not in WRITE_SUFFIXES:
        raise ValueError(
            f"expected an image file name ending in {', '.join(WRITE_SUFFIXES)}, got "
            f"{suffix or 'no suffix'!r}"
        )
    image = np.asarray(image)
    if image.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"image: expected uint8 or uint16 pixels, got {image.dtype}")
    ok, encoded = cv2.imencode(suffix, image)
    if not ok:
        raise ValueError(f"image: OpenCV could not encode a {image.shape} image as {suffix}")
    return encoded.tobytes()


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write `image` (uint8 or uint16; gray, or BGR / BGRA colour) to `path` in the format
    of its suffix (PNG, JPEG, BMP, TIFF), atomically (`atomic_write`).

    **Raises:** `ValueError` for an unknown suffix or pixel type.
    """
    path = pathlib.Path(path)
    write_bytes(path, encode_image(image, path.suffix))
