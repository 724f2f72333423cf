"""Rotations, P = K [R | t] and its decomposition (Hartley & Zisserman sec. 6.1-6.2)."""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Real

from ._checks import check_rank_projection


def rotation_x(angle: Real[ArrayLike, ""]) -> Float[Array, "3 3"]:
    """Right-handed rotation by `angle` (radians) about the X axis."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([o, z, z]), jnp.stack([z, c, -s]), jnp.stack([z, s, c])])


def rotation_y(angle: Real[ArrayLike, ""]) -> Float[Array, "3 3"]:
    """Right-handed rotation by `angle` (radians) about the Y axis."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])


def rotation_z(angle: Real[ArrayLike, ""]) -> Float[Array, "3 3"]:
    """Right-handed rotation by `angle` (radians) about the Z axis (the stage axis)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def rotation_matrix(
    wx: Real[ArrayLike, ""], wy: Real[ArrayLike, ""], wz: Real[ArrayLike, ""]
) -> Float[Array, "3 3"]:
    """The rotation `R = Rx(wx) @ Ry(wy) @ Rz(wz)` (radians), the convention of Mery's toolboxes
    (`rotation_matrix_3d` of pyxvis, the manipulator angles of GDXray's C0001).
    """
    return rotation_x(wx) @ rotation_y(wy) @ rotation_z(wz)


def projection_matrix(
    K: Float[ArrayLike, "3 3"], R: Float[ArrayLike, "3 3"], t: Float[ArrayLike, "3"]
) -> Float[Array, "3 4"]:
    """`P = K [R | t]`."""
    K, R, t = jnp.asarray(K), jnp.asarray(R), jnp.asarray(t)
    return K @ jnp.concatenate([R, t[:, None]], axis=1)


def camera_center(P: Float[ArrayLike, "3 4"]) -> Float[Array, "3"]:
    """The camera (X-ray source) centre C with `P [C; 1] = 0` (H&Z eq. 6.13), `-M^-1 p4`.

    A rank-deficient `P` (or a camera at infinity, `det M = 0`) raises an error.
    """
    P = check_rank_projection(jnp.asarray(P), "P")
    return -jnp.linalg.solve(P[:, :3], P[:, 3])


def _rq(M: Float[Array, "3 3"]) -> tuple[Float[Array, "3 3"], Float[Array, "3 3"]]:
    """RQ decomposition `M = R Q` with R upper triangular, Q orthogonal."""
    flip = jnp.eye(3)[::-1]
    q, r = jnp.linalg.qr((flip @ M).T)
    R = flip @ r.T @ flip
    Q = flip @ q.T
    return R, Q


def decompose_projection(
    P: Float[ArrayLike, "3 4"],
) -> tuple[Float[Array, "3 3"], Float[Array, "3 3"], Float[Array, "3"]]:
    """Split `P ~ K [R | t]` by RQ decomposition of its left 3x3 block (H&Z sec. 6.2.4).

    `K` is upper triangular with positive diagonal and `K[2, 2] = 1`, `R` is a rotation
    (`det R = +1`); `P` is defined up to scale, so `K [R | t]` equals `P / P_scale` for a
    scalar of either sign.

    **Returns:** `(K, R, t)`.
    """
    P = check_rank_projection(jnp.asarray(P), "P")
    # The overall sign of P is free: choose it so that det M > 0, then det R = +1 below.
    P = P * jnp.sign(jnp.linalg.det(P[:, :3]))
    K, R = _rq(P[:, :3])
    D = jnp.diag(jnp.sign(jnp.diag(K)))
    K, R = K @ D, D @ R
    scale = K[2, 2]
    t = jnp.linalg.solve(K, P[:, 3])
    return K / scale, R, t
