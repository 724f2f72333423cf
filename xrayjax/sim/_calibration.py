"""A calibration object for the twin: steel balls at known 3D positions in a PMMA frame."""

import json
import os
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray

from ._objects import Scene, cylinder, make_scene, sphere
from ._rig import Rig

BALL_RADIUS_MM = 2.0


def ball_target_definition() -> dict:
    """The definition of the ball target (all lengths in mm, object frame of the stage).

    40 steel balls of radius 2 mm, non-coplanar: 32 on a helix of radius 75 mm (2.5 turns,
    z from -105 to 105) embedded in the wall of a PMMA tube (radii 70 and 80, height 240), and
    8 on a helix of radius 35 mm (z from -80 to 80) in an inner PMMA tube (radii 30 and 40), on
    a PMMA base disc. Z is the stage's rotation axis.

    **Returns:** a JSON-serialisable dict with `positions_mm` (40 x 3), `ball_radius_mm`,
    `ball_material` and `frame` (the PMMA parts).
    """
    k = np.arange(32)
    outer = np.stack(
        [
            75.0 * np.cos(2 * np.pi * 2.5 * k / 32),
            75.0 * np.sin(2 * np.pi * 2.5 * k / 32),
            -105.0 + 210.0 * k / 31,
        ],
        axis=1,
    )
    j = np.arange(8)
    inner = np.stack(
        [
            35.0 * np.cos(2 * np.pi * 1.25 * j / 8 + 0.4),
            35.0 * np.sin(2 * np.pi * 1.25 * j / 8 + 0.4),
            -80.0 + 160.0 * j / 7,
        ],
        axis=1,
    )
    positions = np.round(np.concatenate([outer, inner]), 6)
    return {
        "name": "ball_target",
        "units": "mm",
        "frame_convention": "object frame of the rotation stage; Z is the rotation axis",
        "positions_mm": positions.tolist(),
        "ball_radius_mm": BALL_RADIUS_MM,
        "ball_material": "steel",
        "frame": [
            {
                "shape": "tube",
                "material": "pmma",
                "outer_radius_mm": 80.0,
                "inner_radius_mm": 70.0,
                "z_range_mm": [-120.0, 120.0],
            },
            {
                "shape": "tube",
                "material": "pmma",
                "outer_radius_mm": 40.0,
                "inner_radius_mm": 30.0,
                "z_range_mm": [-100.0, 100.0],
            },
            {
                "shape": "disc",
                "material": "pmma",
                "radius_mm": 90.0,
                "z_range_mm": [-130.0, -120.0],
            },
        ],
    }


def load_ball_target(path: str | os.PathLike) -> dict:
    """Read a ball-target definition written as JSON (see `ball_target_definition`)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"path: ball-target definition not found: {path}")
    definition = json.loads(path.read_text())
    positions = np.asarray(definition.get("positions_mm", []), float)
    if positions.ndim != 2 or positions.shape[1] != 3 or positions.shape[0] < 6:
        raise ValueError(
            f"path: positions_mm must be a list of at least 6 points (x, y, z), got {positions.shape}"
        )
    return definition


def ball_target(definition: dict | None = None) -> Scene:
    """The ball target as a `Scene` (steel balls in their PMMA frame).

    **Arguments:** `definition`: as returned by `ball_target_definition` (the default) or
    `load_ball_target`.

    **Returns:** a `Scene` without threat.
    """
    definition = ball_target_definition() if definition is None else definition
    radius = float(definition["ball_radius_mm"])
    objs = [sphere(p, radius, definition["ball_material"]) for p in definition["positions_mm"]]
    for part in definition.get("frame", []):
        z0, z1 = part["z_range_mm"]
        centre = (0.0, 0.0, (z0 + z1) / 2)
        if part["shape"] == "tube":
            r_out, r_in = part["outer_radius_mm"], part["inner_radius_mm"]
            objs.append(cylinder(centre, r_out, (z1 - z0) / 2, part["material"]))
            objs.append(cylinder(centre, r_in, (z1 - z0) / 2, part["material"], density=-1.0))
        elif part["shape"] == "disc":
            objs.append(cylinder(centre, part["radius_mm"], (z1 - z0) / 2, part["material"]))
        else:
            raise ValueError(f"definition: unknown frame shape {part['shape']!r}")
    return make_scene(objs)


def ball_target_images(
    rig: Rig,
    gammas: Float[ArrayLike, " views"],
    key: PRNGKeyArray | None = None,
    definition: dict | None = None,
) -> tuple[Array, Float[Array, "views 3 4"], Float[Array, "views n 2"]]:
    """Images of the ball target at stage angles `gammas`, with exact P and ball projections.

    **Arguments:**

    - `rig`: the rig; `gammas`: `(views,)` stage angles in radians.
    - `key`: noise key (None: noiseless); `definition`: the target (default built in).

    **Returns:** `(images (views, rows, cols) uint8, P (views, 3, 4), ball pixels
    (views, balls, 2))`, the last being `project(P_i, X_j)` of the ball centres.
    """
    from xrayjax.geometry import project

    from ._views import sequence

    definition = ball_target_definition() if definition is None else definition
    images, _, P = sequence(ball_target(definition), rig, gammas, key)
    X = jnp.asarray(definition["positions_mm"], P.dtype)
    pixels = jax.vmap(lambda p: project(p, X))(P)
    return images, P, pixels


def write_ball_target_images(
    folder: str | os.PathLike,
    rig: Rig | None = None,
    gammas_deg: Float[ArrayLike, " views"] | None = None,
    seed: int = 0,
) -> pathlib.Path:
    """Write the ball target's definition, images and exact projections for calibration.

    Writes the definition `ball_target.json` beside `folder`, the images
    `folder/ball_target_nnnn.png` (1-based; default stage angles 0, 30, ..., 330 degrees) and
    `folder/views.json` with the stage angles, the exact `P` of every view, the image shape,
    the rig and the projected ball centres.

    **Returns:** the folder.
    """
    import cv2

    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rig = Rig() if rig is None else rig
    definition = ball_target_definition()
    (folder.parent / "ball_target.json").write_text(json.dumps(definition, indent=1) + "\n")
    gammas_deg = (
        np.arange(0.0, 360.0, 30.0) if gammas_deg is None else np.asarray(gammas_deg, float)
    )
    gammas = jnp.asarray(np.deg2rad(gammas_deg))
    images, P, pixels = ball_target_images(rig, gammas, jax.random.key(seed), definition)
    names = []
    for k, image in enumerate(np.asarray(images), start=1):
        name = f"ball_target_{k:04d}.png"
        cv2.imwrite(str(folder / name), image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        names.append(name)
    views = {
        "images": names,
        "gammas_deg": gammas_deg.tolist(),
        "gammas_rad": np.deg2rad(gammas_deg).tolist(),
        "image_shape": list(rig.image_shape),
        "P": np.asarray(P, np.float64).tolist(),
        "ball_pixels": np.round(np.asarray(pixels, np.float64), 4).tolist(),
        "pixel_convention": "(x, y) = (column, row), 0-based, pixel centres at integers",
        "rig": {
            "source_detector_mm": float(rig.source_detector_mm),
            "source_object_mm": float(rig.source_object_mm),
            "pixel_mm": float(rig.pixel_mm),
            "binning": rig.binning,
            "detector_shape": list(rig.detector_shape),
            "energy_kev": float(rig.energy_kev),
        },
        "noise_seed": seed,
    }
    (folder / "views.json").write_text(json.dumps(views, indent=1) + "\n")
    return folder
