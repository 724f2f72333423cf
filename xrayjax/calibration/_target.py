"""Calibration-object definitions (JSON) and per-view marker extraction from images."""

import json
import pathlib
from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np
from jaxtyping import Float, Int, Real
from numpy.typing import ArrayLike

from ._dlt import project_points
from ._markers import detect_markers
from ._matching import match_markers

_POINT_KEYS = (
    "markers",
    "positions_mm",
    "positions",
    "balls",
    "points",
    "centers",
    "centres",
    "X",
)
_POSITION_KEYS = ("position", "center", "centre", "xyz", "X")


def load_target(path: str | pathlib.Path) -> tuple[Float[np.ndarray, "n 3"], dict]:
    """Read a calibration object: the 3D marker positions and the rest of its definition.

    The JSON file holds the markers under one of the keys `markers`, `positions_mm` (the
    digital twin's `calib_data/ball_target.json`), `positions`, `balls`, `points`, `centers`
    (or `X`), as `[x, y, z]` lists or as objects with a `position`
    (`center`, `xyz`) entry; other keys (units, marker radius, polarity, a nominal rig...)
    are returned as they are.

    **Arguments:**

    - `path`: the JSON file.

    **Returns:** `(X, definition)`: `(n, 3)` positions and the whole parsed JSON object.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"target: no calibration-object file at {path}")
    try:
        definition = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"target: {path} is not valid JSON ({error})") from error
    entries = definition if isinstance(definition, list) else None
    if isinstance(definition, dict):
        for key in _POINT_KEYS:
            if key in definition:
                entries = definition[key]
                break
        definition = dict(definition)
    else:
        definition = {"markers": definition}
    if entries is None:
        raise ValueError(f"target: {path} has none of the keys {_POINT_KEYS}")
    points = []
    for k, entry in enumerate(entries):
        if isinstance(entry, dict):
            found = [entry[key] for key in _POSITION_KEYS if key in entry]
            if not found:
                raise ValueError(f"target: marker {k} of {path} has no position {_POSITION_KEYS}")
            entry = found[0]
        points.append(entry)
    X = np.asarray(points, dtype=np.float64)
    if X.ndim != 2 or X.shape[1] != 3 or len(X) == 0:
        raise ValueError(f"target: expected a list of [x, y, z] markers in {path}, got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError(f"target: non-finite marker positions in {path}")
    return X, definition


def markers_from_images(
    images: Sequence[Real[ArrayLike, "_ _"]],
    target: Float[ArrayLike, "n 3"],
    projections: Sequence[Float[ArrayLike, "3 4"]],
    *,
    max_distance: float = 20.0,
    iterations: int = 3,
    polarity: str = "dark",
    **detect_options,
) -> tuple[list[Float[np.ndarray, "_ 2"]], list[Int[np.ndarray, " _"]]]:
    """Detect the markers of each image and match them to the target through a nominal
    projection matrix per view (`detect_markers`, then `match_markers` with `iterations`
    rounds, the later ones with the view's own DLT estimate).

    **Returns:** `(marker_sets, marker_ids)`: per view, `(k, 2)` pixels and `(k,)` indices
    into `target`, as `calibrate_rig` takes them.
    """
    if len(images) != len(projections):
        raise ValueError(
            f"images, projections: expected one nominal projection per image, got "
            f"{len(images)} and {len(projections)}"
        )
    target = np.asarray(target, dtype=np.float64)
    sets, ids = [], []
    for image, P in zip(images, projections, strict=True):
        centres, _ = detect_markers(image, polarity, **detect_options)
        det, idx = match_markers(centres, target, P, max_distance, iterations=iterations)
        sets.append(centres[det])
        ids.append(idx)
    return sets, ids


def reprojection_rms(
    P: Float[ArrayLike, "3 4"], X: Float[ArrayLike, "n 3"], x: Float[ArrayLike, "n 2"]
) -> float:
    """RMS reprojection error (pixels per point) of `P` on the correspondences `X, x`."""
    r = np.asarray(project_points(jnp.asarray(P), jnp.asarray(X))) - np.asarray(x)
    return float(np.sqrt(np.mean(np.sum(r**2, axis=-1))))
