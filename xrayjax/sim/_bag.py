"""Bags: a fabric shell with clutter that occludes and confuses, and a threat at a random pose."""

import os
import pathlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import PRNGKeyArray

from ._assembly import Assembly
from ._objects import Layout, Scene, box, cylinder, ellipsoid, make_scene, rounded_box, slab
from ._rig import Rig, invert_tone
from ._textures import fabric_texture, key_texture, pcb_texture, zip_puller_texture
from ._threats import THREATS, gdxray_crop_paths, gdxray_threat, procedural_threat

# Inner half-extents of the default bag (mm): width (X), depth (Y, along the beam at gamma 0),
# height (Z, the stage axis).
BAG_HALF_EXTENTS = (150.0, 62.0, 118.0)


# Texture shapes of clutter slabs (resampled), so that bags share one compiled renderer.
_LARGE = (96, 128)
_SMALL = _LARGE
_CLOTH = (192, 256)

# Group sizes of every bag (about 1.15 times the largest counts seen at difficulty 1) and
# minimum reaches (the largest seen plus 16 mm): bags of one threat kind then share one
# compiled renderer (a larger bag doubles a group's capacity, which compiles once more).
BAG_LAYOUT = Layout(
    capacities={
        ("p", False, 6.0): 448,
        ("p", False, 16.0): 320,
        ("p", False, 40.0): 40,
        ("p", False, 70.0): 12,
        ("p", False, 120.0): 8,
        ("p", False, 250.0): 8,
        ("p", True, 40.0): 4,
        ("p", True, 70.0): 8,
        ("p", True, 120.0): 16,
        ("p", True, 250.0): 2,
        ("s", _CLOTH, 2, 250.0): 4,
        ("s", _LARGE, 1, 40.0): 40,
        ("s", _LARGE, 1, 70.0): 16,
        ("s", _LARGE, 1, 120.0): 8,
    },
    reach={
        ("p", False, 6.0): 240.0,
        ("p", False, 16.0): 240.0,
        ("p", False, 40.0): 224.0,
        ("p", False, 70.0): 208.0,
        ("p", False, 120.0): 224.0,
        ("p", False, 250.0): 272.0,
        ("p", True, 40.0): 192.0,
        ("p", True, 70.0): 208.0,
        ("p", True, 120.0): 208.0,
        ("p", True, 250.0): 272.0,
        ("s", _CLOTH, 2, 250.0): 272.0,
        ("s", _LARGE, 1, 40.0): 224.0,
        ("s", _LARGE, 1, 70.0): 224.0,
        ("s", _LARGE, 1, 120.0): 192.0,
    },
    threat_reach=224.0,
    radius=256.0,
    outline=320,
)


def _standard(texture, shape, nearest=False):
    import cv2

    texture = np.asarray(texture, np.float32)
    if texture.shape == shape:
        return texture.astype(float)
    shrink = texture.shape[0] > shape[0] or texture.shape[1] > shape[1]
    mode = cv2.INTER_NEAREST if nearest else (cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return cv2.resize(texture, (shape[1], shape[0]), interpolation=mode).astype(float)


def _slab(*args, samples=1, **kwargs):
    return slab(*args, samples=samples, **kwargs)


def angles_from_matrix(R: np.ndarray) -> np.ndarray:
    """Angles `(wx, wy, wz)` with `R = Rx(wx) Ry(wy) Rz(wz)` (NumPy)."""
    R = np.asarray(R, float)
    wy = np.arcsin(np.clip(R[0, 2], -1.0, 1.0))
    wx = np.arctan2(-R[1, 2], R[2, 2])
    wz = np.arctan2(-R[0, 1], R[0, 0])
    return np.array([wx, wy, wz])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _random_rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _frame_from_normal(normal, spin):
    """Rotation whose local z axis is `normal`, spun by `spin` about it."""
    n = np.asarray(normal, float)
    length = np.linalg.norm(n)
    n = n / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
    helper = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, n)
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    base = np.stack([x, y, n], axis=1)
    return base @ _rz(spin)


class _Packer:
    """Rejection sampling of item centres inside the bag without gross 3D overlaps."""

    def __init__(self, rng, half):
        self.rng = rng
        self.half = np.asarray(half, float)
        self.spheres: list[tuple[np.ndarray, float]] = []

    def place(self, radius, tries=40, squeeze=0.75, near=None):
        best, best_cost = None, np.inf
        for _ in range(tries):
            room = np.maximum(self.half - radius, 2.0)
            c = self.rng.uniform(-room, room)
            if near is not None:
                c = near + self.rng.normal(0, 1, 3) * radius * 0.8
                c = np.clip(c, -room, room)
            cost = 0.0
            for c2, r2 in self.spheres:
                gap = squeeze * (radius + r2) - np.linalg.norm(c - c2)
                cost += max(gap, 0.0)
            if cost == 0.0:
                best = c
                break
            if cost < best_cost:
                best, best_cost = c, cost
        self.spheres.append((best, radius))
        return best


def _place_rel(center, R, offset):
    return center + R @ np.asarray(offset, float)


def _electronics(rng, packer, objs, near=None):
    size = np.array([rng.uniform(35, 90), rng.uniform(25, 60), rng.uniform(8, 25)])
    c = packer.place(np.linalg.norm(size) * 0.8, near=near)
    R = (
        _random_rotation(rng)
        if rng.random() < 0.3
        else _frame_from_normal(
            rng.normal(0, 0.3, 3) + np.array([0, 1.0, 0]), rng.uniform(0, 2 * np.pi)
        )
    )
    ang = angles_from_matrix(R)
    wall = 1.5
    objs.append(box(c, size, "polycarbonate", ang, wall=wall))
    tex = _standard(pcb_texture(rng, (int(size[1] * 1.6), int(size[0] * 1.6))), _LARGE)
    objs.append(
        _slab(_place_rel(c, R, (0, 0, -size[2] * 0.3)), size[:2] * 0.9, 1.6, tex, "fr4", ang)
    )
    kind = rng.integers(0, 3)
    if kind == 0:  # battery pack: steel cells
        n = int(rng.integers(1, 4))
        for k in range(n):
            off = (-size[0] * 0.5 + 20 * k + 10, size[1] * 0.45, size[2] * 0.2)
            axis = angles_from_matrix(R @ _rx(np.pi / 2) @ np.eye(3))
            objs.append(
                cylinder(
                    _place_rel(c, R, off), 9.0, min(size[1] * 0.4, 32), "steel", axis, density=0.35
                )
            )
    elif kind == 1:  # flat lithium cell (aluminium can, dense core)
        objs.append(
            box(
                _place_rel(c, R, (0, 0, size[2] * 0.3)),
                (size[0] * 0.7, size[1] * 0.7, 2.5),
                "aluminium",
                ang,
                density=1.5,
            )
        )
    else:  # transformer / motor: copper coil and steel core
        off = (size[0] * 0.4, 0, 0)
        objs.append(
            cylinder(
                _place_rel(c, R, off),
                min(size[1], size[2]) * 0.8,
                size[2] * 0.7,
                "copper",
                ang,
                density=0.25,
            )
        )
        objs.append(box(_place_rel(c, R, off), (6, 6, size[2] * 0.8), "steel", ang))
    for _ in range(int(rng.integers(2, 7))):  # screws
        off = rng.uniform(-1, 1, 3) * size * 0.9
        objs.append(cylinder(_place_rel(c, R, off), 1.3, 3.5, "steel", ang))


def _bottle(rng, packer, objs):
    r = rng.uniform(25, 40)
    h = rng.uniform(70, 110)
    c = packer.place(np.hypot(r, h) * 0.8)
    R = _frame_from_normal(rng.normal(0, 0.35, 3) + np.array([0, 0, 1.0]), 0.0)
    if rng.random() < 0.4:
        R = _frame_from_normal(rng.normal(0, 1, 3), 0.0)
    ang = angles_from_matrix(R)
    glass = rng.random() < 0.3
    wall = 3.0 if glass else 0.6
    objs.append(cylinder(c, r, h, "glass" if glass else "polyethylene", ang, wall=wall))
    fill = rng.uniform(0.4, 0.95)
    objs.append(
        cylinder(_place_rel(c, R, (0, 0, -h * (1 - fill))), r - wall, h * fill - wall, "water", ang)
    )
    objs.append(cylinder(_place_rel(c, R, (0, 0, h + 8)), r * 0.45, 8.0, "polyethylene", ang))


def _curve(rng, packer, n, length, start=None):
    p = packer.place(15.0) if start is None else np.asarray(start, float)
    heading = rng.normal(size=3)
    pts = [p]
    step = length / n
    for _ in range(n):
        heading = heading / np.linalg.norm(heading) + rng.normal(0, 0.45, 3)
        heading /= np.linalg.norm(heading)
        p = np.clip(p + step * heading, -packer.half, packer.half)
        pts.append(p)
    return np.asarray(pts)


def _segment(objs, a, b, radius, material, density=1.0):
    mid = (a + b) / 2
    axis = b - a
    length = np.linalg.norm(axis)
    if length < 1e-6:
        return
    R = _frame_from_normal(axis, 0.0)
    objs.append(
        cylinder(mid, radius, length / 2 + radius * 0.3, material, angles_from_matrix(R), density)
    )


def _cable(rng, packer, objs):
    n = int(rng.integers(10, 22))
    pts = _curve(rng, packer, n, rng.uniform(200, 500))
    sheath = rng.uniform(1.8, 3.0)
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        _segment(objs, a, b, sheath, "pvc")
        _segment(objs, a, b, 0.7, "copper")
    # plug at one end
    R = _frame_from_normal(pts[-1] - pts[-2], 0.0)
    objs.append(box(pts[-1], (7, 5, 12), "polycarbonate", angles_from_matrix(R)))
    objs.append(box(pts[-1] + R[:, 2] * 14, (5, 0.6, 7), "brass", angles_from_matrix(R)))


def _spring(rng, packer, objs):
    radius = rng.uniform(10, 18)
    turns = int(rng.integers(6, 14))
    pitch = rng.uniform(6, 12)
    c = packer.place(max(radius, turns * pitch / 2))
    R = _random_rotation(rng)
    t = np.linspace(0, 2 * np.pi * turns, turns * 10)
    local = np.stack([radius * np.cos(t), radius * np.sin(t), pitch * t / (2 * np.pi)], 1)
    local[:, 2] -= local[:, 2].mean()
    pts = c + local @ R.T
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        _segment(objs, a, b, 0.8, "steel")


def _coins(rng, packer, objs):
    c = packer.place(25.0)
    for _ in range(int(rng.integers(1, 5))):
        R = _frame_from_normal(rng.normal(0, 0.5, 3) + np.array([0, 1.0, 0]), 0)
        if rng.random() < 0.5:
            R = _random_rotation(rng)
        objs.append(
            cylinder(
                c + rng.normal(0, 8, 3),
                rng.uniform(8, 13),
                rng.uniform(0.7, 1.1),
                "cupronickel" if rng.random() < 0.5 else "brass",
                angles_from_matrix(R),
            )
        )


def _keys(rng, packer, objs):
    c = packer.place(35.0)
    ring = rng.uniform(9, 14)
    Rr = _random_rotation(rng)
    t = np.linspace(0, 2 * np.pi, 13)
    pts = c + np.stack([ring * np.cos(t), ring * np.sin(t), 0 * t], 1) @ Rr.T
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        _segment(objs, a, b, 0.8, "steel")
    for _ in range(int(rng.integers(1, 4))):
        tex, half = key_texture(0.25, rng)
        tex = _standard(tex, _SMALL)
        R = _random_rotation(rng)
        objs.append(
            _slab(
                c + R[:, 0] * half[0] + rng.normal(0, 3, 3),
                half,
                2.0,
                tex,
                "brass",
                angles_from_matrix(R),
            )
        )


def _zip(rng, packer, objs, along=None):
    tex, half = zip_puller_texture(0.2, rng)
    tex = _standard(tex, _SMALL)
    c = packer.place(18.0) if along is None else along
    R = _random_rotation(rng)
    objs.append(
        _slab(c, half, 2.5, tex, "brass" if rng.random() < 0.5 else "steel", angles_from_matrix(R))
    )


def _pen(rng, packer, objs):
    length = rng.uniform(55, 75)
    c = packer.place(length)
    R = _random_rotation(rng)
    ang = angles_from_matrix(R)
    objs.append(cylinder(c, 4.5, length, "polycarbonate", ang, wall=1.0))
    objs.append(cylinder(c, 1.2, length * 0.8, "polyethylene", ang))
    objs.append(cylinder(_place_rel(c, R, (0, 0, length + 3)), 1.0, 3.5, "brass", ang))
    objs.append(cylinder(_place_rel(c, R, (0, 0, length * 0.5)), 2.0, 8, "steel", ang, density=0.3))


def _toiletry(rng, packer, objs):
    semi = np.array([rng.uniform(14, 30), rng.uniform(10, 20), rng.uniform(22, 45)])
    c = packer.place(semi.max())
    R = _random_rotation(rng)
    ang = angles_from_matrix(R)
    objs.append(ellipsoid(c, semi, "water", ang, density=rng.uniform(0.7, 1.1)))
    objs.append(ellipsoid(c, semi + 1.0, "polyethylene", ang, density=0.6))
    objs.append(cylinder(_place_rel(c, R, (0, 0, semi[2] + 6)), 9.0, 7.0, "polyethylene", ang))


def _book(rng, packer, objs):
    size = np.array([rng.uniform(60, 105), rng.uniform(80, 110), rng.uniform(5, 15)])
    c = packer.place(np.linalg.norm(size) * 0.6)
    R = _frame_from_normal(rng.normal(0, 0.3, 3) + np.array([0, 1.0, 0]), rng.uniform(0, 6.3))
    objs.append(box(c, size, "cellulose", angles_from_matrix(R), density=rng.uniform(0.5, 0.8)))


def _contents(rng, objs, half, difficulty):
    """Clothes filling the bag: a low-density bulk and thin layers of folded fabric."""
    objs.append(rounded_box((0, 0, 0), np.asarray(half), "cellulose", density=0.06))
    n_layers = int(round(2 + 2 * difficulty))
    for k in range(n_layers):
        y = (k + 0.5) / n_layers * 2 * half[1] - half[1]
        R = _rx(-np.pi / 2) @ _rx(rng.normal(0, 0.12)) @ _rz(rng.normal(0, 0.05))
        tex = fabric_texture(rng, _CLOTH)
        objs.append(
            _slab(
                (rng.normal(0, 6), y, rng.normal(0, 6)),
                (half[0] - 6.0, half[2] - 6.0),
                8.0,
                tex,
                "cellulose",
                angles_from_matrix(R),
                density=rng.uniform(0.3, 0.5),
                samples=2,
            )
        )


def _bag_shell(rng, objs, half):
    half = np.asarray(half)
    tilt = angles_from_matrix(_rz(rng.normal(0, 0.06)))
    # a rounded fabric shell
    semi = (half + 4.0) * rng.uniform(0.98, 1.04, 3)
    objs.append(rounded_box((0, 0, 0), semi, "polyester", tilt, density=0.5, wall=2.5))
    # padded back panel and front pocket
    objs.append(
        box((0, half[1] - 6, 0), (half[0] - 8, 6, half[2] - 8), "polyethylene", tilt, density=0.12)
    )
    objs.append(
        ellipsoid(
            (rng.uniform(-40, 40), -half[1] - 10, rng.uniform(-60, 0)),
            (half[0] * 0.6, 14, half[2] * 0.45),
            "polyester",
            tilt,
            density=0.12,
        )
    )
    # fabric folds and seams: soft thin creases curving over the bag
    for _ in range(int(rng.integers(10, 18))):
        start = rng.uniform(-1, 1, 3) * half * np.array([1.05, 1.1, 1.05])
        pts = [start]
        heading = rng.normal(size=3)
        heading[1] *= 0.3
        for _ in range(int(rng.integers(6, 14))):
            heading = heading / np.linalg.norm(heading) + rng.normal(0, 0.35, 3)
            heading[1] *= 0.3
            heading /= np.linalg.norm(heading)
            pts.append(np.clip(pts[-1] + rng.uniform(10, 25) * heading, -semi, semi))
        width = rng.uniform(1.5, 4.0)
        density = rng.uniform(0.4, 0.9)
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            _segment(objs, a, b, width, "polyester", density=density)
    # zipper tracks along the top and the sides: rows of teeth in short slabs
    teeth = np.zeros(_SMALL)
    teeth[12:48, ::4] = 1.0
    teeth[48:84, 2::4] = 1.0
    for z_sign in (1.0,):
        for x0 in np.arange(-half[0] + 20, half[0] - 20, 40.0):
            c = (x0, -half[1] * 0.2, z_sign * (half[2] + 3))
            objs.append(_slab(c, (20.0, 2.0), 2.0, teeth, "brass", (0.0, 0.0, 0.0)))
    for x_sign in (-1.0, 1.0):
        for z0 in np.arange(-half[2] + 30, half[2] - 20, 40.0):
            c = (x_sign * (half[0] + 3), -half[1] * 0.2, z0)
            objs.append(_slab(c, (20.0, 2.0), 2.0, teeth, "brass", (0.0, np.pi / 2, np.pi / 2)))
    # shoulder-strap buckles and a carry handle
    for x_sign in (-1.0, 1.0):
        c = (x_sign * half[0] * 0.6, half[1] + 8, -half[2] * 0.8)
        objs.append(box(c, (14, 3, 10), "polycarbonate", (0.0, 0.0, 0.0), wall=3.0))
    t = np.linspace(0, np.pi, 9)
    handle = np.stack([60 * np.cos(t), 0 * t + half[1] * 0.3, half[2] + 6 + 12 * np.sin(t)], 1)
    for a, b in zip(handle[:-1], handle[1:], strict=True):
        _segment(objs, a, b, 6.0, "polyester", density=0.5)


_CLUTTER = (
    (_electronics, 2.5),
    (_bottle, 1.0),
    (_cable, 2.0),
    (_spring, 0.5),
    (_coins, 1.0),
    (_keys, 1.0),
    (_zip, 2.0),
    (_pen, 1.5),
    (_toiletry, 0.5),
    (_book, 0.7),
)


def _density_step(detail, fabric, rig):
    """Optical density that takes `fabric` to `fabric + detail` (display units) under `rig`.

    Under the concave display curve the same displayed step is a larger density step over a
    dense fabric than over the open beam.
    """
    g = float(rig.gain)
    return np.maximum(invert_tone((fabric + detail) / g, rig) - invert_tone(fabric / g, rig), 0.0)


def _real_patches(rng, packer, objs, root, n, rig):
    """Thin slabs whose attenuation is cut from real baggage scenes (items, zips, folds):
    each patch's density step over its own fabric (`_density_step`), faded to zero over
    16 px at its border (`_taper`: no straight cut edges)."""
    from ._materials import material_mu
    from ._patches import SCENE_MM_PER_PIXEL, _taper, gdxray_patches

    thickness = 2.0
    mu = material_mu("polycarbonate", float(rig.energy_kev))
    for detail, fabric in gdxray_patches(root, rng, n):
        rows, cols = detail.shape
        step = _density_step(detail, fabric, rig)
        patch = step * _taper(rows)[:, None] * _taper(cols)[None, :]
        half = np.array([patch.shape[1], patch.shape[0]], float) * SCENE_MM_PER_PIXEL / 2
        c = packer.place(float(np.linalg.norm(half)) * 0.6)
        R = _frame_from_normal(rng.normal(0, 0.3, 3) + np.array([0, 1.0, 0]), 0.0)
        R = R @ _rz(rng.choice([0.0, np.pi / 2, np.pi, 1.5 * np.pi]) + rng.normal(0, 0.2))
        fill = patch / (mu * thickness)
        objs.append(
            _slab(
                c, half, thickness, _standard(fill, _LARGE), "polycarbonate", angles_from_matrix(R)
            )
        )


def _threat_slab(kind, rng, source, rig, gdxray_root, relief):
    if source == "gdxray":
        paths = gdxray_crop_paths(gdxray_root, kind)
        if not paths:
            raise FileNotFoundError(
                f"gdxray: no training crops of {kind} under {gdxray_root} (Baggages/B0049 ...)"
            )
        preferred = [p for p in paths if p.name[:5] in ("B0049", "B0051")] or paths
        return gdxray_threat(preferred[int(rng.integers(len(preferred)))], kind, rig, relief=relief)
    return procedural_threat(kind, relief=relief)


def _posed(threat: Assembly, center, angles) -> Assembly:
    """`threat` moved to `center` (mm) and turned to `angles` (rad)."""
    dtype = threat.center.dtype
    return eqx.tree_at(
        lambda t: (t.center, t.angles),
        threat,
        (jnp.asarray(center, dtype)[None, :], jnp.asarray(angles, dtype)[None, :]),
    )


def _threat_pose(rng, half, threat_half, threat_thickness):
    """A random centre and rotation keeping the threat inside the bag, normal near horizontal."""
    corners = np.array(
        [
            [sx * threat_half[0], sy * threat_half[1], sz * threat_thickness / 2]
            for sx in (-1, 1)
            for sy in (-1, 1)
            for sz in (-1, 1)
        ]
    )
    best = None
    for _ in range(60):
        azimuth = rng.uniform(0, 2 * np.pi)
        elevation = rng.uniform(-0.45, 0.45)
        normal = np.array(
            [
                np.cos(elevation) * np.cos(azimuth),
                np.cos(elevation) * np.sin(azimuth),
                np.sin(elevation),
            ]
        )
        R = _frame_from_normal(normal, rng.uniform(0, 2 * np.pi))
        extent = np.abs(corners @ R.T).max(axis=0)
        room = np.asarray(half) - extent
        if np.all(room > 0):
            return rng.uniform(-room, room), R
        slack = np.minimum(room, 0).sum()
        if best is None or slack > best[0]:
            best = (slack, np.zeros(3), R)
    return best[1], best[2]


def make_bag(
    key: PRNGKeyArray,
    threat: str | Assembly | None = "handgun",
    n_clutter: int | None = None,
    difficulty: float = 0.5,
    rig: Rig | None = None,
    textures: str = "procedural",
    relief: bool = False,
    layout: Layout | None = BAG_LAYOUT,
) -> Scene:
    """A backpack with clutter and, optionally, a threat at a random 3D pose.

    The bag is a fabric shell with zipper tracks, buckles and a handle; inside it lie folded
    clothes (textured organic slabs) and clutter items (electronics with circuit boards and
    batteries, bottles, cables, springs, coins, keys, zip pullers, pens, toiletries, books),
    placed by rejection sampling without gross 3D overlaps. The threat's plate normal is within
    about 26 degrees of horizontal, so turning the stage sweeps it from face-on to edge-on.
    With difficulty, the number of items and clothes grows and dense electronics are put next
    to the threat more often. Every bag has the group sizes of `layout` (by default
    `BAG_LAYOUT`; zero-density placeholders fill them up), so bags of one threat kind and
    texture source render with one compiled renderer.

    Not jittable (textures are drawn with NumPy); deterministic given `key`.

    **Arguments:**

    - `key`: a `jax.random` key.
    - `threat`: "handgun", "razor_blade", None, or a member of a threat family
      (`draw_threat`: an `Assembly`, placed and turned here as the default threats are; the
      scene's `threat_name` is its family).
    - `n_clutter`: number of clutter items (default `10 + 16 * difficulty`).
    - `difficulty`: in [0, 1].
    - `rig`: the rig real-crop attenuation is calibrated to (default `Rig()`).
    - `textures`: "procedural" (the default: no data read) or "gdxray" (threat from real
      training crops and part of the clutter from real baggage scenes, away from their
      threats, read from `$XRAYJAX_GDXRAY` at run time). Images rendered from "gdxray" bags
      contain GDXray-derived pixels: do not redistribute them.
    - `relief`: a handgun of solid steel with its thickness profile (a height field, see
      `procedural_threat`) rather than a plate of varying fill.
    - `layout`: the group sizes (`make_scene`'s `layout`); `None`: each group as large as
      its objects need (a renderer compiled for this bag alone).

    **Returns:** a `Scene`.
    """
    objs, threat_slab = _bag_parts(key, threat, n_clutter, difficulty, rig, textures, relief)
    name = threat.family if isinstance(threat, Assembly) else threat
    return make_scene(objs, threat=threat_slab, threat_name=name, layout=layout)


def _bag_parts(key, threat, n_clutter, difficulty, rig, textures, relief=False):
    """The objects of `make_bag` and its threat slab, before grouping."""
    if threat is not None and not isinstance(threat, Assembly) and threat not in THREATS:
        raise ValueError(
            f"threat: expected one of {THREATS}, a threat family's member or None, got {threat!r}"
        )
    if not 0.0 <= difficulty <= 1.0:
        raise ValueError(f"difficulty: expected a value in [0, 1], got {difficulty}")
    if n_clutter is not None and (not isinstance(n_clutter, int) or n_clutter < 0):
        raise ValueError(f"n_clutter: expected a non-negative integer, got {n_clutter!r}")
    if textures not in ("procedural", "gdxray"):
        raise ValueError(f"textures: expected 'procedural' or 'gdxray', got {textures!r}")
    gdxray_root = None
    if textures == "gdxray":
        gdxray_root = os.environ.get("XRAYJAX_GDXRAY")
        if gdxray_root is None or not pathlib.Path(gdxray_root).is_dir():
            raise FileNotFoundError(
                "textures: 'gdxray' needs XRAYJAX_GDXRAY set to a GDXray root folder"
            )
    rig = Rig() if rig is None else rig
    seed = int(jax.random.randint(key, (), 0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    half = np.asarray(BAG_HALF_EXTENTS)
    n_clutter = int(round(10 + 16 * difficulty)) if n_clutter is None else n_clutter
    objs: list = []
    _bag_shell(rng, objs, half)
    _contents(rng, objs, half, difficulty)
    packer = _Packer(rng, half)
    threat_slab = None
    if isinstance(threat, Assembly):
        extent = np.asarray(threat.half_extent, dtype=float)
        center, R = _threat_pose(rng, half, extent[:2], 2 * extent[2])
        threat_slab = _posed(threat, center, angles_from_matrix(R))
        packer.spheres.append((center, float(np.linalg.norm(extent[:2])) * 0.6))
        if rng.random() < difficulty:  # a dense item right next to the threat
            _electronics(rng, packer, objs, near=center)
    elif threat is not None:
        proto = _threat_slab(threat, rng, textures, rig, gdxray_root, relief)
        th_half = np.asarray(proto.half_size[0])
        th_t = float(proto.thickness[0])
        center, R = _threat_pose(rng, half, th_half, th_t)
        threat_slab = slab(
            center,
            th_half,
            th_t,
            np.asarray(proto.texture[0]),
            "steel",
            angles_from_matrix(R),
            samples=proto.samples,
            relief=None if proto.relief is None else np.asarray(proto.relief[0]),
        )
        packer.spheres.append((center, float(np.linalg.norm(th_half)) * 0.6))
        if rng.random() < difficulty:  # a dense item right next to the threat
            _electronics(rng, packer, objs, near=center)
    if textures == "gdxray":
        _real_patches(rng, packer, objs, gdxray_root, int(round(4 + 4 * difficulty)), rig)
    funcs, weights = zip(*_CLUTTER, strict=True)
    p = np.asarray(weights) / np.sum(weights)
    for _ in range(n_clutter):
        funcs[rng.choice(len(funcs), p=p)](rng, packer, objs)
    return objs, threat_slab
