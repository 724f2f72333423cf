"""Scene objects of the twin: analytic primitives, thin textured slabs, and scenes."""

import dataclasses
import math
from collections.abc import Sequence
from typing import NamedTuple

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from ._assembly import Assembly
from ._materials import material_index

Vec3 = Float[ArrayLike, "3"] | Sequence[float | int]
Vec2 = Float[ArrayLike, "2"] | Sequence[float | int]

KINDS = ("ellipsoid", "box", "cylinder", "rounded_box")
"""Kinds of analytic primitives, in the order of their indices (`Primitives.kind`)."""

# Upper limits (mm) of the bounding-radius classes objects are grouped by for windowed rendering.
_BOUND_CLASSES = (6.0, 16.0, 40.0, 70.0, 120.0, 250.0)
_RADIUS_STEP_MM = 16.0


class Primitives(eqx.Module):
    """A batch of analytic primitives, each with exact chord lengths.

    Each member has a kind (index into `KINDS`), a pose (centre and angles `(wx, wy, wz)`:
    local axes to object frame by `R = Rx(wx) Ry(wy) Rz(wz)`), a size in its local frame, a
    material and a relative density (mu = density * mu(material); a negative density carves a
    hollow out of another object, zero makes a placeholder that is skipped). A positive `wall`
    makes the member hollow: its inside (size reduced by `wall` on every axis) is empty.

    - ellipsoid (0): `size` = semi-axes along the local x, y, z axes.
    - box (1): `size` = half-extents along the local axes.
    - cylinder (2): elliptical cylinder along the local z axis; `size` = (radius x, radius y,
      half-length).
    - rounded_box (3): the box of half-extents `size` cut by the ellipsoid of semi-axes
      `1.3 * size` (rounded edges and corners).

    **Fields:** `kind (n,)`, `center (n, 3)` mm, `angles (n, 3)` rad, `size (n, 3)` mm,
    `wall (n,)` mm, `material (n,)` indices into `MATERIALS`, `density (n,)`; static: `bound`
    (a bounding-sphere radius (mm) of every member about its centre) and `reach` (every member
    lies within this distance (mm) of the object-frame origin) and `hollow` (whether walls
    are rendered; members with `wall == 0` are solid).
    """

    kind: Int[Array, " n"]
    center: Float[Array, "n 3"]
    angles: Float[Array, "n 3"]
    size: Float[Array, "n 3"]
    wall: Float[Array, " n"]
    material: Int[Array, " n"]
    density: Float[Array, " n"]
    bound: float = eqx.field(static=True)
    reach: float = eqx.field(static=True)
    hollow: bool = eqx.field(static=True, default=False)


class Slabs(eqx.Module):
    """A batch of thin textured plates (same texture shape).

    A slab occupies `|x| <= half_size[0]`, `|y| <= half_size[1]`, `|z| <= thickness / 2` in its
    local frame; inside it the linear attenuation is `density * mu(material) * texture(x, y)`,
    the texture sampled bilinearly (row i of the texture runs along local y from -half_size[1]
    at i = 0; column j along local x), zero outside. The line integral is the chord inside the
    plate times the mean of the texture at `samples` points along it: a face-on view shows
    `mu * thickness * texture`, an edge-on view a thin dark line. A plate thinner than a
    pixel is widened to one pixel (at the stage axis) with its fill scaled to keep `mu * t`.

    **Fields:** `center (n, 3)`, `angles (n, 3)`, `half_size (n, 2)` mm, `thickness (n,)` mm,
    `texture (n, rows, cols)`, `material (n,)`, `density (n,)`; static: `samples`, `bound`,
    `reach` (as for `Primitives`); optional `relief (n, rows, cols)` in [0, 1]: the plate's
    local thickness as a fraction of `thickness` (a height field symmetric about the
    mid-plane, sampled like the texture), so that oblique and edge-on views show the object's
    thickness profile; each of the `samples` segments of a chord adds its length inside
    `|z| <= relief * thickness / 2` (exact for face-on rays and for uniform relief).
    """

    center: Float[Array, "n 3"]
    angles: Float[Array, "n 3"]
    half_size: Float[Array, "n 2"]
    thickness: Float[Array, " n"]
    texture: Float[Array, "n rows cols"]
    material: Int[Array, " n"]
    density: Float[Array, " n"]
    samples: int = eqx.field(static=True)
    bound: float = eqx.field(static=True)
    reach: float = eqx.field(static=True)
    relief: Float[Array, "n rows cols"] | None = None


class Scene(eqx.Module):
    """Everything the twin renders: groups of objects and, optionally, one threat.

    Build it with `make_scene` (or `make_bag`), which groups objects for windowed rendering.
    The threat is a single slab or an `Assembly` (a member of a threat family); for a slab,
    `threat_outline` holds points of its local frame whose projected bounding box is the
    threat's box (corners of the convex hull of its footprint on both faces); an assembly
    computes its exact box itself (`Assembly.projected_extent`) and has no outline.

    **Fields:** `groups` (tuple of `Primitives` / `Slabs`), `threat` (`Slabs` of one member,
    an `Assembly`, or None), `threat_outline (m, 3)` or None, `threat_name` (static),
    `radius` (static: every object lies within this distance (mm) of the object-frame origin).
    """

    groups: tuple
    threat: Slabs | Assembly | None
    threat_outline: Float[Array, "m 3"] | None
    threat_name: str | None = eqx.field(static=True)
    radius: float = eqx.field(static=True)


def _float(x, shape, name):
    a = np.asarray(x, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected finite values, got {a}")
    return a


def _material(material) -> int:
    if isinstance(material, str):
        return material_index(material)
    return int(material)


def _primitive_bound(kind: int, size: np.ndarray) -> float:
    if kind == 0:
        return float(size.max())
    if kind in (1, 3):
        return float(np.linalg.norm(size))
    return float(np.hypot(size[:2].max(), size[2]))


def _slab_bound(half: np.ndarray, thickness: float | int) -> float:
    return float(np.sqrt(half[0] ** 2 + half[1] ** 2 + (thickness / 2) ** 2))


def _primitive(kind, center, size, material, angles, density, wall) -> Primitives:
    center = _float(center, (3,), "center")
    size = _float(size, (3,), "size")
    angles = _float(angles, (3,), "angles")
    if np.any(size <= 0):
        raise ValueError(f"size: expected positive sizes (mm), got {size}")
    if not (np.isfinite(wall) and wall >= 0):
        raise ValueError(f"wall: expected a wall thickness >= 0 (mm), got {wall}")
    k = KINDS.index(kind)
    bound = _primitive_bound(k, size)
    return Primitives(
        kind=jnp.asarray([k], dtype=jnp.int32),
        center=jnp.asarray(center[None]),
        angles=jnp.asarray(angles[None]),
        size=jnp.asarray(size[None]),
        wall=jnp.asarray([float(wall)]),
        material=jnp.asarray([_material(material)], dtype=jnp.int32),
        density=jnp.asarray([float(density)]),
        bound=bound,
        reach=float(np.linalg.norm(center)) + bound,
        hollow=bool(wall > 0),
    )


def ellipsoid(
    center: Vec3,
    semi_axes: Vec3,
    material: str | int,
    angles: Vec3 = (0.0, 0.0, 0.0),
    density: float | int = 1.0,
    wall: float | int = 0.0,
) -> Primitives:
    """An ellipsoid with `semi_axes` (mm) along its local axes, posed by `center` and `angles`.

    **Arguments:** `wall` > 0 makes it a shell of that thickness (mm).

    **Returns:** a `Primitives` of one member.
    """
    return _primitive("ellipsoid", center, semi_axes, material, angles, density, wall)


def sphere(
    center: Vec3, radius: float | int, material: str | int, density: float | int = 1.0
) -> Primitives:
    """A sphere of `radius` mm at `center`. **Returns:** a `Primitives` of one member."""
    return _primitive(
        "ellipsoid", center, (radius, radius, radius), material, (0, 0, 0), density, 0.0
    )


def box(
    center: Vec3,
    half_extents: Vec3,
    material: str | int,
    angles: Vec3 = (0.0, 0.0, 0.0),
    density: float | int = 1.0,
    wall: float | int = 0.0,
) -> Primitives:
    """A box with `half_extents` (mm) along its local axes; hollow with `wall` > 0 (mm).

    **Returns:** a `Primitives` of one member.
    """
    return _primitive("box", center, half_extents, material, angles, density, wall)


def rounded_box(
    center: Vec3,
    half_extents: Vec3,
    material: str | int,
    angles: Vec3 = (0.0, 0.0, 0.0),
    density: float | int = 1.0,
    wall: float | int = 0.0,
) -> Primitives:
    """A box with rounded edges: `half_extents` (mm) cut by an ellipsoid 1.3 times larger.

    **Returns:** a `Primitives` of one member.
    """
    return _primitive("rounded_box", center, half_extents, material, angles, density, wall)


def cylinder(
    center: Vec3,
    radius: float | int | tuple[float | int, float | int],
    half_length: float | int,
    material: str | int,
    angles: Vec3 = (0.0, 0.0, 0.0),
    density: float | int = 1.0,
    wall: float | int = 0.0,
) -> Primitives:
    """A (possibly elliptical) cylinder along its local z axis, of `half_length` mm.

    **Arguments:** `radius` a float or the two radii (local x, y) in mm; `wall` > 0 makes it
    a closed tube with walls and end caps of that thickness (mm).

    **Returns:** a `Primitives` of one member.
    """
    rx, ry = (radius, radius) if np.ndim(radius) == 0 else radius
    return _primitive("cylinder", center, (rx, ry, half_length), material, angles, density, wall)


def slab(
    center: Vec3,
    half_size: Vec2,
    thickness: float | int,
    texture: Float[ArrayLike, "rows cols"] | Sequence,
    material: str | int,
    angles: Vec3 = (0.0, 0.0, 0.0),
    density: float | int = 1.0,
    samples: int = 4,
    relief: Float[ArrayLike, "rows cols"] | Sequence | None = None,
) -> Slabs:
    """A thin plate with a texture of relative attenuation (see `Slabs`).

    **Arguments:**

    - `center`, `angles`: pose; the plate's normal is its local z axis.
    - `half_size`: half-extents (mm) along local x (texture columns) and y (texture rows).
    - `thickness`: mm.
    - `texture`: `(rows, cols)` relative attenuation, finite and >= 0 (1 = the full material).
    - `material`, `density`: as for `Primitives`.
    - `samples`: points along each chord at which the texture is averaged.
    - `relief`: optional `(rows, cols)` local thickness in [0, 1] of `thickness` (see `Slabs`).

    **Returns:** a `Slabs` of one member.
    """
    center = _float(center, (3,), "center")
    angles = _float(angles, (3,), "angles")
    half = _float(half_size, (2,), "half_size")
    tex = np.asarray(texture, dtype=float)
    if tex.ndim != 2 or min(tex.shape) < 2:
        raise ValueError(f"texture: expected a 2D array of at least 2 x 2, got shape {tex.shape}")
    if not np.all(np.isfinite(tex)) or tex.min() < 0:
        raise ValueError("texture: expected finite values >= 0")
    if np.any(half <= 0) or not thickness > 0:
        raise ValueError(
            f"half_size, thickness: expected positive sizes (mm), got {half} and {thickness}"
        )
    if not isinstance(samples, int) or samples < 1:
        raise ValueError(f"samples: expected a positive integer, got {samples!r}")
    if relief is not None:
        relief = np.asarray(relief, dtype=float)
        if relief.shape != tex.shape:
            raise ValueError(
                f"relief: expected the texture's shape {tex.shape}, got {relief.shape}"
            )
        if not np.all(np.isfinite(relief)) or relief.min() < 0 or relief.max() > 1:
            raise ValueError("relief: expected finite values in [0, 1]")
        relief = jnp.asarray(relief[None])
    return Slabs(
        relief=relief,
        center=jnp.asarray(center[None]),
        angles=jnp.asarray(angles[None]),
        half_size=jnp.asarray(half[None]),
        thickness=jnp.asarray([float(thickness)]),
        texture=jnp.asarray(tex[None]),
        material=jnp.asarray([_material(material)], dtype=jnp.int32),
        density=jnp.asarray([float(density)]),
        samples=samples,
        bound=_slab_bound(half, float(thickness)),
        reach=float(np.linalg.norm(center)) + _slab_bound(half, float(thickness)),
    )


def _size_class(bound: float) -> float:
    """The canonical bound of a member: the upper limit of its class."""
    for limit in _BOUND_CLASSES:
        if bound <= limit:
            return limit
    return 64.0 * math.ceil(bound / 64.0)


def _members(obj):
    """One dict of NumPy leaves per member, with its exact bound."""
    is_prim = isinstance(obj, Primitives)
    names = ("center", "angles", "material", "density")
    names += ("kind", "size", "wall") if is_prim else ("half_size", "thickness", "texture")
    if not is_prim and obj.relief is not None:
        names += ("relief",)
    leaves = {name: np.asarray(getattr(obj, name)) for name in names}
    out = []
    for i in range(leaves["center"].shape[0]):
        m = {name: leaves[name][i] for name in names}
        if is_prim:
            m["bound"] = _primitive_bound(int(m["kind"]), m["size"])
            key = ("p", bool(m["wall"] > 0), _size_class(m["bound"]))
        else:
            m["bound"] = _slab_bound(m["half_size"], float(m["thickness"]))
            kind = "s" if obj.relief is None else "sr"
            key = (kind, m["texture"].shape, obj.samples, _size_class(m["bound"]))
        out.append((key, m))
    return out


def _capacity(n: int) -> int:
    return max(4, 1 << (n - 1).bit_length())


class Layout(NamedTuple):
    """Fixed group sizes of a family of scenes, so that its scenes share one compiled renderer.

    Every group of `capacities` is present in a scene built with the layout (filled up with
    zero-density placeholders, which add nothing and are skipped when rendering); a group
    with more members than its capacity gets the smallest capacity `base * 2**k` that holds
    them. Reaches (static: they set the window sizes) are at least those given.

    **Fields:**

    - `capacities`: group key -> base capacity; keys are `("p", hollow, bound_class)` for
      primitives and `("s", texture_shape, samples, bound_class)` for slabs.
    - `reach`: group key -> minimum reach (mm).
    - `threat_reach`: minimum reach (mm) of the threat.
    - `radius`: minimum scene radius (mm).
    - `outline`: outline points per face of the threat's plate.
    """

    capacities: dict
    reach: dict
    threat_reach: float
    radius: float
    outline: int


# Bounding-radius classes (mm) of a threat rendered with a layout.
_THREAT_BOUNDS = (16.0, 32.0, 64.0, 128.0, 192.0, 256.0)


def _at_least(actual: float, floor: float | None, step: float) -> float:
    """`actual` rounded up to `step`, or `floor` when that is larger (coarser above it)."""
    if floor is None:
        return step * math.ceil(actual / step)
    if actual <= floor:
        return float(floor)
    return 4 * step * math.ceil(actual / (4 * step))


def _build_group(key, members, pad, capacity=None, min_reach=None):
    n = len(members)
    if capacity is not None:
        while capacity < n:
            capacity *= 2
        n = capacity
    elif pad:
        n = _capacity(n)
    bound = key[-1]
    if key[0] == "p":
        arrays = {
            "kind": np.zeros(n, np.int32),
            "center": np.zeros((n, 3)),
            "angles": np.zeros((n, 3)),
            "size": np.ones((n, 3)),
            "wall": np.zeros(n),
            "material": np.zeros(n, np.int32),
            "density": np.zeros(n),
        }
    else:
        arrays = {
            "center": np.zeros((n, 3)),
            "angles": np.zeros((n, 3)),
            "half_size": np.ones((n, 2)),
            "thickness": np.ones(n),
            "texture": np.zeros((n,) + tuple(key[1])),
            "material": np.zeros(n, np.int32),
            "density": np.zeros(n),
        }
        if key[0] == "sr":
            arrays["relief"] = np.zeros((n,) + tuple(key[1]))
    for i, m in enumerate(members):
        for name in arrays:
            arrays[name][i] = m[name]
    leaves = {
        name: jnp.asarray(a, dtype=jnp.int32) if a.dtype == np.int32 else jnp.asarray(a)
        for name, a in arrays.items()
    }
    reach = max([float(np.linalg.norm(m["center"])) + m["bound"] for m in members] + [bound])
    reach = _at_least(reach, min_reach, _RADIUS_STEP_MM)
    if key[0] == "p":
        return Primitives(bound=bound, reach=reach, hollow=key[1], **leaves)
    return Slabs(samples=key[2], bound=bound, reach=reach, **leaves)


# Relief levels of the threat outline (a height field's outline is taken per level).
_RELIEF_LEVELS = 8


def _outline(threat: Slabs, per_face: int | None = None) -> np.ndarray:
    """Points of the threat's local frame (mm) whose projected hull holds its footprint.

    Corners of the convex hull of the texture's support on both faces of the plate; for a
    relief, per relief level (rounded up to eighths) the hull of the texels of that level at
    `z = +-level * thickness / 2`. With `per_face`, the points are padded (repeating the last
    one on each face) to a multiple of `per_face` per face.
    """
    import cv2

    tex = np.asarray(threat.texture[0])
    rows, cols = tex.shape
    half = np.asarray(threat.half_size[0], dtype=float)
    support = tex > 0
    if not support.any():
        raise ValueError("threat: the threat's texture is empty")
    if threat.relief is None:
        level = np.where(support, 1.0, 0.0)
    else:
        relief = np.asarray(threat.relief[0], dtype=float)
        level = np.where(support, np.ceil(relief * _RELIEF_LEVELS) / _RELIEF_LEVELS, 0.0)
        level = np.where(support & (level == 0), 1.0 / _RELIEF_LEVELS, level)
    top, bottom = [], []
    for value in np.unique(level[support]):
        iy, ix = np.nonzero(support & (level == value))
        # Bilinear interpolation reaches one texel beyond an occupied texel centre.
        corners = []
        for dy in (-1.0, 1.0):
            for dx in (-1.0, 1.0):
                corners.append(np.stack([ix + 0.5 + dx, iy + 0.5 + dy], axis=1))
        pts = np.concatenate(corners).astype(np.float32)
        hull = cv2.convexHull(pts)[:, 0, :].astype(float)
        x = hull[:, 0] / cols * 2 * half[0] - half[0]
        y = hull[:, 1] / rows * 2 * half[1] - half[1]
        z = np.full_like(x, value * float(threat.thickness[0]) / 2)
        top.append(np.stack([x, y, z], 1))
        bottom.append(np.stack([x, y, -z], 1))
    top, bottom = np.concatenate(top), np.concatenate(bottom)
    if per_face is not None:
        count = per_face * math.ceil(len(top) / per_face)
        top = np.concatenate([top, np.repeat(top[-1:], count - len(top), axis=0)])
        bottom = np.concatenate([bottom, np.repeat(bottom[-1:], count - len(bottom), axis=0)])
    return np.concatenate([top, bottom])


def make_scene(
    objects: Sequence[Primitives | Slabs],
    threat: Slabs | Assembly | None = None,
    threat_name: str | None = None,
    pad: bool = False,
    layout: Layout | None = None,
) -> Scene:
    """Group objects (and an optional threat slab) into a renderable `Scene`.

    Members are grouped by bounding radius (each group is rendered in windows of one size)
    and, for slabs, by texture shape and samples.

    **Arguments:**

    - `objects`: `Primitives` and `Slabs` (each may hold several members).
    - `threat`: a `Slabs` of one member or an `Assembly` (a threat family's member), whose
      box `threat_box` reports.
    - `threat_name`: a label for the threat ("handgun", "razor_blade", ...; an assembly's
      family by default).
    - `pad`: pad every group to a power-of-two count with zero-density placeholders (skipped
      when rendering) and include every primitive size class, so that scenes of similar
      content often share one compiled renderer.
    - `layout`: a `Layout` of fixed group capacities and reaches (overrides `pad`): scenes
      built with one layout render with one compiled renderer as long as their groups fit.

    **Returns:** a `Scene`.
    """
    if layout is not None and not isinstance(layout, Layout):
        raise TypeError(f"layout: expected a Layout or None, got {type(layout).__name__}")
    members = []
    for obj in objects:
        if not isinstance(obj, (Primitives, Slabs)):
            raise TypeError(f"objects: expected Primitives or Slabs, got {type(obj).__name__}")
        members += _members(obj)
    grouped: dict = {}
    if layout is not None:
        for key in layout.capacities:
            grouped[key] = []
    elif pad:
        for limit in _BOUND_CLASSES:
            grouped[("p", False, limit)] = []
    for key, m in members:
        grouped.setdefault(key, []).append(m)
    capacities = {} if layout is None else layout.capacities
    min_reach = {} if layout is None else layout.reach
    groups = tuple(
        _build_group(k, grouped[k], pad, capacities.get(k), min_reach.get(k))
        for k in sorted(grouped, key=str)
    )
    radius = 0.0
    for _, m in members:
        radius = max(radius, float(np.linalg.norm(m["center"])) + m["bound"])
    outline = None
    if isinstance(threat, Assembly):
        threat, threat_name = _scene_assembly(threat, threat_name, layout)
        radius = max(radius, threat.reach)
    elif threat is not None:
        if not isinstance(threat, Slabs) or threat.center.shape[0] != 1:
            raise ValueError("threat: expected a Slabs of exactly one member or an Assembly")
        ((_, tm),) = _members(threat)
        reach = float(np.linalg.norm(tm["center"])) + tm["bound"]
        radius = max(radius, reach)
        fields = ("center", "angles", "half_size", "thickness", "texture", "material", "density")
        fields += ("relief",)
        if layout is None:
            bound = 8.0 * math.ceil(tm["bound"] / 8.0)
        else:
            bound = next((b for b in _THREAT_BOUNDS if tm["bound"] <= b), None)
            bound = 64.0 * math.ceil(tm["bound"] / 64.0) if bound is None else bound
        threat = Slabs(
            samples=threat.samples,
            bound=bound,
            reach=_at_least(
                reach + 8.0, None if layout is None else layout.threat_reach, _RADIUS_STEP_MM
            ),
            **{name: getattr(threat, name) for name in fields},
        )
        per_face = None if layout is None else layout.outline
        outline = jnp.asarray(_outline(threat, per_face), dtype=threat.center.dtype)
    radius = _at_least(radius, None if layout is None else layout.radius, _RADIUS_STEP_MM)
    return Scene(
        groups=groups,
        threat=threat,
        threat_outline=outline,
        threat_name=threat_name,
        radius=radius,
    )


def _scene_assembly(threat: Assembly, threat_name, layout):
    """An assembly threat with its reach (static) set for `make_scene`, and its name.

    The reach is the distance of its centre plus the family's radius, rounded up as a slab
    threat's (to the layout's threat reach when that is larger), so that every member of a
    family at a given centre, and every member in a bag of one layout, shares one compiled
    renderer.
    """
    center = np.asarray(threat.center, dtype=float)
    if center.shape != (1, 3) or not np.all(np.isfinite(center)):
        raise ValueError(f"threat: expected an Assembly with a finite (1, 3) center, got {center}")
    reach = float(np.linalg.norm(center[0])) + threat.radius
    floor = None if layout is None else layout.threat_reach
    reach = _at_least(reach + 8.0, floor, _RADIUS_STEP_MM)
    name = threat.family if threat_name is None else threat_name
    return dataclasses.replace(threat, reach=reach), name
