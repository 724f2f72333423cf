"""Rigid assemblies: a threat made of several primitives and plates, posed as one object."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._camera import project, rotation_matrix


def angles_of_rotation(R: Float[Array, "3 3"]) -> Float[Array, "3"]:
    """Angles `(wx, wy, wz)` with `R = Rx(wx) Ry(wy) Rz(wz)`, `wy` in [-pi/2, pi/2].

    At gimbal lock (`|R[0, 2]| = 1`, where only `wx + wz` or `wx - wz` is defined) `wz = 0`;
    the switch happens where `cos(wy)` falls below the square root of the dtype's epsilon,
    so that every rotation is reproduced to about that accuracy. Jittable; its derivatives
    are finite everywhere.
    """
    eps = float(jnp.finfo(R.dtype).eps) ** 0.5
    cy2 = R[0, 0] * R[0, 0] + R[0, 1] * R[0, 1]
    regular = cy2 > eps * eps
    cy = jnp.sqrt(jnp.where(regular, cy2, 1.0))
    wy = jnp.arctan2(R[0, 2], jnp.where(regular, cy, 0.0))
    wx_regular = jnp.arctan2(-jnp.where(regular, R[1, 2], 0.0), jnp.where(regular, R[2, 2], 1.0))
    wx_locked = jnp.arctan2(jnp.where(regular, 0.0, R[2, 1]), jnp.where(regular, 1.0, R[1, 1]))
    wz = jnp.arctan2(-jnp.where(regular, R[0, 1], 0.0), jnp.where(regular, R[0, 0], 1.0))
    return jnp.stack([jnp.where(regular, wx_regular, wx_locked), wy, jnp.where(regular, wz, 0.0)])


class Assembly(eqx.Module):
    """A rigid object made of parts (e.g. a member of a threat family), posed as one.

    The parts are `Primitives` and `Slabs` groups in the assembly's local frame; the pose
    (`center`, `angles`: local axes to object frame by `R = Rx(wx) Ry(wy) Rz(wz)`) places
    them all, as a slab threat's pose places its plate. Parts are summed: a part of negative
    density carves its volume out of the part it lies in. A `Scene` may hold an assembly as
    its threat: `render`, `threat_box`, `visibility`, `paper_pose_scene` and `sequence` then
    treat the whole assembly as the threat, its local z axis as the plate's normal.

    **Fields:**

    - `center (1, 3)` mm, `angles (1, 3)` rad: the pose.
    - `parts`: tuple of `Primitives` / `Slabs` in the local frame.
    - `outlines`: one entry per part group: None for `Primitives`, for `Slabs` the
      `(n, m, 2)` points (local x, y, mm) whose convex hull holds each plate's footprint
      (a blade's polygon grown by the reach of its texture, 1.5 texels).
    - `half_extent (3,)`: half sizes (mm) of the local axis-aligned box holding every part,
      centred on the local origin.
    - `parameters (p,)`: the numbers the assembly was built from (see `family_parameters`).
    - `build_origin (3,)`: where the frame the parts were built in has its origin, in the
      local frame (mm).
    - static: `family` (its family's name, or None), `radius` (every part lies within this
      distance (mm) of the assembly's centre), `reach` (every part lies within this distance
      (mm) of the object-frame origin; `make_scene` sets it).
    """

    center: Float[Array, "1 3"]
    angles: Float[Array, "1 3"]
    parts: tuple
    outlines: tuple
    half_extent: Float[Array, "3"]
    parameters: Float[Array, " p"]
    build_origin: Float[Array, "3"]
    family: str | None = eqx.field(static=True)
    radius: float = eqx.field(static=True)
    reach: float = eqx.field(static=True)

    def posed(self) -> tuple:
        """The parts in the object frame: one `Primitives` / `Slabs` per part group, each
        with the assembly's `reach` (what the renderer draws)."""
        R0 = rotation_matrix(self.angles[0])
        c0 = self.center[0]
        out = []
        for group in self.parts:
            centers = c0[None, :] + group.center @ R0.T
            rotations = jax.vmap(lambda a: R0 @ rotation_matrix(a))(group.angles)
            angles = jax.vmap(angles_of_rotation)(rotations)
            out.append(dataclasses.replace(group, center=centers, angles=angles, reach=self.reach))
        return tuple(out)

    def projected_extent(
        self, P: Float[Array, "3 4"], min_width: Float[Array, ""]
    ) -> tuple[Float[Array, "2"], Float[Array, "2"]]:
        """The exact bounding box `(lo, hi)` (pixels) of the assembly's projection by `P`.

        The union of every part of positive density: a box by its 8 corners, an ellipsoid by
        its dual quadric's projected conic, a cylinder by the conics of its two end discs (a
        rounded box by its box's corners, which bound it), a plate by its outline points on
        both faces, the faces at `+-max(thickness, min_width) / 2` (the renderer widens a
        plate thinner than a pixel, `min_width`, to one pixel). Carved volumes lie inside
        the parts they are carved from and do not count. Exact under perspective for every
        part that lies in front of the source (for a plate, up to its outline's margin).
        """
        R0 = rotation_matrix(self.angles[0])
        c0 = self.center[0]
        dtype = P.dtype
        lo = jnp.full((2,), jnp.inf, dtype)
        hi = jnp.full((2,), -jnp.inf, dtype)
        for group, outline in zip(self.parts, self.outlines, strict=True):
            if outline is None:
                part_lo, part_hi = jax.vmap(
                    _primitive_extent, in_axes=(None, None, None, 0, 0, 0, 0)
                )(P, R0, c0, group.kind, group.center, group.angles, group.size)
            else:
                part_lo, part_hi = jax.vmap(
                    _plate_extent, in_axes=(None, None, None, 0, 0, 0, 0, None)
                )(P, R0, c0, group.center, group.angles, group.thickness, outline, min_width)
            keep = (group.density > 0)[:, None]
            lo = jnp.minimum(lo, jnp.min(jnp.where(keep, part_lo, jnp.inf), axis=0))
            hi = jnp.maximum(hi, jnp.max(jnp.where(keep, part_hi, -jnp.inf), axis=0))
        return lo, hi


def _box_extent(P, c, M):
    signs = jnp.asarray(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], c.dtype
    )
    uv = project(P, c[None, :] + signs @ M.T)
    return jnp.min(uv, axis=0), jnp.max(uv, axis=0)


def _quadric_extent(P, c, M):
    """Box of the projection of the ellipsoid (or, with a zero column of `M`, the flat
    ellipse) `{c + M u : |u| <= 1}`: the image lines `x = u` and `y = v` tangent to the conic
    `P Q* P^T` of its dual quadric `Q* = T diag(1, 1, 1, -1) T^T`."""
    dtype = c.dtype
    T = jnp.concatenate(
        [jnp.concatenate([M, c[:, None]], axis=1), jnp.asarray([[0.0, 0.0, 0.0, 1.0]], dtype)]
    )
    Q = T @ jnp.diag(jnp.asarray([1.0, 1.0, 1.0, -1.0], dtype)) @ T.T
    C = P @ Q @ P.T
    out = []
    for i in (0, 1):
        root = jnp.sqrt(jnp.maximum(C[i, 2] * C[i, 2] - C[i, i] * C[2, 2], 0.0))
        a = (C[i, 2] + root) / C[2, 2]
        b = (C[i, 2] - root) / C[2, 2]
        out.append((jnp.minimum(a, b), jnp.maximum(a, b)))
    return jnp.stack([out[0][0], out[1][0]]), jnp.stack([out[0][1], out[1][1]])


def _primitive_extent(P, R0, c0, kind, center, angles, size):
    R = R0 @ rotation_matrix(angles)
    c = c0 + R0 @ center
    M = R * size[None, :]
    box_lo, box_hi = _box_extent(P, c, M)
    ell_lo, ell_hi = _quadric_extent(P, c, M)
    disc = M * jnp.asarray([1.0, 1.0, 0.0], M.dtype)[None, :]
    axis = R[:, 2] * size[2]
    a_lo, a_hi = _quadric_extent(P, c + axis, disc)
    b_lo, b_hi = _quadric_extent(P, c - axis, disc)
    cyl_lo, cyl_hi = jnp.minimum(a_lo, b_lo), jnp.maximum(a_hi, b_hi)
    lo = jnp.where(kind == 0, ell_lo, jnp.where(kind == 2, cyl_lo, box_lo))
    hi = jnp.where(kind == 0, ell_hi, jnp.where(kind == 2, cyl_hi, box_hi))
    return lo, hi


def _plate_extent(P, R0, c0, center, angles, thickness, outline, min_width):
    R = R0 @ rotation_matrix(angles)
    c = c0 + R0 @ center
    half = jnp.maximum(thickness, min_width) / 2
    m = outline.shape[0]
    z = jnp.full((m, 1), 1.0, outline.dtype) * half
    local = jnp.concatenate(
        [jnp.concatenate([outline, z], axis=1), jnp.concatenate([outline, -z], axis=1)]
    )
    uv = project(P, c[None, :] + local @ R.T)
    return jnp.min(uv, axis=0), jnp.max(uv, axis=0)
