"""The C0001 rig files: `HyperbolicModel.txt` and `ManipulatorPosition.txt`."""

import math
import os
import pathlib

import numpy as np
from jaxtyping import Float

HYPERBOLIC_PARAMETERS = ("alpha", "u0", "v0", "f", "a", "b", "kx", "ky")


def _read_numbers(path: pathlib.Path, what: str) -> list[list[float]]:
    if not path.is_file():
        raise FileNotFoundError(f"{what} file not found: {path}")
    rows = []
    for line_number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith(("#", "%")):
            continue
        try:
            values = [float(t) for t in stripped.replace(",", " ").split()]
        except ValueError:
            raise ValueError(
                f"{path}, line {line_number}: expected numbers, got {stripped!r}"
            ) from None
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"{path}, line {line_number}: non-finite value in {stripped!r}")
        rows.append(values)
    return rows


def read_hyperbolic_parameters(path: str | os.PathLike) -> dict[str, float]:
    """Reads `HyperbolicModel.txt`: the eight numbers `alpha u0 v0 f a b kx ky`.

    The numbers may be laid out one per line (as in GDXray) or on any number of lines.

    **Arguments:**

    - `path`: the text file.

    **Returns:**

    A dict from parameter name (`alpha`, `u0`, `v0`, `f`, `a`, `b`, `kx`, `ky`) to value,
    in file order.
    """
    path = pathlib.Path(path)
    values = [v for row in _read_numbers(path, "hyperbolic-model") for v in row]
    if len(values) != len(HYPERBOLIC_PARAMETERS):
        raise ValueError(
            f"{path}: expected 8 numbers ({' '.join(HYPERBOLIC_PARAMETERS)}), got {len(values)}"
        )
    return dict(zip(HYPERBOLIC_PARAMETERS, values, strict=True))


def read_manipulator_positions(path: str | os.PathLike) -> Float[np.ndarray, "p 6"]:
    """Reads `ManipulatorPosition.txt`: one row `tx ty tz wx wy wz` per position.

    **Arguments:**

    - `path`: the text file.

    **Returns:**

    A float64 array `(P, 6)`; row `p - 1` is position `p` (1-based, as image `p`).
    """
    path = pathlib.Path(path)
    rows = _read_numbers(path, "manipulator-position")
    for i, row in enumerate(rows):
        if len(row) != 6:
            raise ValueError(
                f"{path}: position {i + 1} has {len(row)} numbers, expected 6 (tx ty tz wx wy wz)"
            )
    if not rows:
        raise ValueError(f"{path}: no manipulator positions")
    return np.asarray(rows, dtype=np.float64)


def _rotation_matrix(wx: float, wy: float, wz: float) -> np.ndarray:
    """`Rx(wx) @ Ry(wy) @ Rz(wz)` with right-handed rotations about the axes (radians)."""
    cx, sx = math.cos(wx), math.sin(wx)
    cy, sy = math.cos(wy), math.sin(wy)
    cz, sz = math.cos(wz), math.sin(wz)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    ry = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rz = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]])
    return rx @ ry @ rz


def manipulator_poses(positions: Float[np.ndarray, "p 6"]) -> Float[np.ndarray, "p 4 4"]:
    """Rigid transforms `Hp = [[R(wx, wy, wz), t], [0, 0, 0, 1]]` from manipulator positions.

    `R = Rx(wx) @ Ry(wy) @ Rz(wz)` (the convention of `xrayjax.geometry.rotation_matrix`),
    `t = (tx, ty, tz)`; `Hp` takes object coordinates to the source frame of view `p`
    (Mery & Filbert 2002, appendix A).

    **Arguments:**

    - `positions`: array `(P, 6)` of rows `tx ty tz wx wy wz` (angles in radians).

    **Returns:**

    A float64 array `(P, 4, 4)`.
    """
    positions = np.asarray(positions, dtype=np.float64)
    poses = np.zeros((positions.shape[0], 4, 4), dtype=np.float64)
    for p, (tx, ty, tz, wx, wy, wz) in enumerate(positions):
        poses[p, :3, :3] = _rotation_matrix(wx, wy, wz)
        poses[p, :3, 3] = (tx, ty, tz)
        poses[p, 3, 3] = 1.0
    return poses
