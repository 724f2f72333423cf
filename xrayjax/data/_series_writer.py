"""Writing a series folder in GDXray's layout view by view, marked incomplete until its last
file is written."""

import json
import os
import pathlib
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from ._atomic import PARTIAL_SUFFIX, atomic_write, write_image, write_text
from ._ground_truth import write_ground_truth
from ._images import IMAGE_SUFFIXES

SERIES_INCOMPLETE = "xrayjax_incomplete.txt"
"""The file that marks a series folder whose writing has not finished (`SeriesWriter`);
`xrayjax.data.GDXray` refuses such a series. GDXray's own series never hold it."""

SERIES_RECORD = "xrayjax_series.json"
"""The file `SeriesWriter.finish` writes last but one (before removing `SERIES_INCOMPLETE`):
how the series was made."""

_INCOMPLETE_TEXT = (
    "This series is incomplete: it was being written by xrayjax (e.g. `xrayjax simulate`), "
    "which was interrupted or failed before its last file. Write it again (`xrayjax "
    "simulate ... --overwrite`) or delete this folder.\n"
)


def _series_files(folder: pathlib.Path, name: str) -> list[pathlib.Path]:
    """The files of `folder` that a series `name` written by `SeriesWriter` consists of."""
    pattern = re.compile(rf"{re.escape(name)}_\d+", re.IGNORECASE)
    fixed = {"ground_truth.txt", "projections.npz", SERIES_RECORD}
    out = []
    for path in folder.iterdir():
        if not path.is_file():
            continue
        image = path.suffix.lower() in IMAGE_SUFFIXES and pattern.fullmatch(path.stem)
        partial = path.name.startswith(".") and path.name.endswith(PARTIAL_SUFFIX)
        if image or partial or path.name in fixed:
            out.append(path)
    return out


def written_by_xrayjax(folder: str | os.PathLike) -> bool:
    """Whether `folder` is a series folder that `SeriesWriter` wrote or began to write
    (it holds `SERIES_RECORD` or `SERIES_INCOMPLETE`)."""
    folder = pathlib.Path(folder)
    return (folder / SERIES_RECORD).is_file() or (folder / SERIES_INCOMPLETE).is_file()


def check_series_target(folder: str | os.PathLike, overwrite: bool = False) -> None:
    """Check that a series can be written into `folder` (as `SeriesWriter` would), without
    writing anything.

    `folder` may be missing or empty (hidden files aside). A folder with files is refused,
    unless `overwrite` and it is a series written by xrayjax (`written_by_xrayjax`): a
    GDXray series, or any other folder, is never overwritten.

    **Raises:** `ValueError` saying why the folder cannot be written.
    """
    folder = pathlib.Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{str(folder)!r} exists and is not a folder")
    if not folder.is_dir():
        return
    entries = [p for p in folder.iterdir() if not p.name.startswith(".")]
    if not entries:
        return
    if not written_by_xrayjax(folder):
        raise ValueError(
            f"{str(folder)!r} already holds files ({len(entries)}) and is not a series "
            "written by xrayjax (no xrayjax_series.json): it is never overwritten; choose "
            "another folder or series name"
        )
    if not overwrite:
        state = "an incomplete" if (folder / SERIES_INCOMPLETE).is_file() else "a"
        raise ValueError(
            f"{str(folder)!r} already holds {state} series written by xrayjax; pass "
            "--overwrite to replace it, or choose another folder or series name"
        )


class SeriesWriter:
    """Writes a series folder `<folder>` named `name` (`<name>_<kkkk>.png` images,
    `ground_truth.txt`, `projections.npz`) one image at a time, so a long series never
    sits in memory, and so that a reader never takes a half-written series for a whole
    one.

    On creation the folder is checked (`check_series_target`), made, marked incomplete
    (`SERIES_INCOMPLETE`) and, when `overwrite` replaces an xrayjax series, emptied of that
    series' files. Each file is written atomically. `finish` writes the ground truth, the
    arrays and the record (`SERIES_RECORD`), then removes the mark: only then is the series
    complete. An interrupted writer leaves the mark, and `xrayjax.data.GDXray` refuses the
    series.

    **Arguments:**

    - `folder`: the series folder (made with its parents when missing).
    - `name`: the series name, the prefix of the image files (e.g. "B9001").
    - `overwrite`: replace a series written by xrayjax in `folder`.
    - `suffix`: the images' file suffix (default ".png").
    """

    def __init__(
        self,
        folder: str | os.PathLike,
        name: str,
        overwrite: bool = False,
        suffix: str = ".png",
    ):
        if not re.fullmatch(r"[A-Za-z0-9_-]+", name):
            raise ValueError(f"name: expected letters, digits, '-' or '_', got {name!r}")
        if suffix.lower() not in IMAGE_SUFFIXES:
            raise ValueError(f"suffix: expected one of {IMAGE_SUFFIXES}, got {suffix!r}")
        folder = pathlib.Path(folder)
        check_series_target(folder, overwrite)
        folder.mkdir(parents=True, exist_ok=True)
        write_text(folder / SERIES_INCOMPLETE, _INCOMPLETE_TEXT)
        for path in _series_files(folder, name):
            path.unlink()
        self.folder = folder
        self.name = name
        self.suffix = suffix
        self.written: list[int] = []
        self.finished = False

    def image_path(self, k: int) -> pathlib.Path:
        """The file of image `k` (`<name>_<kkkk><suffix>`)."""
        return self.folder / f"{self.name}_{k:04d}{self.suffix}"

    def add_image(self, k: int, image: np.ndarray) -> pathlib.Path:
        """Write image `k` (a positive number; uint8 or uint16, gray or BGR) atomically."""
        if self.finished:
            raise ValueError("the series is finished: no image can be added")
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"k: expected a positive image number, got {k!r}")
        path = self.image_path(int(k))
        write_image(path, np.asarray(image))
        self.written.append(int(k))
        return path

    def finish(
        self,
        ground_truth: Mapping[int, Any] | None = None,
        arrays: Mapping[str, Any] | None = None,
        record: Mapping[str, Any] | None = None,
    ) -> None:
        """Write the last files and mark the series complete.

        **Arguments:**

        - `ground_truth`: boxes per image number (`write_ground_truth`), or None for no
          `ground_truth.txt`.
        - `arrays`: arrays of `projections.npz` (e.g. `P`, `gammas`), or None for none.
        - `record`: JSON-serialisable facts of how the series was made, written to
          `SERIES_RECORD` with the series name and its image numbers.
        """
        if self.finished:
            raise ValueError("the series is already finished")
        if ground_truth is not None:
            write_ground_truth(self.folder / "ground_truth.txt", ground_truth)
        if arrays is not None:
            with atomic_write(self.folder / "projections.npz") as handle:
                np.savez(handle, **{k: np.asarray(v) for k, v in arrays.items()})
        facts = {"series": self.name, "images": sorted(self.written), **dict(record or {})}
        write_text(self.folder / SERIES_RECORD, json.dumps(facts, indent=1) + "\n")
        (self.folder / SERIES_INCOMPLETE).unlink()
        self.finished = True


def series_size_bytes(rows: int, cols: int, n_views: int) -> int:
    """The most bytes a series of `n_views` 8-bit images of `rows x cols` pixels takes on
    disk: each image a PNG that does not compress (one filter byte per row, zlib's 5 bytes
    per 64 KiB block, headers), its projection matrix, angle and ground-truth line, and 1 MiB
    for the series' other files (ground truth, projections, record)."""
    for name, value in (("rows", rows), ("cols", cols), ("n_views", n_views)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{name}: expected an integer >= 0, got {value!r}")
    raw = rows * (cols + 1)
    per_view = raw + 5 * (raw // 65535 + 1) + 1024 + 12 * 8 + 8 + 128
    return n_views * per_view + (1 << 20)
