"""Projective helpers of the twin, from `xrayjax.geometry`."""

from jaxtyping import Array, Float

from xrayjax.geometry import (
    project as project,
    rotation_matrix as _rotation_matrix,
    rotation_x as rotation_x,
    rotation_y as rotation_y,
    rotation_z as rotation_z,
)


def rotation_matrix(angles: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """`Rx(wx) @ Ry(wy) @ Rz(wz)` of `angles = (wx, wy, wz)` in radians."""
    return _rotation_matrix(angles[0], angles[1], angles[2])
