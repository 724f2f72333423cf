"""Small projective helpers of the twin (rotations, projection)."""

import jax.numpy as jnp
from jaxtyping import Array, Float


def rotation_x(a: Float[Array, ""]) -> Float[Array, "3 3"]:
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([o, z, z]), jnp.stack([z, c, -s]), jnp.stack([z, s, c])])


def rotation_y(a: Float[Array, ""]) -> Float[Array, "3 3"]:
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([c, z, s]), jnp.stack([z, o, z]), jnp.stack([-s, z, c])])


def rotation_z(a: Float[Array, ""]) -> Float[Array, "3 3"]:
    c, s = jnp.cos(a), jnp.sin(a)
    o, z = jnp.ones_like(c), jnp.zeros_like(c)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def rotation_matrix(angles: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """`Rx(wx) @ Ry(wy) @ Rz(wz)` of `angles = (wx, wy, wz)` in radians."""
    return rotation_x(angles[0]) @ rotation_y(angles[1]) @ rotation_z(angles[2])


def project(P: Float[Array, "3 4"], X: Float[Array, "*batch 3"]) -> Float[Array, "*batch 2"]:
    X = jnp.asarray(X)
    offset = P[:, 3].reshape((1,) * (X.ndim - 1) + (3,))
    h = X @ P[:, :3].T + offset
    return h[..., :2] / h[..., 2:3]
