"""A recorded rotation sequence read from a series folder in GDXray layout that carries its
projection matrices (`projections.npz`, as `xrayjax simulate` writes, or a user's own
calibrated rig), and its detections recorded for the protocol of sec. 4."""

import dataclasses
import os
import pathlib
from typing import Any

import numpy as np

from xrayjax.data import GDXray
from xrayjax.detection import AISMModel, DetectConfig, ReferencePoses, detect

from ._sequences import RecordedSequence, record_sequence

_ANGLE_UNITS = ("rad", "deg")


@dataclasses.dataclass(frozen=True)
class Series:
    """A series folder read for the protocol, its views in increasing stage angle.

    - `name`: the series name (the folder's name, e.g. "B9001").
    - `folder`: the series folder.
    - `image_numbers`: `(N,)` the image number k (`<name>_<kkkk>.png`) of each view.
    - `positions_deg`: `(N,)` stage angles in degrees within [0, 360), strictly increasing.
    - `P`: `(N, 3, 4)` projection matrices (`P[k - 1]` of `projections.npz` for image k).
    - `truth`: `(N, 4)` the ground-truth box of the threat in each view, or None when the
      series has no `ground_truth.txt`.
    - `paths`: the N image files.
    """

    name: str
    folder: pathlib.Path
    image_numbers: np.ndarray
    positions_deg: np.ndarray
    P: np.ndarray
    truth: np.ndarray | None
    paths: tuple[pathlib.Path, ...]

    def __len__(self) -> int:
        return len(self.paths)

    def image(self, i: int) -> np.ndarray:
        """View `i` (in stage-angle order) as a uint8 array `(H, W)`."""
        from xrayjax.data import read_image

        return read_image(self.paths[i])


def read_series(folder: str | os.PathLike, angle_unit: str = "rad") -> Series:
    """Read a series folder `<...>/<name>/` holding `<name>_<kkkk>.png` images,
    `projections.npz` (keys `"P"`, `(V, 3, 4)`, and `"gammas"`, `(V,)` stage angles; row
    k - 1 for image k) and optionally `ground_truth.txt`, with the GDXray reader
    (`xrayjax.data.GDXray`). The views are put in increasing stage angle (taken modulo 360
    degrees), as the inspection loop needs.

    **Arguments:**

    - `folder`: the series folder.
    - `angle_unit`: the unit of `"gammas"`: "rad" (what the digital twin writes) or "deg".
      A file with `"gammas_deg"` instead (as `xrayjax calibrate` writes) is read in
      degrees.

    **Returns:** a `Series`.

    **Raises:** `FileNotFoundError` when the folder, its images or its `projections.npz` are
    missing; `ValueError` when the stage angles are missing or repeat, an image has no
    projection matrix, or the ground truth does not give exactly one box for every view.
    """
    if angle_unit not in _ANGLE_UNITS:
        raise ValueError(f"angle_unit: expected one of {_ANGLE_UNITS}, got {angle_unit!r}")
    folder = pathlib.Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"folder: {str(folder)!r} is not a folder")
    folder = folder.resolve()
    if not (folder / "projections.npz").is_file():
        raise FileNotFoundError(
            f"folder: {str(folder)!r} has no projections.npz (the projection matrices P "
            "and stage angles gammas of its views, as `xrayjax simulate` writes)"
        )
    name = folder.name
    # The reader's root is two levels up (<root>/<Group>/<Series>); it finds the series by
    # its name, so check that it found this very folder.
    data = GDXray(folder.parent.parent)
    if data.series_path(name).resolve() != folder:
        raise ValueError(
            f"folder: the series name {name!r} is also a folder of another group under "
            f"{folder.parent.parent}; the reader would read {data.series_path(name)}"
        )
    numbers = data.image_numbers(name)
    if not numbers:
        raise FileNotFoundError(
            f"folder: {str(folder)!r} holds no image named {name}_<nnnn> (.png, .jpg, ...)"
        )
    P_all = data.projections(name)
    with np.load(folder / "projections.npz", allow_pickle=False) as archive:
        keys = archive.files
        # `xrayjax calibrate` writes the stage angles in degrees as "gammas_deg".
        fallback = "gammas" not in keys and "gammas_deg" in keys
        if fallback:
            gammas = np.asarray(archive["gammas_deg"], float)
    if fallback:
        angle_unit = "deg"
        if gammas.shape != (P_all.shape[0],):
            raise ValueError(
                f"folder: {folder / 'projections.npz'}: 'gammas_deg' has shape "
                f"{gammas.shape}, expected ({P_all.shape[0]},)"
            )
    elif "gammas" not in keys:
        raise ValueError(
            f"folder: {folder / 'projections.npz'} has no stage angles (key 'gammas', or "
            f"'gammas_deg' in degrees); keys: {', '.join(keys)}"
        )
    else:
        gammas = data.stage_angles(name)
    beyond = [k for k in numbers if k > P_all.shape[0]]
    if beyond:
        raise ValueError(
            f"folder: images {beyond} have no projection matrix (projections.npz holds "
            f"{P_all.shape[0]})"
        )
    if not np.all(np.isfinite(gammas)):
        raise ValueError(f"folder: {folder / 'projections.npz'} has non-finite stage angles")
    ks = np.asarray(numbers, int)
    degrees = gammas[ks - 1] if angle_unit == "deg" else np.degrees(gammas[ks - 1])
    positions = np.mod(degrees, 360.0)
    positions = np.where(positions >= 360.0, 0.0, positions)  # -1e-17 % 360 == 360.0
    order = np.argsort(positions, kind="stable")
    positions, ks = positions[order], ks[order]
    if np.any(np.diff(positions) <= 1e-9):
        i = int(np.argmin(np.diff(positions)))
        raise ValueError(
            f"folder: images {ks[i]} and {ks[i + 1]} have the same stage angle "
            f"({positions[i]:g} degrees modulo 360): the protocol needs distinct positions"
        )
    truth = None
    if (folder / "ground_truth.txt").is_file():
        boxes = data.ground_truth(name)
        counts = {int(k): boxes.get(int(k), np.zeros((0, 4))).shape[0] for k in ks}
        bad = [f"{k} ({n} boxes)" for k, n in counts.items() if n != 1]
        if bad:
            raise ValueError(
                "folder: ground_truth.txt must give one box (the threat) for every view; "
                f"images {', '.join(bad)}"
            )
        truth = np.stack([boxes[int(k)][0] for k in ks])
    paths = tuple(data.image_path(name, int(k)) for k in ks)
    return Series(name, folder, ks, positions, P_all[ks - 1], truth, paths)


def record_series(
    series: Series,
    model: AISMModel,
    references: ReferencePoses,
    detect_config: DetectConfig,
    max_candidates: int = 5,
    progress: bool = True,
) -> RecordedSequence:
    """Detect once in every view of a `Series` and estimate each candidate's pose
    (`record_sequence`): detections of `model` with `detect_config`, each candidate's nearest
    reference pose (`references.estimate`, eq. 1) and its distance.

    **Arguments:**

    - `series`: a `Series` (`read_series`).
    - `model`, `references`: an `AISMModel` and `ReferencePoses` (built with no distance
      cut, `max_distance` inf: the replay applies it).
    - `detect_config`: detection settings, threshold 0 (the replay applies thresholds).
    - `max_candidates`: candidates kept per view (strongest first).
    - `progress`: a progress bar.

    **Returns:** a `RecordedSequence` named after the series (no true pose states).
    """

    def pose(d: Any, k: int) -> tuple[str, float]:
        est, state = references.estimate(d.features_of(k))
        return state, est.distance

    return record_sequence(
        series.name,
        series.image,
        [float(v) for v in series.positions_deg],
        series.P,
        lambda image: detect(model, image, detect_config),
        pose,
        truth=series.truth,
        max_candidates=max_candidates,
        progress=progress,
    )
