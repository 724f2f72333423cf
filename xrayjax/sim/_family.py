"""Parametric threat families: handguns (pistols and revolvers) and razor blades of true
shape and thickness, built from the twin's primitives and plates with xraylib materials.

A member of a family is an `Assembly` built from a fixed-length parameter vector by JAX code
without Python control flow on the values, so that every member of a family has the same
arrays and static fields: one compilation builds, renders and boxes them all. Draw a member
with `draw_threat(family, key)` (a `jax.random` key or an int seed), or build one from
chosen numbers with `threat_from_parameters`; `family_parameters` lists each number with its
range, unit and meaning.

**Frames.** A member's local frame is that of the twin's slab threats: x along the object's
length (a gun's bore, muzzle towards +x), y down (a gun's grip, a blade's width), z across
its thickness (the plate normal); the default pose shows it upright and face-on at stage
angle 0. The parts are built in a *build frame* (for a pistol: origin at the top of the
slide's rear face; for a revolver: at the top of the recoil shield's rear face; for a blade:
its centre), then shifted so that the local origin is the centre of the member's
axis-aligned box; `Assembly.parameters` holds the numbers, `Assembly.build_origin` the
build frame's origin in the local frame.

**Materials and thickness.** Parts are solids of their true thickness (`Primitives`: boxes
and cylinders; a blade is a steel plate of its true thickness with its slots and holes as
zero texture, its ground edges tapering linearly to zero thickness). Hollows (slide
channel, bore, chambers, ejection port, magazine, cartridge cases, openings) are carved by
parts of negative density lying inside their parent. Steel: the twin's "steel" (7.85
g/cm3); polymer frames: glass-fibre reinforced polyamide ("nylon" at 1.19 times 1.14 g/cm3
= 1.36 g/cm3, the density of PA6-GF30 in makers' data sheets); aluminium alloy frames:
"aluminium" at 2.81 g/cm3 (alloy 7075); wooden grip panels: "cellulose" at 0.43 times
1.5 g/cm3 = 0.64 g/cm3 (walnut, USDA Wood Handbook); polymer panels "nylon", rubber panels
"polyethylene" at 1.2 times 0.94 g/cm3 (1.13 g/cm3, a hydrocarbon rubber's density);
cartridges: "brass" cases, "lead" bullets. Where two solid parts meet they are summed, not
merged: the grip's top overlaps the frame, the trigger guard's top and rear overlap the frame
and the grip, and the trigger the guard, over a few millimetres (there the material counts
twice); every other part touches its neighbours without overlap.

**Dimensions** (mm unless stated; the ranges are ours, chosen to span the published sizes):

- Pistols: slide length 140-210, slide width 22-33, slide height 24-34, barrel 0.55-0.70 of
  the slide, giving an overall length of about 150-235 and a height of 95-150; service and
  compact pistols span this (makers' data: Glock 17 length 202, height 139, barrel 114;
  Glock 43 length 159; Colt M1911 length 216, barrel 127 (5 in); Beretta 92FS length 217;
  Walther PPK length 155). Grip rake 12-25 degrees from the perpendicular to the bore (the
  M1911's about 18, the Glock's about 22). Calibres from .380 ACP to .45 ACP (bullet
  diameter 9.02 to 11.48, case length 17.3 to 22.8, overall cartridge length 25.2 to 32.4:
  C.I.P. and SAAMI cartridge drawings), single- or double-stack steel magazines. Accessory
  rail slots 5.23 wide at 10.01 centres (MIL-STD-1913).
- Revolvers: barrels 51-127 (2 to 5 in), cylinder diameter 33-44 (Smith & Wesson J- to
  N-frames, about 33, 37, 40 and 44), cylinder length 36-45, 5 to 8 chambers of 9.1-11.6
  diameter (.38 Special / .357 Magnum to .44 Magnum), grip rake 18-35 degrees; overall
  length about 140-280 (Smith & Wesson's published lengths: about 160-175 for a 1.875 in
  J-frame, about 240 for a 4 in K-frame).
- Double-edge razor blades: 43 x 22 x 0.1 (the standard double-edge blade; makers' data of
  Gillette, Astra, Derby: 0.1 thick), with a central slot, its holes, lobes and teeth, and
  V notches in the short ends; ranges 42.5-43.5 x
  21.5-22.5 x 0.08-0.11. Single-edge blades: 38.1 x 19.05 x 0.23 (1.5 x 0.75 x 0.009 in,
  the "GEM" pattern) with a folded steel spine 2.5-4 high and 0.6-1.0 thick in all.
"""

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray

from ._assembly import Assembly, angles_of_rotation
from ._materials import material_index
from ._objects import KINDS, Primitives, Slabs


class FamilyParameter(NamedTuple):
    """One number of a threat family: its `name`, range `[low, high]`, `unit` and
    `meaning`. `draw_threat` draws it uniformly in its range; counts and choices (unit
    "count" / "choice") are the integer part of the number, flags ("flag") are on below the
    `meaning`'s stated probability."""

    name: str
    low: float
    high: float
    unit: str
    meaning: str


THREAT_FAMILIES = ("handgun", "razor_blade")
"""The threat families; their names are those of `THREATS`."""

_P = FamilyParameter
_HANDGUN = (
    _P("variant", 0.0, 1.0, "flag", "below 0.5: a pistol, else a revolver"),
    # pistols
    _P("pistol_slide_length", 140.0, 210.0, "mm", "slide length (front to rear)"),
    _P("pistol_slide_height", 24.0, 34.0, "mm", "slide height"),
    _P("pistol_slide_width", 22.0, 33.0, "mm", "slide width"),
    _P("pistol_slide_wall", 2.5, 5.0, "mm", "slide side wall (at most what the barrel leaves)"),
    _P("pistol_slide_top", 4.0, 7.0, "mm", "solid steel above the slide's channel"),
    _P("pistol_breech", 0.18, 0.28, "fraction", "solid breech block, of the slide length"),
    _P("pistol_front_wall", 6.0, 12.0, "mm", "slide's front wall around the muzzle"),
    _P("pistol_barrel", 0.55, 0.70, "fraction", "barrel length, of the slide length"),
    _P("pistol_calibre", 0.0, 1.0, "fraction", "0: .380 ACP, 1: .45 ACP, linear between"),
    _P("pistol_barrel_wall", 1.5, 2.8, "mm", "barrel wall at the muzzle"),
    _P("pistol_port_position", 0.30, 0.45, "fraction", "ejection port's rear, of the slide"),
    _P("pistol_port_length", 22.0, 36.0, "mm", "ejection port length"),
    _P("pistol_serrations", 0.0, 11.0, "count", "rear slide serrations (0-10)"),
    _P("pistol_serration_pitch", 2.5, 4.0, "mm", "serration pitch"),
    _P("pistol_serration_depth", 0.8, 1.5, "mm", "serration depth"),
    _P("pistol_front_sight_height", 3.0, 6.0, "mm", "front sight height"),
    _P("pistol_front_sight_length", 5.0, 9.0, "mm", "front sight length"),
    _P("pistol_rear_sight_height", 4.0, 7.0, "mm", "rear sight height"),
    _P("pistol_rear_sight_length", 7.0, 12.0, "mm", "rear sight length"),
    _P("pistol_rear_sight_width", 0.6, 0.9, "fraction", "rear sight width, of the slide's"),
    _P("pistol_notch_depth", 1.5, 3.0, "mm", "rear sight notch depth (3 mm wide)"),
    _P("pistol_frame", 0.0, 3.0, "choice", "frame material: 0 steel, 1 aluminium, 2 polymer"),
    _P("pistol_frame_height", 12.0, 20.0, "mm", "frame (dust cover) height below the slide"),
    _P("pistol_frame_width", 0.9, 1.05, "fraction", "frame width, of the slide's"),
    _P("pistol_dust_cover", 0.70, 0.95, "fraction", "frame's front end, of the slide length"),
    _P("pistol_tang", 4.0, 12.0, "mm", "frame tang behind the slide"),
    _P("pistol_rail_slots", 0.0, 5.0, "count", "accessory rail slots (0-4)"),
    _P("pistol_grip_angle", 12.0, 25.0, "deg", "grip rake from the perpendicular to the bore"),
    _P("pistol_grip_length", 55.0, 95.0, "mm", "grip length along its axis"),
    _P("pistol_grip_depth", 42.0, 56.0, "mm", "grip depth (front to back)"),
    _P("pistol_grip_width", 24.0, 34.0, "mm", "grip width (at least the magazine's + 4)"),
    _P("pistol_grip_offset", 5.0, 25.0, "mm", "grip's rear top ahead of the slide's rear"),
    _P("pistol_grip_panels", 0.0, 3.0, "choice", "metal frames' panels: wood, polymer, rubber"),
    _P("pistol_panel_thickness", 2.5, 4.5, "mm", "grip panel thickness"),
    _P("pistol_screw_radius", 2.0, 3.5, "mm", "grip screw head radius"),
    _P("pistol_double_stack", 0.0, 1.0, "flag", "below 0.6: a double-stack magazine"),
    _P("pistol_magazine_wall", 0.6, 1.0, "mm", "magazine wall"),
    _P("pistol_baseplate", 3.0, 7.0, "mm", "magazine baseplate thickness"),
    _P("pistol_loaded", 0.0, 1.0, "flag", "below 0.3: cartridges in the magazine"),
    _P("pistol_rounds", 1.0, 9.0, "count", "cartridges in view (1-8) when loaded"),
    _P("pistol_guard_length", 26.0, 34.0, "mm", "trigger guard opening length"),
    _P("pistol_guard_height", 16.0, 22.0, "mm", "trigger guard opening height"),
    _P("pistol_guard_wall", 3.0, 5.0, "mm", "trigger guard wall"),
    _P("pistol_guard_width", 8.0, 13.0, "mm", "trigger guard width"),
    _P("pistol_hammer", 0.0, 1.0, "flag", "below 0.5: an exposed hammer, else a striker"),
    _P("pistol_hammer_top", -3.0, 4.0, "mm", "hammer's top below the slide's top"),
    _P("pistol_hammer_thickness", 6.0, 10.0, "mm", "hammer thickness (front to back)"),
    _P("pistol_hammer_spur", 3.0, 8.0, "mm", "hammer spur length"),
    # revolvers
    _P("revolver_barrel_length", 51.0, 127.0, "mm", "barrel length ahead of the cylinder"),
    _P("revolver_barrel_wall", 3.0, 5.5, "mm", "barrel wall"),
    _P("revolver_cylinder_radius", 16.5, 22.0, "mm", "cylinder radius"),
    _P("revolver_cylinder_length", 36.0, 45.0, "mm", "cylinder length"),
    _P("revolver_chambers", 5.0, 9.0, "count", "chambers (5-8)"),
    _P("revolver_chamber_diameter", 9.1, 11.6, "mm", "chamber diameter (at most what fits)"),
    _P("revolver_cylinder_wall", 1.2, 2.5, "mm", "cylinder wall outside the chambers"),
    _P("revolver_frame_width", 25.0, 33.0, "mm", "frame width at the recoil shield"),
    _P("revolver_strap_height", 5.0, 9.0, "mm", "top strap height"),
    _P("revolver_strap_width", 11.0, 16.0, "mm", "top strap width"),
    _P("revolver_shield_length", 10.0, 16.0, "mm", "recoil shield length"),
    _P("revolver_boss_length", 10.0, 18.0, "mm", "frame boss ahead of the cylinder"),
    _P("revolver_bottom_height", 6.0, 10.0, "mm", "frame height below the cylinder"),
    _P("revolver_tang", 9.0, 15.0, "mm", "frame behind the recoil shield"),
    _P("revolver_underlug", 0.0, 1.0, "flag", "below 0.4: a full barrel underlug"),
    _P("revolver_lug_height", 6.0, 10.0, "mm", "underlug height (at least the ejector's)"),
    _P("revolver_lug_width", 8.0, 12.0, "mm", "underlug width"),
    _P("revolver_front_sight_height", 4.0, 8.0, "mm", "front sight height"),
    _P("revolver_front_sight_length", 8.0, 18.0, "mm", "front sight length"),
    _P("revolver_hammer", 0.0, 1.0, "flag", "at or above 0.2: an exposed hammer"),
    _P("revolver_hammer_top", -8.0, 0.0, "mm", "hammer's top below the strap's top"),
    _P("revolver_hammer_thickness", 7.0, 9.0, "mm", "hammer thickness (front to back)"),
    _P("revolver_hammer_spur", 6.0, 12.0, "mm", "hammer spur length"),
    _P("revolver_grip_angle", 18.0, 35.0, "deg", "grip rake from the perpendicular to the bore"),
    _P("revolver_grip_offset", 4.0, 16.0, "mm", "grip's rear top behind the frame's rear"),
    _P("revolver_grip_length", 65.0, 100.0, "mm", "grip length along its axis"),
    _P("revolver_grip_depth", 30.0, 44.0, "mm", "grip depth (front to back)"),
    _P("revolver_grip_width", 28.0, 38.0, "mm", "grip width over the panels"),
    _P("revolver_grip_frame_width", 10.0, 14.0, "mm", "steel grip frame width"),
    _P("revolver_grip_frame_depth", 0.5, 0.7, "fraction", "steel grip frame depth, of the grip"),
    _P("revolver_grip_slot", 0.0, 1.0, "flag", "below 0.6: an opening in the grip frame"),
    _P("revolver_grip_panels", 0.0, 3.0, "choice", "grip panels: wood, polymer, rubber"),
    _P("revolver_screw_radius", 2.5, 4.0, "mm", "grip screw head radius"),
    _P("revolver_loaded", 0.0, 1.0, "flag", "below 0.3: cartridges in the chambers"),
    _P("revolver_guard_length", 24.0, 32.0, "mm", "trigger guard opening length"),
    _P("revolver_guard_height", 16.0, 22.0, "mm", "trigger guard opening height"),
    _P("revolver_guard_wall", 3.0, 5.0, "mm", "trigger guard wall"),
    _P("revolver_guard_width", 7.0, 10.0, "mm", "trigger guard width"),
)
_RAZOR = (
    _P("variant", 0.0, 1.0, "flag", "below 0.5: a double-edge blade, else a single-edge one"),
    _P("double_length", 42.5, 43.5, "mm", "double-edge blade length"),
    _P("double_width", 21.5, 22.5, "mm", "double-edge blade width"),
    _P("double_thickness", 0.08, 0.11, "mm", "double-edge blade thickness"),
    _P("double_chamfer", 1.0, 3.0, "mm", "corner chamfers (45 degrees)"),
    _P("double_notch_depth", 0.0, 3.0, "mm", "V notches in the short ends"),
    _P("double_notch_height", 1.0, 2.5, "mm", "half height of the notches"),
    _P("double_slot_length", 24.0, 34.0, "mm", "central slot length"),
    _P("double_slot_width", 0.8, 2.2, "mm", "central slot width"),
    _P("double_end_holes", 1.0, 2.2, "mm", "radius of the holes at the slot's ends"),
    _P("double_centre_hole", 0.0, 3.4, "mm", "radius of the centre hole (below 0.8: none)"),
    _P("double_lobes", 0.0, 5.0, "count", "pairs of round lobes along the slot (0-4)"),
    _P("double_lobe_radius", 1.0, 2.4, "mm", "lobe radius"),
    _P("double_teeth", 0.0, 13.0, "count", "triangular teeth along each side of the slot (0-12)"),
    _P("double_tooth_height", 0.4, 1.2, "mm", "tooth height beyond the slot's edge"),
    _P("double_bevel", 0.6, 1.5, "mm", "width over which each edge tapers to zero"),
    _P("single_length", 37.5, 39.0, "mm", "single-edge blade length"),
    _P("single_width", 18.5, 19.5, "mm", "single-edge blade width, spine included"),
    _P("single_thickness", 0.20, 0.25, "mm", "single-edge blade thickness"),
    _P("single_spine_height", 2.5, 4.0, "mm", "spine height"),
    _P("single_spine_thickness", 0.6, 1.0, "mm", "spine thickness"),
    _P("single_chamfer", 0.0, 2.0, "mm", "chamfers of the edge's corners"),
    _P("single_hole", 0.0, 1.0, "flag", "below 0.3: a round hole in the blade"),
    _P("single_hole_radius", 1.0, 2.5, "mm", "hole radius"),
    _P("single_bevel", 0.8, 1.5, "mm", "width over which the edge tapers to zero"),
)
_TABLES = {"handgun": _HANDGUN, "razor_blade": _RAZOR}

# Every part of a member lies within this distance (mm) of its centre (checked per member).
_RADIUS = {"handgun": 160.0, "razor_blade": 32.0}
# The blade's plate: texture shape (0.14 x 0.15 mm texels), half size (mm), samples, bound.
_BLADE_TEXTURE = (160, 320)
_BLADE_HALF = (23.0, 12.0)
_BLADE_SAMPLES = 8
_BLADE_BOUND = 32.0
# Texture samples per texel side when rasterising a blade (area coverage).
_SUPERSAMPLE = 3
# Cylinders along x: local z to x.
_ALONG_X = ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0))


def _check_family(family):
    if family not in _TABLES:
        raise ValueError(f"family: expected one of {THREAT_FAMILIES}, got {family!r}")


def family_parameters(family: str) -> tuple[FamilyParameter, ...]:
    """The numbers a member of `family` is built from, in the order of its parameter
    vector: name, range, unit and meaning (see the module's docstring for the sources of
    the ranges)."""
    _check_family(family)
    return _TABLES[family]


def parameter_index(family: str, name: str) -> int:
    """The position of parameter `name` in `family`'s parameter vector."""
    names = [p.name for p in family_parameters(family)]
    if name not in names:
        raise ValueError(f"name: {family} has no parameter {name!r}; expected one of {names}")
    return names.index(name)


def draw_parameters(family: str, key: PRNGKeyArray | int) -> Float[Array, " p"]:
    """A parameter vector of `family`, each number uniform in its range. Jittable (for a
    key); the same key or seed gives the same vector.

    **Arguments:** `family`: one of `THREAT_FAMILIES`; `key`: a `jax.random` key or an int
    seed.

    **Returns:** `(len(family_parameters(family)),)` parameters.
    """
    table = family_parameters(family)
    key = _as_key(key)
    dtype = jnp.result_type(float)
    low = jnp.asarray([p.low for p in table], dtype)
    high = jnp.asarray([p.high for p in table], dtype)
    u = jax.random.uniform(key, (len(table),), dtype)
    # a count's or choice's upper end is exclusive
    return low + u * (high - low) * (1.0 - 1e-9)


def _as_key(key):
    if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
        return jax.random.key(int(key))
    if isinstance(key, jax.Array) and (
        jnp.issubdtype(key.dtype, jax.dtypes.prng_key)
        or (key.dtype == jnp.uint32 and key.shape == (2,))
    ):
        return key
    raise TypeError(f"key: expected a jax.random key or an int seed, got {type(key).__name__}")


def with_parameters(family: str, parameters: Float[ArrayLike, " p"], **values) -> Array:
    """`parameters` with the named numbers replaced (e.g. `pistol_slide_width=30.0`);
    a value outside its range is allowed only where the geometry stays valid."""
    out = _check_parameters(family, parameters)
    for name, value in values.items():
        out = out.at[parameter_index(family, name)].set(value)
    return out


def _check_parameters(family, parameters):
    table = family_parameters(family)
    p = jnp.asarray(parameters)
    if p.shape != (len(table),):
        raise ValueError(f"parameters: expected shape ({len(table)},) for {family}, got {p.shape}")
    if not jnp.issubdtype(p.dtype, jnp.floating):
        p = p.astype(jnp.result_type(float))
    if not isinstance(p, jax.core.Tracer) and not bool(jnp.all(jnp.isfinite(p))):
        raise ValueError("parameters: expected finite values")
    return p


def draw_threat(
    family: str,
    key: PRNGKeyArray | int,
    center=(0.0, 0.0, 0.0),
    angles=(-math.pi / 2, 0.0, 0.0),
) -> Assembly:
    """A member of `family` drawn at random (`draw_parameters`), posed at `center` (mm)
    and `angles` (rad; the default shows it upright and face-on at stage angle 0).

    The same key or seed gives the same member; every member of a family has the same
    array shapes and static fields, so one compiled renderer draws them all.

    **Returns:** an `Assembly` (pass it as `make_scene`'s or `make_bag`'s threat).
    """
    return threat_from_parameters(family, draw_parameters(family, key), center, angles)


def threat_from_parameters(
    family: str,
    parameters: Float[ArrayLike, " p"],
    center=(0.0, 0.0, 0.0),
    angles=(-math.pi / 2, 0.0, 0.0),
) -> Assembly:
    """The member of `family` with the given parameter vector (see `family_parameters`),
    posed at `center` (mm) and `angles` (rad).

    Jittable in `parameters`, `center` and `angles` (one compilation for every member);
    when they are concrete the member is checked: every part within its size class (the
    renderer's window) and within the family's radius of the member's centre. Numbers
    outside their ranges are allowed as long as the parts stay within those bounds.

    **Returns:** an `Assembly`.
    """
    p = _check_parameters(family, parameters)
    dtype = p.dtype
    center = jnp.asarray(center, dtype).reshape(-1)
    angles = jnp.asarray(angles, dtype).reshape(-1)
    if center.shape != (3,) or angles.shape != (3,):
        raise ValueError(
            f"center, angles: expected shape (3,) each, got {center.shape} and {angles.shape}"
        )
    member = _build(family, p, center, angles)
    if not any(isinstance(x, jax.core.Tracer) for x in (p, center, angles)):
        _validate(member, family)
    return member


@eqx.filter_jit
def _build(family, p, center, angles):
    parts = _Parts(p.dtype)
    if family == "handgun":
        named = {spec.name: p[i] for i, spec in enumerate(_HANDGUN)}
        revolver = named["variant"] >= 0.5
        _pistol(parts, named, jnp.where(revolver, 0.0, 1.0).astype(p.dtype))
        _revolver(parts, named, jnp.where(revolver, 1.0, 0.0).astype(p.dtype))
        plates = ()
    else:
        named = {spec.name: p[i] for i, spec in enumerate(_RAZOR)}
        plates = (_blade(parts, named),)
    return parts.assemble(family, p, plates, center, angles)


class _Parts:
    """Accumulates the parts of a member, by size class (the bound of its group)."""

    def __init__(self, dtype):
        self.dtype = dtype
        self.rows: dict[float, list] = {}

    def vec(self, *xs):
        return jnp.stack([jnp.asarray(x, self.dtype) for x in xs])

    def add(self, bound, kind, center, half, material, density, rotation=None, frame=None):
        center = self.vec(*center)
        half = self.vec(*half)
        R = jnp.eye(3, dtype=self.dtype) if rotation is None else jnp.asarray(rotation, self.dtype)
        if frame is not None:
            origin, F = frame
            center = origin + F @ center
            R = F @ R
        self.rows.setdefault(float(bound), []).append(
            {
                "kind": KINDS.index(kind),
                "center": center,
                "R": R,
                "half": half,
                "material": jnp.asarray(material, jnp.int32),
                "density": jnp.asarray(density, self.dtype),
            }
        )

    def span(self, bound, x, y, z, material, density, frame=None):
        """A box from its ranges along the (build or sub-) frame's axes."""
        self.add(
            bound,
            "box",
            ((x[0] + x[1]) / 2, (y[0] + y[1]) / 2, (z[0] + z[1]) / 2),
            ((x[1] - x[0]) / 2, (y[1] - y[0]) / 2, (z[1] - z[0]) / 2),
            material,
            density,
            frame=frame,
        )

    def rod_x(self, bound, x, y, z, radius, material, density, frame=None):
        """A cylinder along x from `x[0]` to `x[1]`, its axis at (y, z)."""
        self.add(
            bound,
            "cylinder",
            ((x[0] + x[1]) / 2, y, z),
            (radius, radius, (x[1] - x[0]) / 2),
            material,
            density,
            rotation=_ALONG_X,
            frame=frame,
        )

    def disc_z(self, bound, x, y, z, radii, material, density, frame=None):
        """An (elliptical) cylinder along z from `z[0]` to `z[1]`, its axis at (x, y)."""
        self.add(
            bound,
            "cylinder",
            (x, y, (z[0] + z[1]) / 2),
            (radii[0], radii[1], (z[1] - z[0]) / 2),
            material,
            density,
            frame=frame,
        )

    def assemble(self, family, p, plates, center, angles):
        dtype = self.dtype
        groups = []
        for bound in sorted(self.rows):
            rows = self.rows[bound]
            groups.append(
                {
                    "bound": bound,
                    "kind": jnp.asarray([r["kind"] for r in rows], jnp.int32),
                    "center": jnp.stack([r["center"] for r in rows]),
                    "R": jnp.stack([r["R"] for r in rows]),
                    "half": jnp.stack([r["half"] for r in rows]),
                    "material": jnp.stack([r["material"] for r in rows]),
                    "density": jnp.stack([r["density"] for r in rows]),
                }
            )
        # the local box of every solid part, to centre the member on it
        lo = jnp.full((3,), jnp.inf, dtype)
        hi = jnp.full((3,), -jnp.inf, dtype)
        for g in groups:
            ext = jax.vmap(_primitive_local_extent)(g["kind"], g["R"], g["half"])
            keep = (g["density"] > 0)[:, None]
            lo = jnp.minimum(lo, jnp.min(jnp.where(keep, g["center"] - ext, jnp.inf), axis=0))
            hi = jnp.maximum(hi, jnp.max(jnp.where(keep, g["center"] + ext, -jnp.inf), axis=0))
        for plate in plates:
            pts = plate["corners"]
            z = plate["thickness"] / 2
            lo = jnp.minimum(lo, jnp.concatenate([jnp.min(pts, axis=0), -z[None]]))
            hi = jnp.maximum(hi, jnp.concatenate([jnp.max(pts, axis=0), z[None]]))
        mid = (lo + hi) / 2
        radius = _RADIUS[family]
        parts, outlines = [], []
        for plate in plates:
            parts.append(
                Slabs(
                    center=(-mid)[None, :],
                    angles=jnp.zeros((1, 3), dtype),
                    half_size=jnp.asarray(_BLADE_HALF, dtype)[None, :],
                    thickness=plate["thickness"][None],
                    texture=plate["texture"][None],
                    material=jnp.asarray([material_index("steel")], jnp.int32),
                    density=jnp.ones((1,), dtype),
                    samples=_BLADE_SAMPLES,
                    bound=_BLADE_BOUND,
                    reach=radius,
                )
            )
            outlines.append(plate["outline"][None] - mid[None, None, :2])
        for g in groups:
            n = g["kind"].shape[0]
            parts.append(
                Primitives(
                    kind=g["kind"],
                    center=g["center"] - mid[None, :],
                    angles=jax.vmap(angles_of_rotation)(g["R"]),
                    size=jnp.maximum(g["half"], 1e-3),
                    wall=jnp.zeros((n,), dtype),
                    material=g["material"],
                    density=g["density"],
                    bound=g["bound"],
                    reach=radius,
                )
            )
            outlines.append(None)
        return Assembly(
            center=center[None, :],
            angles=angles[None, :],
            parts=tuple(parts),
            outlines=tuple(outlines),
            half_extent=(hi - lo) / 2,
            parameters=p,
            build_origin=-mid,
            family=family,
            radius=radius,
            reach=radius,
        )


def _primitive_local_extent(kind, R, half):
    """Half sizes along the frame's axes of the box holding a part (`R`: part to frame)."""
    box = jnp.abs(R) @ half
    ellipsoid = jnp.sqrt(jnp.sum((R * half[None, :]) ** 2, axis=1))
    disc = jnp.sqrt((R[:, 0] * half[0]) ** 2 + (R[:, 1] * half[1]) ** 2)
    cylinder = jnp.abs(R[:, 2]) * half[2] + disc
    return jnp.where(kind == 0, ellipsoid, jnp.where(kind == 2, cylinder, box))


def _choose(values, index, dtype=None):
    table = jnp.asarray(values, dtype)
    return table[jnp.clip(index, 0, len(values) - 1)]


def _floor(x):
    return jnp.floor(x).astype(jnp.int32)


def _rot_z(theta, dtype):
    c, s = jnp.cos(theta), jnp.sin(theta)
    zero, one = jnp.zeros((), dtype), jnp.ones((), dtype)
    return jnp.stack(
        [jnp.stack([c, -s, zero]), jnp.stack([s, c, zero]), jnp.stack([zero, zero, one])]
    )


_STEEL = material_index("steel")
_BRASS = material_index("brass")
_LEAD = material_index("lead")
# Frame materials (steel, aluminium alloy, glass-filled polyamide) and their relative
# densities; grip panels (walnut, polymer, rubber).
_FRAMES = (material_index("steel"), material_index("aluminium"), material_index("nylon"))
_FRAME_DENSITY = (1.0, 2.81 / 2.70, 1.19)
_PANELS = (material_index("cellulose"), material_index("nylon"), material_index("polyethylene"))
_PANEL_DENSITY = (0.43, 1.0, 1.2)


def _cartridge(parts, frame, rear, y, z, case_d, case_len, oal, bullet_d, on):
    """A cartridge along the frame's x axis (head at `rear`): a brass case (hollow behind
    its mouth) with a lead bullet seated in it."""
    r = case_d / 2
    inner = r - 0.45
    bullet_r = jnp.minimum(bullet_d / 2, inner - 0.05)
    parts.rod_x(16, (rear, rear + case_len), y, z, r, _BRASS, on, frame)
    parts.rod_x(16, (rear + 1.2, rear + case_len), y, z, inner, _BRASS, -on, frame)
    seat = 0.3 * case_len
    parts.rod_x(16, (rear + case_len - seat, rear + oal), y, z, bullet_r, _LEAD, on, frame)


def _guard(parts, x_rear, y_top, length, height, wall, width, material, density):
    """A trigger guard below `y_top`: an elliptical ring (along z) whose opening's top
    touches `y_top` and whose opening's rear is at `x_rear`; returns the opening's centre
    and semi-axes."""
    a, b = length / 2, height / 2
    xc, yc = x_rear + a, y_top + b
    z = (-width / 2, width / 2)
    parts.disc_z(40, xc, yc, z, (a + wall, b + wall), material, density)
    parts.disc_z(40, xc, yc, z, (a, b), material, -density)
    return xc, yc, a, b


def _pistol(parts, p, on):
    dtype = parts.dtype
    L = p["pistol_slide_length"]
    H = p["pistol_slide_height"]
    W = p["pistol_slide_width"]
    cal = p["pistol_calibre"]
    bullet_d = 9.02 + cal * (11.48 - 9.02)
    case_d = 9.93 + cal * (12.01 - 9.93)
    case_len = 17.27 + cal * (22.81 - 17.27)
    oal = 25.2 + cal * (32.39 - 25.2)
    bore_r = bullet_d / 2
    top = p["pistol_slide_top"]
    barrel_r = jnp.minimum(
        bore_r + p["pistol_barrel_wall"], jnp.minimum(W / 2 - 2.3, (H - top - 0.6) / 2)
    )
    wall = jnp.minimum(p["pistol_slide_wall"], W / 2 - barrel_r - 0.3)
    inner = W / 2 - wall
    y_ax = top + 0.3 + barrel_r
    x_b = p["pistol_breech"] * L
    fw = p["pistol_front_wall"]
    Lb = jnp.minimum(p["pistol_barrel"] * L, L - x_b - 1.0)
    steel = _STEEL

    # slide: solid top and breech block, a channel open below holding barrel and guide rod
    parts.span(120, (0.0, L), (0.0, H), (-W / 2, W / 2), steel, on)
    parts.span(120, (x_b, L - fw), (top, H), (-inner, inner), steel, -on)
    parts.rod_x(16, (L - fw, L), y_ax, 0.0, barrel_r, steel, -on)
    parts.rod_x(120, (L - Lb, L), y_ax, 0.0, barrel_r, steel, on)
    parts.rod_x(120, (L - Lb, L), y_ax, 0.0, bore_r, steel, -on)
    room = H - (y_ax + barrel_r) - 0.3
    r_rod = jnp.clip(room / 2 - 0.2, 0.5, 3.0)
    rod_on = on * jnp.where(room >= 2.5, 1.0, 0.0).astype(dtype)
    y_rod = y_ax + barrel_r + 0.2 + r_rod
    parts.rod_x(120, (x_b + 8.0, L - fw), y_rod, 0.0, r_rod, steel, rod_on)
    # ejection port through the right wall and the right half of the top
    xp0 = jnp.maximum(x_b + 3.0, p["pistol_port_position"] * L)
    xp1 = jnp.minimum(xp0 + p["pistol_port_length"], L - fw - 3.0)
    parts.span(40, (xp0, xp1), (top, y_ax + barrel_r), (inner, W / 2), steel, -on)
    parts.span(40, (xp0, xp1), (0.0, top), (0.0, W / 2), steel, -on)
    # rear serrations on both sides of the breech block
    pitch = p["pistol_serration_pitch"]
    depth = p["pistol_serration_depth"]
    n_serrations = _floor(p["pistol_serrations"])
    for k in range(10):
        x0 = 3.0 + k * pitch
        x1 = x0 + 0.45 * pitch
        active = (k < n_serrations) & (x1 <= x_b - 2.0)
        d = on * jnp.where(active, 1.0, 0.0).astype(dtype)
        parts.span(16, (x0, x1), (2.5, H - 2.5), (W / 2 - depth, W / 2), steel, -d)
        parts.span(16, (x0, x1), (2.5, H - 2.5), (-W / 2, -(W / 2 - depth)), steel, -d)
    # sights
    fl, fh = p["pistol_front_sight_length"], p["pistol_front_sight_height"]
    parts.span(16, (L - 4.0 - fl, L - 4.0), (-fh, 0.0), (-1.75, 1.75), steel, on)
    rl, rh = p["pistol_rear_sight_length"], p["pistol_rear_sight_height"]
    rw = p["pistol_rear_sight_width"] * W
    notch = jnp.minimum(p["pistol_notch_depth"], rh - 1.0)
    parts.span(40, (4.0, 4.0 + rl), (-rh, 0.0), (-rw / 2, rw / 2), steel, on)
    parts.span(16, (4.0, 4.0 + rl), (-rh, -rh + notch), (-1.5, 1.5), steel, -on)

    # frame: material, hammer, tang, dust cover
    kind = _floor(p["pistol_frame"])
    frame_mat = _choose(_FRAMES, kind, jnp.int32)
    frame_density = on * _choose(_FRAME_DENSITY, kind, dtype)
    metal = jnp.where(kind < 2, 1.0, 0.0).astype(dtype)
    hammer = on * jnp.where(p["pistol_hammer"] < 0.5, 1.0, 0.0).astype(dtype)
    ht = p["pistol_hammer_thickness"]
    tang = jnp.maximum(p["pistol_tang"], hammer * (ht + p["pistol_hammer_spur"] + 1.0))
    Hf = p["pistol_frame_height"]
    Wf = p["pistol_frame_width"] * W
    y_fb = H + Hf
    h_top = p["pistol_hammer_top"]
    parts.span(40, (-ht - 0.3, -0.3), (h_top, H), (-3.5, 3.5), steel, hammer)
    spur = p["pistol_hammer_spur"]
    parts.span(16, (-ht - 0.3 - spur, -ht - 0.3), (h_top, h_top + 4.0), (-3.5, 3.5), steel, hammer)

    # magazine (in the grip), sized by the cartridge
    mw = p["pistol_magazine_wall"]
    double = p["pistol_double_stack"] < 0.6
    w_in = jnp.where(double, 1.7 * case_d, case_d + 0.4)
    wm = w_in + 2 * mw
    dm = oal + 1.0 + 2 * mw
    theta = jnp.deg2rad(p["pistol_grip_angle"])
    Dg = jnp.maximum(p["pistol_grip_depth"], dm + 6.0)
    Lg = p["pistol_grip_length"]
    panel = metal * p["pistol_panel_thickness"]
    core = jnp.maximum(p["pistol_grip_width"] / 2 - panel, wm / 2 + 1.5)
    sin, cos = jnp.sin(theta), jnp.cos(theta)
    lift = jnp.minimum(Dg / 2 * sin, Hf - Dg / 2 * sin)
    x_rear_top = p["pistol_grip_offset"]
    top_c = parts.vec(x_rear_top + Dg / 2 * cos, y_fb - lift, 0.0)
    R = _rot_z(theta, dtype)
    grip = (top_c + R[:, 1] * (Lg / 2), R)
    frame_front = x_rear_top + Dg * cos
    # grip core (frame material) with its magazine well, panels and screws on metal frames
    parts.span(
        70, (-Dg / 2, Dg / 2), (-Lg / 2, Lg / 2), (-core, core), frame_mat, frame_density, grip
    )
    well_y = (-Lg / 2 + 2.0, Lg / 2)
    parts.span(70, (-dm / 2, dm / 2), well_y, (-wm / 2, wm / 2), frame_mat, -frame_density, grip)
    parts.span(70, (-dm / 2, dm / 2), well_y, (-wm / 2, wm / 2), steel, on, grip)
    mag_in_y = (well_y[0] + mw, well_y[1] - mw)
    parts.span(
        70, (-dm / 2 + mw, dm / 2 - mw), mag_in_y, (-wm / 2 + mw, wm / 2 - mw), steel, -on, grip
    )
    base_mat = jnp.where(kind == 2, _FRAMES[2], _STEEL).astype(jnp.int32)
    base_density = on * jnp.where(kind == 2, _FRAME_DENSITY[2], 1.0).astype(dtype)
    bx = jnp.minimum(dm / 2 + 2.0, Dg / 2)
    bz = jnp.minimum(wm / 2 + 1.5, core + panel)
    tb = p["pistol_baseplate"]
    parts.span(40, (-bx, bx), (Lg / 2, Lg / 2 + tb), (-bz, bz), base_mat, base_density, grip)
    panel_kind = _floor(p["pistol_grip_panels"])
    panel_mat = _choose(_PANELS, panel_kind, jnp.int32)
    panel_density = on * metal * _choose(_PANEL_DENSITY, panel_kind, dtype)
    px = (-Dg / 2 + 2.0, Dg / 2 - 2.0)
    py = (-Lg / 2 + 6.0, Lg / 2 - 3.0)
    rs = p["pistol_screw_radius"]
    for zs in ((core, core + panel), (-core - panel, -core)):
        parts.span(70, px, py, zs, panel_mat, panel_density, grip)
        for ys in (-Lg / 4, Lg / 4):
            parts.disc_z(16, 0.0, ys, zs, (rs, rs), panel_mat, -panel_density, grip)
            parts.disc_z(16, 0.0, ys, zs, (rs, rs), steel, on * metal, grip)
    # cartridges, staggered in two columns in a double-stack magazine
    loaded = on * jnp.where(p["pistol_loaded"] < 0.3, 1.0, 0.0).astype(dtype)
    n_rounds = _floor(p["pistol_rounds"])
    a = jnp.where(double, w_in / 2 - case_d / 2 - 0.05, 0.0)
    pitch_c = jnp.where(
        double,
        jnp.maximum(jnp.sqrt(jnp.maximum(case_d**2 - 4 * a * a, 0.0)) + 0.1, case_d / 2 + 0.05),
        case_d + 0.1,
    )
    rear = -dm / 2 + mw + 0.2
    for k in range(8):
        y = mag_in_y[0] + case_d / 2 + 0.05 + k * pitch_c
        z = a * (1.0 if k % 2 == 0 else -1.0)
        fits = (k < n_rounds) & (y + case_d / 2 <= mag_in_y[1])
        d = loaded * jnp.where(fits, 1.0, 0.0).astype(dtype)
        _cartridge(parts, grip, rear, y, z, case_d, case_len, oal, bullet_d, d)

    # trigger guard ahead of the grip, trigger in it; the dust cover reaches past the guard
    xc, yc, ga, gb = _guard(
        parts,
        frame_front + 0.5,
        y_fb,
        p["pistol_guard_length"],
        p["pistol_guard_height"],
        p["pistol_guard_wall"],
        p["pistol_guard_width"],
        frame_mat,
        frame_density,
    )
    guard_front = xc + ga + p["pistol_guard_wall"]
    x_df = jnp.clip(p["pistol_dust_cover"] * L, guard_front + 8.0, L - 2.0)
    parts.span(120, (-tang, x_df), (H, y_fb), (-Wf / 2, Wf / 2), frame_mat, frame_density)
    xt = xc - 0.25 * ga
    parts.span(16, (xt - 2.5, xt + 2.5), (y_fb, y_fb + 1.4 * gb), (-3.0, 3.0), steel, on)
    n_slots = _floor(p["pistol_rail_slots"])
    for k in range(4):
        x = x_df - 7.0 - 10.01 * k
        active = (k < n_slots) & (x - 2.615 >= guard_front + 1.0)
        d = frame_density * jnp.where(active, 1.0, 0.0).astype(dtype)
        parts.span(40, (x - 2.615, x + 2.615), (y_fb - 2.5, y_fb), (-Wf / 2, Wf / 2), frame_mat, -d)


def _revolver(parts, p, on):
    dtype = parts.dtype
    steel = _STEEL
    Rc = p["revolver_cylinder_radius"]
    Lc = p["revolver_cylinder_length"]
    n = _floor(p["revolver_chambers"])
    s = jnp.sin(jnp.pi / n.astype(dtype))
    wall_out = p["revolver_cylinder_wall"]
    r_ch = jnp.minimum(p["revolver_chamber_diameter"] / 2, ((Rc - wall_out) * s - 0.6) / (1.0 + s))
    R_p = Rc - wall_out - r_ch
    r_axle = jnp.minimum(3.2, R_p - r_ch - 1.0)
    axle_on = on * jnp.where(r_axle > 1.0, 1.0, 0.0).astype(dtype)
    hs = p["revolver_strap_height"]
    Lr = p["revolver_shield_length"]
    Wf = p["revolver_frame_width"]
    y_cyl = hs + 0.2 + Rc
    y_bot = y_cyl + Rc + 0.2 + p["revolver_bottom_height"]
    x_c0 = Lr + 0.2
    x_c1 = x_c0 + Lc
    x_cf = x_c1 + 0.2
    y_ax = y_cyl - R_p
    bore_r = r_ch - 0.15
    r_rod = 2.5
    r_b = jnp.minimum(bore_r + p["revolver_barrel_wall"], R_p - r_rod - 0.6)
    Lfb = p["revolver_boss_length"]
    Lb = p["revolver_barrel_length"]
    x_m = x_cf + Lb

    # frame: recoil shield, top strap, bottom with the crane, boss around the barrel
    parts.span(40, (0.0, Lr), (0.0, y_bot), (-Wf / 2, Wf / 2), steel, on)
    ws = p["revolver_strap_width"]
    parts.span(40, (Lr, x_cf), (0.0, hs), (-ws / 2, ws / 2), steel, on)
    parts.span(16, (Lr + 1.0, Lr + 9.0), (0.0, 1.5), (-1.4, 1.4), steel, -on)
    x_crane = x_cf + 0.6 * Lfb
    parts.span(40, (Lr, x_crane), (y_cyl + Rc + 0.2, y_bot), (-Wf / 2, Wf / 2), steel, on)
    y_ff = jnp.minimum(y_ax + r_b + 3.0, y_cyl - r_rod - 0.3)
    wb = 2 * r_b + 4.0
    parts.span(40, (x_cf, x_cf + Lfb), (0.0, y_ff), (-wb / 2, wb / 2), steel, on)
    parts.rod_x(40, (x_cf, x_cf + Lfb), y_ax, 0.0, r_b, steel, -on)
    # cylinder with its chambers and axle hole, cartridges when loaded
    parts.rod_x(40, (x_c0, x_c1), y_cyl, 0.0, Rc, steel, on)
    parts.rod_x(40, (x_c0, x_c1), y_cyl, 0.0, r_axle, steel, -axle_on)
    loaded = on * jnp.where(p["revolver_loaded"] < 0.3, 1.0, 0.0).astype(dtype)
    for k in range(8):
        phi = 2 * jnp.pi * k / n.astype(dtype)
        active = jnp.where(k < n, 1.0, 0.0).astype(dtype)
        y, z = y_cyl - R_p * jnp.cos(phi), R_p * jnp.sin(phi)
        parts.rod_x(40, (x_c0, x_c1), y, z, r_ch, steel, -on * active)
        case_d = 2 * r_ch - 0.3
        bullet_len = 0.45 * Lc
        parts.rod_x(40, (x_c0 + 0.1, x_c1 - 0.1), y, z, case_d / 2, _BRASS, loaded * active)
        inner = case_d / 2 - 0.45
        parts.rod_x(40, (x_c0 + 1.3, x_c1 - 0.1), y, z, inner, _BRASS, -loaded * active)
        parts.rod_x(
            40, (x_c1 - 0.1 - bullet_len, x_c1 - 0.1), y, z, inner - 0.05, _LEAD, loaded * active
        )
    # barrel and bore, underlug or ejector rod, front sight
    parts.rod_x(70, (x_cf, x_m), y_ax, 0.0, r_b, steel, on)
    parts.rod_x(70, (x_cf, x_m), y_ax, 0.0, bore_r, steel, -on)
    lug = on * jnp.where(p["revolver_underlug"] < 0.4, 1.0, 0.0).astype(dtype)
    h_lug = jnp.maximum(p["revolver_lug_height"], y_cyl + r_rod + 0.5 - (y_ax + r_b))
    wl = p["revolver_lug_width"]
    parts.span(
        70, (x_cf + Lfb, x_m - 2.0), (y_ax + r_b, y_ax + r_b + h_lug), (-wl / 2, wl / 2), steel, lug
    )
    rod_end = jnp.clip(jnp.minimum(0.8 * Lb, Lc + 4.0), Lfb + 1.0, Lb - 2.0)
    parts.rod_x(40, (x_c1, x_cf + Lfb), y_cyl, 0.0, r_rod, steel, on)
    parts.rod_x(70, (x_cf + Lfb, x_cf + rod_end), y_cyl, 0.0, r_rod, steel, on - lug)
    fl, fh = p["revolver_front_sight_length"], p["revolver_front_sight_height"]
    parts.span(
        16, (x_m - 3.0 - fl, x_m - 3.0), (y_ax - r_b - fh, y_ax - r_b), (-1.5, 1.5), steel, on
    )
    # hammer behind the recoil shield, the frame below it
    hammer = on * jnp.where(p["revolver_hammer"] >= 0.2, 1.0, 0.0).astype(dtype)
    ht = p["revolver_hammer_thickness"]
    spur = p["revolver_hammer_spur"]
    tang = jnp.maximum(p["revolver_tang"], ht + 1.0)
    h_top = p["revolver_hammer_top"]
    parts.span(40, (-ht - 0.3, -0.3), (h_top, y_cyl), (-3.5, 3.5), steel, hammer)
    parts.span(16, (-ht - 0.3 - spur, -ht - 0.3), (h_top, h_top + 4.0), (-3.5, 3.5), steel, hammer)
    parts.span(40, (-tang, 0.0), (y_cyl, y_bot), (-Wf / 2, Wf / 2), steel, on)
    # grip: a steel grip frame (with an opening) inside panels wrapping it, a screw
    theta = jnp.deg2rad(p["revolver_grip_angle"])
    sin, cos = jnp.sin(theta), jnp.cos(theta)
    Dg = p["revolver_grip_depth"]
    Lg = p["revolver_grip_length"]
    lift = jnp.minimum(Dg / 2 * sin, jnp.maximum(y_bot - y_cyl - Dg / 2 * sin - 0.5, 0.0))
    x_rear_top = -tang - p["revolver_grip_offset"]
    top_c = parts.vec(x_rear_top + Dg / 2 * cos, y_bot - lift, 0.0)
    R = _rot_z(theta, dtype)
    grip = (top_c + R[:, 1] * (Lg / 2), R)
    wc = p["revolver_grip_frame_width"] / 2
    Wg = jnp.maximum(p["revolver_grip_width"] / 2, wc + 4.0)
    dc = p["revolver_grip_frame_depth"] * Dg / 2
    parts.span(70, (-dc, dc), (-Lg / 2, Lg / 2), (-wc, wc), steel, on, grip)
    slot = on * jnp.where(p["revolver_grip_slot"] < 0.6, 1.0, 0.0).astype(dtype)
    parts.span(70, (-0.4 * dc, 0.4 * dc), (-0.25 * Lg, 0.3 * Lg), (-wc, wc), steel, -slot, grip)
    panel_kind = _floor(p["revolver_grip_panels"])
    panel_mat = _choose(_PANELS, panel_kind, jnp.int32)
    panel_density = on * _choose(_PANEL_DENSITY, panel_kind, dtype)
    parts.span(70, (dc, Dg / 2), (-Lg / 2, Lg / 2), (-wc, wc), panel_mat, panel_density, grip)
    parts.span(70, (-Dg / 2, -dc), (-Lg / 2, Lg / 2), (-wc, wc), panel_mat, panel_density, grip)
    rs = p["revolver_screw_radius"]
    for zs in ((wc, Wg), (-Wg, -wc)):
        parts.span(70, (-Dg / 2, Dg / 2), (-Lg / 2, Lg / 2), zs, panel_mat, panel_density, grip)
        parts.disc_z(16, 0.0, 0.0, zs, (rs, rs), panel_mat, -panel_density, grip)
        parts.disc_z(16, 0.0, 0.0, zs, (rs, rs), steel, on, grip)
    # trigger guard ahead of the grip, below the frame's bottom; trigger in it
    frame_front = x_rear_top + Dg * cos
    xc, yc, ga, gb = _guard(
        parts,
        jnp.maximum(frame_front + 0.5, Lr + 2.0),
        y_bot,
        p["revolver_guard_length"],
        p["revolver_guard_height"],
        p["revolver_guard_wall"],
        p["revolver_guard_width"],
        steel,
        on,
    )
    xt = xc - 0.25 * ga
    parts.span(16, (xt - 2.5, xt + 2.5), (y_bot, y_bot + 1.4 * gb), (-3.0, 3.0), steel, on)


def _blade(parts, p):
    """A razor blade's plate (texture, outline, thickness) and, for a single-edge blade,
    its spine (added to `parts`)."""
    dtype = parts.dtype
    single = p["variant"] >= 0.5
    rows, cols = _BLADE_TEXTURE
    hx, hy = _BLADE_HALF
    s = _SUPERSAMPLE
    u = (jnp.arange(cols * s, dtype=dtype) + 0.5) / (cols * s) * 2 * hx - hx
    v = (jnp.arange(rows * s, dtype=dtype) + 0.5) / (rows * s) * 2 * hy - hy
    X, Y = u[None, :], v[:, None]
    ax, ay = jnp.abs(X), jnp.abs(Y)

    # double-edge: chamfered rectangle, V notches, a slot with end holes, centre hole, lobes
    L2, W2 = p["double_length"] / 2, p["double_width"] / 2
    c = p["double_chamfer"]
    body = (ax <= L2) & (ay <= W2) & ((L2 - ax) + (W2 - ay) >= c)
    nd, nh = p["double_notch_depth"], p["double_notch_height"]
    notch = (ay < nh) & (L2 - ax < nd * (1.0 - ay / nh))
    sl, sw = p["double_slot_length"] / 2, p["double_slot_width"] / 2
    holes = (ax <= sl) & (ay <= sw)
    holes |= (ax - sl) ** 2 + Y**2 <= p["double_end_holes"] ** 2
    rc = p["double_centre_hole"]
    holes |= (X**2 + Y**2 <= rc**2) & (rc >= 0.8)
    n_lobes = _floor(p["double_lobes"])
    rl = p["double_lobe_radius"]
    for k in range(4):
        xk = (k + 1) * sl / (n_lobes.astype(dtype) + 1.0)
        holes |= ((ax - xk) ** 2 + Y**2 <= rl**2) & (k < n_lobes)
    # teeth: triangles on the slot's long edges, pointing away from it, at a regular pitch
    n_teeth = _floor(p["double_teeth"])
    pitch = 2 * sl / jnp.maximum(n_teeth.astype(dtype), 1.0)
    th = p["double_tooth_height"]
    beyond = (ay - sw) / th
    for k in range(12):
        xk = -sl + (k + 0.5) * pitch
        tooth = (
            (beyond >= 0.0) & (beyond <= 1.0) & (jnp.abs(X - xk) <= 0.4 * pitch * (1.0 - beyond))
        )
        holes |= tooth & (k < n_teeth)
    double_fill = jnp.where(body & ~notch & ~holes, 1.0, 0.0).astype(dtype)
    double_fill = double_fill * jnp.clip((W2 - ay) / p["double_bevel"], 0.0, 1.0)

    # single-edge: plate below the spine, chamfered edge corners, an optional hole
    l2, w2 = p["single_length"] / 2, p["single_width"] / 2
    hs = p["single_spine_height"]
    y0 = -w2 + hs
    cs = p["single_chamfer"]
    plate = (ax <= l2) & (Y >= y0) & (Y <= w2) & ((l2 - ax) + (w2 - Y) >= cs)
    rh = p["single_hole_radius"]
    yh = (y0 + w2) / 2
    hole = (X**2 + (Y - yh) ** 2 <= rh**2) & (p["single_hole"] < 0.3)
    single_fill = jnp.where(plate & ~hole, 1.0, 0.0).astype(dtype)
    single_fill = single_fill * jnp.clip((w2 - Y) / p["single_bevel"], 0.0, 1.0)

    fill = jnp.where(single, single_fill, double_fill)
    texture = fill.reshape(rows, s, cols, s).mean(axis=(1, 3))
    thickness = jnp.where(single, p["single_thickness"], p["double_thickness"])
    double_outline = jnp.stack(
        [
            parts.vec(-(L2 - c), -W2),
            parts.vec(L2 - c, -W2),
            parts.vec(L2, -(W2 - c)),
            parts.vec(L2, W2 - c),
            parts.vec(L2 - c, W2),
            parts.vec(-(L2 - c), W2),
            parts.vec(-L2, W2 - c),
            parts.vec(-L2, -(W2 - c)),
        ]
    )
    single_outline = jnp.stack(
        [
            parts.vec(-l2, y0),
            parts.vec(l2, y0),
            parts.vec(l2, w2 - cs),
            parts.vec(l2 - cs, w2),
            parts.vec(-(l2 - cs), w2),
            parts.vec(-l2, w2 - cs),
            parts.vec(-l2, y0),
            parts.vec(l2, y0),
        ]
    )
    corners = jnp.where(single, single_outline, double_outline)
    # the texture's footprint reaches 1.5 texels beyond the polygon (a texel the polygon
    # touches, then bilinear interpolation to its neighbours' centres)
    reach = jnp.asarray([1.5 * 2 * hx / cols, 1.5 * 2 * hy / rows], dtype)
    grow = (
        jnp.asarray([[sx, sy] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)], dtype) * reach[None, :]
    )
    outline = (corners[:, None, :] + grow[None, :, :]).reshape(-1, 2)
    spine_on = jnp.where(single, 1.0, 0.0).astype(dtype)
    ts = jnp.maximum(p["single_spine_thickness"], thickness) / 2
    parts.span(32, (-l2, l2), (-w2, y0), (-ts, ts), _STEEL, spine_on)
    return {"texture": texture, "outline": outline, "corners": corners, "thickness": thickness}


def _validate(member: Assembly, family: str):
    """Checks of a concrete member: parts within their size classes and the family's
    radius."""
    for group in member.parts:
        if isinstance(group, Primitives):
            size = np.asarray(group.size)
            kind = np.asarray(group.kind)
            density = np.asarray(group.density)
            bound = np.where(
                kind == 0,
                size.max(axis=1),
                np.where(
                    kind == 2,
                    np.hypot(size[:, :2].max(axis=1), size[:, 2]),
                    np.linalg.norm(size, axis=1),
                ),
            )
            reach = np.linalg.norm(np.asarray(group.center), axis=1) + bound
            live = density != 0
            if np.any(bound[live] > group.bound + 1e-9):
                raise ValueError(
                    f"parameters: a part of the {family} exceeds its size class "
                    f"({bound[live].max():.1f} > {group.bound} mm)"
                )
            if np.any(reach[live] > member.radius + 1e-9):
                raise ValueError(
                    f"parameters: the {family} reaches {reach[live].max():.1f} mm from its "
                    f"centre, beyond the family's {member.radius} mm"
                )
