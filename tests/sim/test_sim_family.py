"""Threat families of the twin: thickness along known rays against closed forms, exact boxes
against brute force and the rendered support, areas against the dimensions, seeding, one
compilation for every member, bags holding a member, errors."""

import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from xrayjax import sim

RIG = sim.Rig(binning=8)  # 276 x 336 pixels of 1.28 mm, 1.09 mm at the stage axis
FACE_ON = (-np.pi / 2, 0.0, 0.0)


def _rotation(angles):
    wx, wy, wz = angles
    cx, sx, cy, sy, cz, sz = np.cos(wx), np.sin(wx), np.cos(wy), np.sin(wy), np.cos(wz), np.sin(wz)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rx @ ry @ rz


def _mu(name):
    return sim.material_mu(name, float(RIG.energy_kev))


def _member(family, seed=0, angles=FACE_ON, center=(0.0, 0.0, 0.0), **values):
    p = sim.with_parameters(family, sim.draw_parameters(family, seed), **values)
    return sim.threat_from_parameters(family, p, center=center, angles=angles)


def _alone(member):
    return sim.make_scene([], threat=member)


def _integrals(member, rig=RIG, gamma=0.0):
    return np.asarray(sim.line_integrals(_alone(member), rig, gamma))


class _Ray:
    """The ray of the pixel nearest to the projection of a point given in a member's build
    frame, in that build frame (NumPy, from P alone)."""

    def __init__(self, member, point, rig=RIG, gamma=0.0):
        P = np.asarray(rig.projection(gamma))
        R = _rotation(np.asarray(member.angles[0]))
        c = np.asarray(member.center[0])
        offset = np.asarray(member.build_origin)
        X = c + R @ (np.asarray(point, float) + offset)
        h = P @ np.append(X, 1.0)
        self.u, self.v = int(round(h[0] / h[2])), int(round(h[1] / h[2]))
        M, p4 = P[:, :3], P[:, 3]
        source = -np.linalg.solve(M, p4)
        d = np.linalg.solve(M, np.array([self.u, self.v, 1.0]))
        d /= np.linalg.norm(d)
        self.o = R.T @ (source - c) - offset
        self.d = R.T @ d

    def across(self, axis, lo, hi):
        """Length inside the slab `lo <= p[axis] <= hi` (the ray crosses it)."""
        return (hi - lo) / abs(self.d[axis])

    def cylinder_x(self, y0, z0, r):
        """Chord through the cylinder along x of radius `r` with its axis at (y0, z0)."""
        oy, oz = self.o[1] - y0, self.o[2] - z0
        a = self.d[1] ** 2 + self.d[2] ** 2
        b = oy * self.d[1] + oz * self.d[2]
        c = oy * oy + oz * oz - r * r
        disc = b * b - a * c
        return 2 * np.sqrt(max(disc, 0.0)) / a


# --------------------------------------------------------------------------- parameters


@pytest.mark.parametrize("family", sim.THREAT_FAMILIES)
def test_parameter_tables_and_seeded_draws(family):
    table = sim.family_parameters(family)
    names = [p.name for p in table]
    assert len(set(names)) == len(names) and names[0] == "variant"
    assert all(p.low < p.high and p.unit for p in table)
    low = np.array([p.low for p in table])
    high = np.array([p.high for p in table])
    draws = np.stack([np.asarray(sim.draw_parameters(family, s)) for s in range(16)])
    assert np.all(draws >= low) and np.all(draws < high)
    # seeded: an int seed is the key of that seed; the same seed the same vector
    np.testing.assert_array_equal(draws[3], np.asarray(sim.draw_parameters(family, 3)))
    np.testing.assert_array_equal(
        draws[3], np.asarray(sim.draw_parameters(family, jax.random.key(3)))
    )
    assert len({tuple(row) for row in draws}) == 16
    # both variants are drawn
    assert np.any(draws[:, 0] < 0.5) and np.any(draws[:, 0] >= 0.5)
    i = sim.parameter_index(family, names[5])
    changed = sim.with_parameters(family, draws[0], **{names[5]: 1.25 * draws[0, i]})
    assert float(changed[i]) == pytest.approx(1.25 * draws[0, i])
    assert np.count_nonzero(np.asarray(changed) != draws[0]) == 1


def test_drawn_sizes_span_the_published_ones():
    """Over many members the overall sizes span the published ones the module cites:
    pistols of 155-217 mm length and 100-140 mm height, revolvers of 160-240 mm, blades of
    43 x 22 and 38 x 19 mm."""
    build = jax.jit(lambda key: sim.draw_threat("handgun", key))
    size = {"pistol": [], "revolver": []}
    for s in range(48):
        m = build(jax.random.key(s))
        variant = "revolver" if float(m.parameters[0]) >= 0.5 else "pistol"
        size[variant].append(2 * np.asarray(m.half_extent))
    pistols, revolvers = np.array(size["pistol"]), np.array(size["revolver"])
    assert pistols[:, 0].min() < 165 and pistols[:, 0].max() > 210
    assert 145 < pistols[:, 0].min() and pistols[:, 0].max() < 240
    assert pistols[:, 1].min() < 115 and pistols[:, 1].max() > 135
    assert 90 < pistols[:, 1].min() and pistols[:, 1].max() < 160
    assert revolvers[:, 0].min() < 175 and revolvers[:, 0].max() > 235
    assert 130 < revolvers[:, 0].min() and revolvers[:, 0].max() < 270
    # thickness across the plate: a real pistol's 22-40 mm, a revolver's cylinder 33-44 mm
    assert 20 < pistols[:, 2].min() and pistols[:, 2].max() < 45
    assert 32 < revolvers[:, 2].min() and revolvers[:, 2].max() < 46
    double = 2 * np.asarray(_member("razor_blade", 0, variant=0.1).half_extent)
    single = 2 * np.asarray(_member("razor_blade", 0, variant=0.9).half_extent)
    np.testing.assert_allclose(double[:2], (43.0, 22.0), atol=0.6)
    assert double[2] == pytest.approx(
        float(
            sim.draw_parameters("razor_blade", 0)[
                sim.parameter_index("razor_blade", "double_thickness")
            ]
        )
    )
    np.testing.assert_allclose(single[:2], (38.25, 19.0), atol=0.8)


# --------------------------------------------------------------------------- thickness


PISTOL = dict(
    variant=0.1,
    pistol_slide_length=180.0,
    pistol_slide_height=30.0,
    pistol_slide_width=30.0,
    pistol_slide_wall=4.0,
    pistol_slide_top=5.0,
    pistol_breech=0.25,
    pistol_front_wall=8.0,
    pistol_barrel=0.65,
    pistol_calibre=0.0,
    pistol_barrel_wall=2.0,
    pistol_port_position=0.35,
    pistol_port_length=30.0,
    pistol_serrations=0.0,
    pistol_rail_slots=0.0,
    pistol_frame_height=16.0,
    pistol_frame_width=1.0,
    pistol_dust_cover=0.95,
    pistol_magazine_wall=0.8,
    pistol_double_stack=0.9,
    pistol_loaded=0.9,
    pistol_grip_angle=18.0,
    pistol_grip_length=90.0,
    pistol_grip_depth=50.0,
    pistol_grip_width=34.0,
    pistol_grip_offset=15.0,
    pistol_panel_thickness=3.0,
)


def test_slide_barrel_and_frame_thickness_along_known_rays():
    """Face-on rays through one part or a known stack of parts give mu times the chords the
    dimensions give: the breech block (slide width), the channel (two walls, the barrel's two
    walls around the bore), a polymer dust cover (frame width, glass-filled polyamide)."""
    L, H, W, top, wall = 180.0, 30.0, 30.0, 5.0, 4.0
    bore = 9.02 / 2
    barrel = bore + 2.0
    y_axis = top + 0.3 + barrel
    member = _member("handgun", 1, pistol_frame=2.5, **PISTOL)
    image = _integrals(member)

    breech = _Ray(member, (0.25 * L / 2, top / 2, 0.0))
    expected = _mu("steel") * breech.across(2, -W / 2, W / 2)
    assert image[breech.v, breech.u] == pytest.approx(expected, rel=1e-9)
    assert expected == pytest.approx(_mu("steel") * W, rel=1e-2)  # nearly along the normal

    through = _Ray(member, (132.5, y_axis, 0.0))
    walls = through.across(2, -W / 2, W / 2) - through.across(2, -(W / 2 - wall), W / 2 - wall)
    steel = walls + through.cylinder_x(y_axis, 0.0, barrel) - through.cylinder_x(y_axis, 0.0, bore)
    assert image[through.v, through.u] == pytest.approx(_mu("steel") * steel, rel=1e-9)
    assert steel == pytest.approx(2 * wall + 2 * (barrel - bore), rel=0.05)

    cover = _Ray(member, (0.95 * L - 3.0, H + 8.0, 0.0))
    polymer = 1.19 * _mu("nylon") * cover.across(2, -W / 2, W / 2)
    assert image[cover.v, cover.u] == pytest.approx(polymer, rel=1e-9)
    # the slide alone, steel, is near-opaque; the polymer frame lets most X-rays through
    assert np.exp(-image[breech.v, breech.u]) < 1e-9 < 0.3 < np.exp(-polymer)


def test_grip_core_and_panels_thickness_along_a_known_ray():
    """A ray through the raked grip behind its magazine crosses the aluminium grip core and
    two wooden panels: mu_al * 2.81/2.70 * core + mu_wood * 0.43 * panels."""
    member = _member("handgun", 2, pistol_frame=1.5, pistol_grip_panels=0.5, **PISTOL)
    H, Hf, Dg, Lg, panel = 30.0, 16.0, 50.0, 90.0, 3.0
    theta = np.deg2rad(18.0)
    lift = min(Dg / 2 * np.sin(theta), Hf - Dg / 2 * np.sin(theta))
    top = np.array([15.0 + Dg / 2 * np.cos(theta), H + Hf - lift, 0.0])
    axis = np.array([-np.sin(theta), np.cos(theta), 0.0])
    across = np.array([np.cos(theta), np.sin(theta), 0.0])
    magazine = 25.2 + 1.0 + 2 * 0.8  # the cartridge's length, clearance, two walls
    behind = -(Dg / 2 + magazine / 2) / 2
    ray = _Ray(member, top + axis * Lg / 2 + across * behind)
    core = 34.0 / 2 - panel
    expected = 2.81 / 2.70 * _mu("aluminium") * ray.across(2, -core, core)
    expected += 0.43 * _mu("cellulose") * 2 * ray.across(2, core, core + panel)
    assert _integrals(member)[ray.v, ray.u] == pytest.approx(expected, rel=1e-9)


def test_revolver_cylinder_chamber_thickness_along_a_known_ray():
    """A ray through the top chamber's axis crosses the cylinder's steel less that chamber
    (the chambers beside it are more than a chamber radius away)."""
    member = _member(
        "handgun",
        3,
        variant=0.9,
        revolver_cylinder_radius=20.0,
        revolver_cylinder_wall=2.0,
        revolver_chambers=6.5,
        revolver_chamber_diameter=10.0,
        revolver_cylinder_length=40.0,
        revolver_shield_length=12.0,
        revolver_strap_height=6.0,
        revolver_loaded=0.9,
    )
    y_cyl = 6.0 + 0.2 + 20.0
    pitch = 20.0 - 2.0 - 5.0
    ray = _Ray(member, (12.2 + 20.0, y_cyl - pitch, 0.0))
    steel = ray.cylinder_x(y_cyl, 0.0, 20.0) - ray.cylinder_x(y_cyl - pitch, 0.0, 5.0)
    assert _integrals(member)[ray.v, ray.u] == pytest.approx(_mu("steel") * steel, rel=1e-9)
    assert steel == pytest.approx(2 * np.sqrt(20.0**2 - pitch**2) - 10.0, rel=0.02)


def test_razor_blade_thickness_slot_and_spine_along_known_rays():
    """A double-edge blade face-on: its true thickness of steel on the plate, nothing in its
    slot; a single-edge blade's spine: the spine's thickness."""
    t = 0.1
    blade = _member("razor_blade", 4, variant=0.1, double_thickness=t, double_slot_width=2.0)
    image = _integrals(blade)
    plate = _Ray(blade, (15.0, 6.0, 0.0))
    assert image[plate.v, plate.u] == pytest.approx(_mu("steel") * t / abs(plate.d[2]), rel=1e-9)
    slot = _Ray(blade, (5.0, 0.0, 0.0))
    assert image[slot.v, slot.u] == 0.0
    single = _member(
        "razor_blade",
        4,
        variant=0.9,
        single_width=19.0,
        single_spine_height=3.0,
        single_spine_thickness=0.8,
        single_thickness=0.23,
    )
    spine = _Ray(single, (0.0, -9.5 + 1.5, 0.0))
    assert _integrals(single)[spine.v, spine.u] == pytest.approx(
        _mu("steel") * spine.across(2, -0.4, 0.4), rel=1e-9
    )


# --------------------------------------------------------------------------- boxes


def _posed_parts_numpy(member):
    """Object-frame centre, rotation, kind, size and density of every primitive, from the
    member's local parts and pose (NumPy)."""
    R0 = _rotation(np.asarray(member.angles[0]))
    c0 = np.asarray(member.center[0])
    out = []
    for group, outline in zip(member.parts, member.outlines, strict=True):
        if outline is not None:
            continue
        for i in range(group.center.shape[0]):
            R = R0 @ _rotation(np.asarray(group.angles[i]))
            out.append(
                (
                    c0 + R0 @ np.asarray(group.center[i]),
                    R,
                    int(group.kind[i]),
                    np.asarray(group.size[i]),
                    float(group.density[i]),
                )
            )
    return out


def _sampled_box(member, P, samples=3600):
    """The box of the projections of dense samples of every solid primitive's surface
    (corners of boxes, rims of cylinders, a fine sphere mesh of ellipsoids)."""
    t = np.linspace(0, 2 * np.pi, samples, endpoint=False)
    circle = np.stack([np.cos(t), np.sin(t), 0 * t], 1)
    k = np.arange(samples * 4) + 0.5
    polar = np.arccos(1 - 2 * k / k.size)
    azimuth = np.pi * (1 + 5**0.5) * k
    sphere = np.stack(
        [np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], 1
    )
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    points = []
    for c, R, kind, size, density in _posed_parts_numpy(member):
        if density <= 0:
            continue
        if kind == 2:
            local = np.concatenate(
                [circle * size + [0, 0, size[2]], circle * size - [0, 0, size[2]]]
            )
        elif kind == 0:
            local = sphere * size
        else:
            local = corners * size
        points.append(c + local @ R.T)
    X = np.concatenate(points)
    h = np.c_[X, np.ones(len(X))] @ np.asarray(P).T
    uv = h[:, :2] / h[:, 2:]
    return uv.min(0), uv.max(0)


def test_exact_box_against_sampled_surfaces():
    """The box from dual conics and corners is that of densely sampled part surfaces."""
    rng = np.random.default_rng(5)
    for seed in (3, 11):  # a revolver and a pistol
        member = sim.draw_threat("handgun", seed, angles=rng.uniform(-np.pi, np.pi, 3))
        P = RIG.projection(0.4)
        lo, hi = member.projected_extent(P, jnp.asarray(0.5))
        s_lo, s_hi = _sampled_box(member, P)
        np.testing.assert_array_less(np.asarray(lo), s_lo + 1e-9)
        np.testing.assert_array_less(s_hi, np.asarray(hi) + 1e-9)
        np.testing.assert_allclose(np.asarray(lo), s_lo, atol=1e-3)
        np.testing.assert_allclose(np.asarray(hi), s_hi, atol=1e-3)


@pytest.mark.parametrize("family", sim.THREAT_FAMILIES)
def test_exact_box_against_the_rendered_support(family):
    """`threat_box` of a member at random poses and stage angles holds every pixel it
    darkens and lies within a pixel of them (within two for a blade's plate)."""
    rng = np.random.default_rng(7)
    # a plate: its outline's margin (1.5 texels) and its widening to one pixel
    slack = 1.0 if family == "handgun" else 2.0
    for seed in (0, 3):
        angles = rng.uniform(-np.pi, np.pi, 3)
        center = rng.uniform(-20, 20, 3)
        scene = _alone(sim.draw_threat(family, seed, center=center, angles=angles))
        gamma = float(rng.uniform(0, 2 * np.pi))
        image = np.asarray(sim.line_integrals(scene, RIG, gamma))
        assert image.min() > -1e-9  # carved hollows lie inside their parts
        rows, cols = np.nonzero(image > 1e-9)
        box = np.asarray(sim.threat_box(scene, RIG, gamma))
        support = np.array([cols.min(), rows.min(), cols.max(), rows.max()], float)
        assert np.all(box[:2] <= support[:2] + 1e-9) and np.all(box[2:] >= support[2:] - 1e-9)
        assert np.all(box[:2] > support[:2] - slack) and np.all(box[2:] < support[2:] + slack)


def test_line_integrals_match_the_numpy_reference():
    """A member at an oblique pose: the JAX renderer's line integrals and the independent
    NumPy implementation's agree (posed parts, carving, plates)."""
    for family, seed in (("handgun", 6), ("razor_blade", 5)):
        member = sim.draw_threat(family, seed, angles=(0.4, -0.7, 1.9), center=(5.0, -8.0, 3.0))
        scene = _alone(member)
        jax_image = np.asarray(sim.line_integrals(scene, RIG, 0.8))
        reference = sim.line_integrals_numpy(scene, RIG, 0.8)
        np.testing.assert_allclose(jax_image, reference, rtol=1e-9, atol=1e-9)
        assert reference.max() > 0.05


def test_angles_of_rotation_round_trip_and_gimbal_lock():
    rng = np.random.default_rng(0)
    cases = [rng.uniform(-np.pi, np.pi, 3) for _ in range(20)]
    cases += [(0.3, np.pi / 2, -1.1), (-2.0, -np.pi / 2, 0.4), (0.0, np.pi / 2, 0.0)]
    for angles in cases:
        R = _rotation(angles)
        back = np.asarray(sim.angles_of_rotation(jnp.asarray(R)))
        np.testing.assert_allclose(_rotation(back), R, atol=1e-7)
    R = jnp.asarray(_rotation((0.3, np.pi / 2, -1.1)))
    grad = jax.jacfwd(sim.angles_of_rotation)(R)
    assert np.all(np.isfinite(np.asarray(grad)))


# --------------------------------------------------------------------------- areas


def _blade_area_mm2(L, W, c, nd, nh, sl, sw, re, rc, bevel, step=0.01):
    """Face-on area (mm^2) of a double-edge blade where its steel is at least half its
    thickness: the chamfered, notched plate less its slot and holes, without the outer half
    of each bevel (a fine NumPy grid of the dimensions)."""
    x = np.arange(-L / 2, L / 2, step) + step / 2
    y = np.arange(-W / 2, W / 2, step) + step / 2
    ax, ay = np.abs(x)[None, :], np.abs(y)[:, None]
    X, Y = x[None, :], y[:, None]
    plate = (L / 2 - ax) + (W / 2 - ay) >= c
    plate &= ~((ay < nh) & (L / 2 - ax < nd * (1 - ay / nh)))
    holes = (ax <= sl / 2) & (ay <= sw / 2)
    holes |= (ax - sl / 2) ** 2 + Y**2 <= re**2
    holes |= X**2 + Y**2 <= rc**2
    thick = (W / 2 - ay) >= bevel / 2
    return np.count_nonzero(plate & ~holes & thick) * step * step


def test_blade_face_on_and_edge_on_areas_from_its_dimensions():
    """A double-edge blade face-on covers the area its dimensions give; edge-on it covers its
    length times one pixel (a plate thinner than a pixel is widened to one): the edge-on /
    face-on ratio is that of the dimensions."""
    rig = sim.Rig(binning=2)  # 0.272 mm at the stage axis
    pixel = float(rig.pixel_mm) * rig.binning / float(rig.magnification)
    dims = dict(L=43.0, W=22.0, c=2.0, nd=2.0, nh=2.0, sl=30.0, sw=1.5, re=1.8, rc=3.0, bevel=1.0)
    values = dict(
        variant=0.1,
        double_length=43.0,
        double_width=22.0,
        double_thickness=0.1,
        double_chamfer=2.0,
        double_notch_depth=2.0,
        double_notch_height=2.0,
        double_slot_length=30.0,
        double_slot_width=1.5,
        double_end_holes=1.8,
        double_centre_hole=3.0,
        double_lobes=0.0,
        double_teeth=0.0,
        double_bevel=1.0,
    )
    full = _mu("steel") * 0.1
    face = _integrals(_member("razor_blade", 0, **values), rig)
    face_area = np.count_nonzero(face > full / 2) * pixel**2
    expected = _blade_area_mm2(**dims)
    assert face_area == pytest.approx(expected, rel=0.03)
    # edge-on: the plate's normal across the beam, its centre a quarter pixel off a row
    edge = _integrals(
        _member("razor_blade", 0, angles=(0.0, 0.0, 0.0), center=(0, 0, pixel / 4), **values), rig
    )
    edge_area = np.count_nonzero(edge > 0) * pixel**2
    assert edge_area == pytest.approx(43.0 * pixel, rel=0.03)
    assert edge_area / face_area == pytest.approx(43.0 * pixel / expected, rel=0.05)


def test_pistol_edge_on_area_within_its_dimensions():
    """Seen from above (the beam along the grip), a pistol's footprint holds its slide's top
    (length x width) and lies in its box's length x thickness; face-on it holds the slide's
    side (length x height): the edge-on / face-on ratio lies between the bounds these give,
    with the magnifications of the nearest and farthest depth."""
    member = _member("handgun", 1, **PISTOL)
    extent = 2 * np.asarray(member.half_extent)
    sdd, sod = float(RIG.source_detector_mm), float(RIG.source_object_mm)
    pitch = float(RIG.pixel_mm) * RIG.binning
    depth = np.linalg.norm(extent) / 2
    near, far = (sdd / (sod - depth) / pitch) ** 2, (sdd / (sod + depth) / pitch) ** 2
    face = np.count_nonzero(_integrals(member) > 0.05)
    top = np.count_nonzero(
        _integrals(_member("handgun", 1, angles=(0.0, 0.0, 0.0), **PISTOL)) > 0.05
    )
    assert 180.0 * 30.0 * far <= face <= extent[0] * extent[1] * near
    assert 180.0 * 30.0 * far <= top <= extent[0] * extent[2] * near
    ratio = top / face
    assert (180.0 * 30.0 * far) / (extent[0] * extent[1] * near) <= ratio
    assert ratio <= (extent[0] * extent[2] * near) / (180.0 * 30.0 * far)


# --------------------------------------------------------------------------- compilation


def _compiled(caplog, names):
    return sum(
        r.getMessage().startswith("Compiling") and any(n in r.getMessage() for n in names)
        for r in caplog.records
    )


def test_one_compilation_for_every_member(caplog):
    """Members of a family have one structure; building them (jitted in the key) compiles
    once, and rendering and boxing them at most once each (once compiled, new members add
    no compilation). Members differ; the same seed gives the same member."""
    caplog.set_level(logging.WARNING, logger="jax")
    names = ["_line_integrals", "_threat_box"]
    members = [sim.draw_threat("handgun", s) for s in (0, 3, 4, 5)]  # pistols and revolvers
    assert len({float(m.parameters[0]) >= 0.5 for m in members}) == 2
    structure = jax.tree.structure(members[0])
    assert all(jax.tree.structure(m) == structure for m in members)
    build = jax.jit(lambda key: sim.draw_threat("handgun", key))
    with jax.log_compiles():
        for s in range(4):
            build(jax.random.key(s))
        assert _compiled(caplog, ["<lambda>"]) == 1  # the counter sees compilations
        images = [np.asarray(sim.line_integrals(_alone(m), RIG, 0.2)) for m in members]
        boxes = [np.asarray(sim.threat_box(_alone(m), RIG, 0.2)) for m in members]
        warm = _compiled(caplog, names)
        assert warm <= 2
        for s in (6, 7, 8):
            other = _alone(sim.draw_threat("handgun", s))
            sim.line_integrals(other, RIG, 0.2)
            sim.threat_box(other, RIG, 0.2)
        assert _compiled(caplog, names) == warm
    for i in range(len(members)):
        for j in range(i):
            assert np.abs(images[i] - images[j]).max() > 1.0
            assert np.abs(boxes[i] - boxes[j]).max() > 2.0
    again = sim.draw_threat("handgun", 4)
    np.testing.assert_array_equal(np.asarray(again.parameters), np.asarray(members[2].parameters))
    np.testing.assert_array_equal(
        np.asarray(sim.line_integrals(_alone(again), RIG, 0.2)), images[2]
    )


# --------------------------------------------------------------------------- bags


def test_make_bag_holds_a_family_member(caplog):
    """A bag takes a member: placed inside the bag like the default threats, named by its
    family, its box that of its rendered pixels; a bag with another member renders its
    threat with the same compiled code."""
    caplog.set_level(logging.WARNING, logger="jax")
    member = sim.draw_threat("handgun", 5)
    bag = sim.make_bag(jax.random.key(2), threat=member, n_clutter=3)
    assert bag.threat_name == "handgun" and isinstance(bag.threat, sim.Assembly)
    np.testing.assert_array_equal(np.asarray(bag.threat.parameters), np.asarray(member.parameters))
    R = _rotation(np.asarray(bag.threat.angles[0]))
    half = np.asarray(bag.threat.half_extent)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    inside = np.asarray(bag.threat.center[0]) + corners @ R.T
    assert np.all(np.abs(inside) <= np.asarray((150.0, 62.0, 118.0)) + 1e-6)
    gamma = 0.7
    with jax.log_compiles():
        alone = np.asarray(sim.line_integrals(bag, RIG, gamma, only_threat=True))
        box = np.asarray(sim.threat_box(bag, RIG, gamma))
        before = _compiled(caplog, ["_line_integrals", "_threat_box"])
        other = sim.make_bag(jax.random.key(3), threat=sim.draw_threat("handgun", 6), n_clutter=3)
        sim.line_integrals(other, RIG, gamma, only_threat=True)
        sim.threat_box(other, RIG, gamma)
        assert _compiled(caplog, ["_line_integrals", "_threat_box"]) == before
    rows, cols = np.nonzero(alone > 1e-9)
    support = np.array([cols.min(), rows.min(), cols.max(), rows.max()], float)
    assert np.all(np.abs(box - support) < 1.0)
    assert 0.05 < float(sim.visibility(bag, RIG, gamma)) < 1.2


# --------------------------------------------------------------------------- errors


def test_errors_name_the_argument():
    with pytest.raises(ValueError, match="family"):
        sim.draw_threat("knife", 0)
    with pytest.raises(TypeError, match="key"):
        sim.draw_parameters("handgun", "seven")
    with pytest.raises(ValueError, match="parameters: expected shape"):
        sim.threat_from_parameters("razor_blade", jnp.zeros(3))
    p = sim.draw_parameters("razor_blade", 0)
    with pytest.raises(ValueError, match="parameters: expected finite"):
        sim.threat_from_parameters("razor_blade", p.at[2].set(jnp.nan))
    with pytest.raises(ValueError, match="name: razor_blade has no parameter"):
        sim.with_parameters("razor_blade", p, barrel=3.0)
    with pytest.raises(ValueError, match="center, angles"):
        sim.threat_from_parameters("razor_blade", p, center=(0.0, 0.0))
    with pytest.raises(ValueError, match="threat: expected one of"):
        sim.make_bag(jax.random.key(0), threat="knife")
    with pytest.raises(ValueError, match="size class|beyond the family"):
        sim.threat_from_parameters(
            "handgun",
            sim.with_parameters(
                "handgun", sim.draw_parameters("handgun", 0), variant=0.1, pistol_slide_length=400.0
            ),
        )
