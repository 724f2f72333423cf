"""The GDXray data set read in place: groups, series, images, ground truth, rig files."""

import os
import pathlib
import re
from typing import TYPE_CHECKING

import numpy as np
from jaxtyping import Float, UInt8

from ._ground_truth import read_ground_truth
from ._images import IMAGE_SUFFIXES, read_image
from ._rig import manipulator_poses, read_hyperbolic_parameters, read_manipulator_positions
from ._root import default_gdxray_root
from ._series_writer import SERIES_INCOMPLETE

if TYPE_CHECKING:
    from xrayjax.geometry import HyperbolicModel

GROUP_OF_LETTER = {
    "B": "Baggages",
    "C": "Castings",
    "W": "Welds",
    "N": "Nature",
    "S": "Settings",
}

_LISTED = 10


def _listing(names: list, what: str) -> str:
    if not names:
        return f"no {what}"
    shown = ", ".join(str(n) for n in names[:_LISTED])
    more = f", ... ({len(names)} in all)" if len(names) > _LISTED else ""
    return f"{what}: {shown}{more}"


class IncompleteSeriesError(ValueError):
    """A series folder marked incomplete (`SERIES_INCOMPLETE`): its writer was interrupted
    or failed before its last file."""


def _subfolders(folder: pathlib.Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))


class GDXray:
    """The GDXray data set (Mery et al. 2015), read in place and never modified.

    The layout is GDXray's: `<root>/<Group>/<Series>/<Series>_<nnnn>.png` (or `.jpg`), with
    `ground_truth.txt` and, for Castings/C0001, `HyperbolicModel.txt` and
    `ManipulatorPosition.txt` beside the images. Image numbers `k` are the `nnnn` of the
    file names (1-based).

    **Arguments:**

    - `root`: the GDXray folder; default `$XRAYJAX_GDXRAY`, else `~/GDXray`.

    **Raises:**

    `FileNotFoundError` when the root folder does not exist.
    """

    def __init__(self, root: str | os.PathLike | None = None):
        path = default_gdxray_root(root)
        if not path.is_dir():
            raise FileNotFoundError(
                f"GDXray root not found: {path} (pass root=... or set the environment "
                "variable XRAYJAX_GDXRAY to the folder holding Baggages/, Castings/, ...)"
            )
        self._root = path

    @property
    def root(self) -> pathlib.Path:
        """The GDXray root folder."""
        return self._root

    def __repr__(self) -> str:
        return f"GDXray(root={str(self._root)!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, GDXray) and other._root == self._root

    def __hash__(self) -> int:
        return hash((GDXray, self._root))

    # Layout -----------------------------------------------------------------------------

    def groups(self) -> list[str]:
        """The group folders present (`Baggages`, `Castings`, ...), sorted."""
        return _subfolders(self._root)

    def series(self, group: str) -> list[str]:
        """The series folders of `group` (names like `B0009`), sorted.

        **Raises:**

        `FileNotFoundError` listing the groups present when `group` is missing.
        """
        folder = self._root / group
        if not group or not folder.is_dir():
            raise FileNotFoundError(
                f"group {group!r} not found in {self._root}; {_listing(self.groups(), 'groups')}"
            )
        return _subfolders(folder)

    def series_path(self, series: str) -> pathlib.Path:
        """The folder of `series`.

        The group comes from the series' first letter (B = Baggages, C = Castings,
        W = Welds, N = Nature, S = Settings); failing that, every group is searched.

        **Raises:**

        `FileNotFoundError` listing the series present when `series` is missing;
        `IncompleteSeriesError` (a `ValueError`) when the folder is marked incomplete
        (`SERIES_INCOMPLETE`, left by an interrupted `xrayjax simulate`): every access to
        a series goes through here, so no part of such a series is ever read.
        """
        if not series or "/" in series or "\\" in series or series.startswith("."):
            raise ValueError(f"series must be a series name such as 'B0009', got {series!r}")
        group = GROUP_OF_LETTER.get(series[0].upper())
        if group is not None and (self._root / group / series).is_dir():
            return self._complete(self._root / group / series)
        for other in self.groups():
            if (self._root / other / series).is_dir():
                return self._complete(self._root / other / series)
        if group is not None and (self._root / group).is_dir():
            present = _listing(self.series(group), f"series in {group}")
        else:
            present = _listing(self.groups(), "groups")
        raise FileNotFoundError(f"series {series!r} not found in {self._root}; {present}")

    @staticmethod
    def _complete(folder: pathlib.Path) -> pathlib.Path:
        if (folder / SERIES_INCOMPLETE).exists():
            raise IncompleteSeriesError(
                f"series folder {folder} is incomplete (it holds {SERIES_INCOMPLETE}: its "
                "writer, e.g. `xrayjax simulate`, was interrupted or failed before the last "
                "file); write it again with `xrayjax simulate ... --overwrite`, or delete it"
            )
        return folder

    # Images -----------------------------------------------------------------------------

    def image_files(self, series: str) -> list[str]:
        """The names of all image files in the folder of `series`, sorted.

        Includes files outside the numbered scheme (such as Settings/S0002/plate.png).
        """
        folder = self.series_path(series)
        return sorted(
            p.name
            for p in folder.iterdir()
            if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".")
        )

    def _numbered_images(self, series: str) -> dict[int, pathlib.Path]:
        folder = self.series_path(series)
        pattern = re.compile(rf"{re.escape(series)}_(\d+)", re.IGNORECASE)
        found: dict[int, tuple[int, pathlib.Path]] = {}
        for name in self.image_files(series):
            path = folder / name
            match = pattern.fullmatch(path.stem)
            if match is None:
                continue
            k = int(match.group(1))
            rank = IMAGE_SUFFIXES.index(path.suffix.lower())
            if k not in found or rank < found[k][0]:
                found[k] = (rank, path)
        return {k: found[k][1] for k in sorted(found)}

    def image_numbers(self, series: str) -> list[int]:
        """The image numbers `k` present for `series` (files `<series>_<nnnn>.<ext>`), sorted."""
        return list(self._numbered_images(series))

    def image_path(self, series: str, k: int | np.integer | str) -> pathlib.Path:
        """The file of image `k` of `series`.

        **Arguments:**

        - `series`: a series name such as `"B0009"`.
        - `k`: the image number (the `nnnn` of `<series>_<nnnn>.png`), or the name of an
          image file in the series folder, with or without its suffix (`"plate"`).

        **Returns:**

        The path of the file (PNG preferred when several formats exist).

        **Raises:**

        `ValueError` when `k` is not a positive integer or a file name;
        `FileNotFoundError` listing the images present when image `k` is missing.
        """
        if isinstance(k, str):
            folder = self.series_path(series)
            names = self.image_files(series)
            for name in names:
                if name == k or pathlib.Path(name).stem == k:
                    return folder / name
            raise FileNotFoundError(
                f"image {k!r} not found in {folder}; {_listing(names, 'image files')}"
            )
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise ValueError(f"k must be a positive image number (int) or a file name, got {k!r}")
        images = self._numbered_images(series)
        if int(k) not in images:
            raise FileNotFoundError(
                f"image {int(k)} of series {series} not found in {self.series_path(series)}; "
                f"{_listing(list(images), 'image numbers')}"
            )
        return images[int(k)]

    def load_image(self, series: str, k: int | np.integer | str) -> UInt8[np.ndarray, "h w"]:
        """Image `k` of `series` as a 2-D uint8 array `(H, W)`.

        Colour (3-channel) files become gray and 16-bit files are scaled by
        `round(v * 255 / 65535)`, as in `xrayjax.data.read_image`.

        **Arguments:**

        - `series`: a series name such as `"B0009"`.
        - `k`: the image number, or an image file name in the series folder.

        **Returns:**

        A uint8 array `(H, W)` (rows, columns).
        """
        return read_image(self.image_path(series, k))

    # Annotations and calibration --------------------------------------------------------

    def ground_truth(
        self, series: str, *, clip_to: tuple[int, int] | None = None
    ) -> dict[int, Float[np.ndarray, "n 4"]]:
        """The boxes of `ground_truth.txt` of `series`, per image number.

        See `xrayjax.data.read_ground_truth` for the layouts. The file may list images that
        are not present in the folder.

        **Arguments:**

        - `series`: a series name such as `"B0009"`.
        - `clip_to`: optional image size `(H, W)` to clip the boxes to.

        **Returns:**

        A dict from image number `k` to a float64 array `(n, 4)` of boxes
        `(x1, y1, x2, y2)` in 0-based pixels.

        **Raises:**

        `FileNotFoundError` when the series has no `ground_truth.txt`.
        """
        path = self.series_path(series) / "ground_truth.txt"
        if not path.is_file():
            raise FileNotFoundError(f"series {series} has no ground truth: {path} does not exist")
        return read_ground_truth(path, clip_to=clip_to)

    def castings_rig(
        self, series: str = "C0001"
    ) -> tuple["HyperbolicModel", Float[np.ndarray, "v 4 4"]]:
        """The calibrated image-intensifier rig of a castings sequence (GDXray C0001).

        Reads `HyperbolicModel.txt` (`alpha u0 v0 f a b kx ky`) and
        `ManipulatorPosition.txt` (rows `tx ty tz wx wy wz`, row `p` for image `p`; the
        backup file `ManipulatorPositionbak.txt` is not used). The model maps a point `M`
        in object coordinates to pixels by `Hp`, central projection with focal length `f`,
        the curved-screen distortion `(a, b)` and the affine map `(alpha, u0, v0, kx, ky)`
        (Mery & Filbert 2002, appendix A).

        **Arguments:**

        - `series`: the series folder holding the two rig files.

        **Returns:**

        A tuple `(model, Hp)`: a `xrayjax.geometry.HyperbolicModel`, and a float64 array
        `(V, 4, 4)` with `V` the largest image number present (the number of positions
        when there is no image): `Hp[k - 1] = [[R, t], [0, 0, 0, 1]]` is the pose of image
        `k`, from row `k` of the position file, `R = rotation_matrix(wx, wy, wz)`. GDXray's
        C0001 has 72 images and 73 rows; the last row is not returned.

        **Raises:**

        `FileNotFoundError` when a rig file is missing; `ValueError` when the file is
        malformed or has fewer rows than images.
        """
        from xrayjax.geometry import HyperbolicModel

        folder = self.series_path(series)
        parameters = read_hyperbolic_parameters(folder / "HyperbolicModel.txt")
        positions = read_manipulator_positions(folder / "ManipulatorPosition.txt")
        numbers = self.image_numbers(series)
        n_views = numbers[-1] if numbers else positions.shape[0]
        if n_views > positions.shape[0]:
            raise ValueError(
                f"{folder / 'ManipulatorPosition.txt'} has {positions.shape[0]} positions "
                f"but series {series} has image {n_views}"
            )
        model = HyperbolicModel(**parameters)
        return model, manipulator_poses(positions[:n_views])

    def projections(self, series: str) -> Float[np.ndarray, "v 3 4"]:
        """The projection matrices stored with a series in `projections.npz` (key `"P"`).

        The digital twin writes this file beside the images of the sequences it renders;
        `P[k - 1]` is the projection matrix of image `k`. GDXray's own series do not have it
        (C0001 is calibrated through `castings_rig`).

        **Arguments:**

        - `series`: a series name.

        **Returns:**

        A float64 array `(V, 3, 4)`.

        **Raises:**

        `FileNotFoundError` when the series has no `projections.npz`; `ValueError` when
        `"P"` is missing, not `(V, 3, 4)` or not finite.
        """
        matrices, _ = self._read_projections(series)
        return matrices

    def stage_angles(self, series: str) -> Float[np.ndarray, " v"]:
        """The rotation-stage angles stored in `projections.npz` (key `"gammas"`).

        **Arguments:**

        - `series`: a series name.

        **Returns:**

        A float64 array `(V,)`, one angle per projection matrix (`gammas[k - 1]` for image
        `k`), in the unit the writer used (the digital twin writes radians).

        **Raises:**

        `FileNotFoundError` when there is no `projections.npz`; `ValueError` when it has no
        `"gammas"` or their number differs from the number of matrices.
        """
        matrices, gammas = self._read_projections(series)
        path = self.series_path(series) / "projections.npz"
        if gammas is None:
            raise ValueError(f"{path} has no stage angles (key 'gammas')")
        if gammas.shape != (matrices.shape[0],):
            raise ValueError(
                f"{path}: 'gammas' has shape {gammas.shape}, expected ({matrices.shape[0]},)"
            )
        return gammas

    def _read_projections(self, series: str) -> tuple[np.ndarray, np.ndarray | None]:
        path = self.series_path(series) / "projections.npz"
        if not path.is_file():
            raise FileNotFoundError(
                f"series {series} has no projection matrices: {path} does not exist "
                "(only sequences written by the digital twin carry one; for C0001 use "
                "castings_rig)"
            )
        with np.load(path, allow_pickle=False) as archive:
            if "P" not in archive.files:
                raise ValueError(f"{path} has no key 'P'; keys: {', '.join(archive.files)}")
            matrices = np.asarray(archive["P"], dtype=np.float64)
            gammas = (
                np.asarray(archive["gammas"], dtype=np.float64)
                if "gammas" in archive.files
                else None
            )
        if matrices.ndim != 3 or matrices.shape[1:] != (3, 4):
            raise ValueError(f"{path}: 'P' has shape {matrices.shape}, expected (V, 3, 4)")
        if not np.all(np.isfinite(matrices)):
            raise ValueError(f"{path}: 'P' has non-finite entries")
        return matrices, gammas
