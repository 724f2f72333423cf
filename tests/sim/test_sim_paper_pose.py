"""The paper's pose angles (alpha, beta, gamma) on the twin: round trips, the face-on pose,
the directions of the three rotations, the closed-form visibility of a thin plate, the stage
rotation, derivatives and errors."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxtyping import TypeCheckError

from xrayjax import sim
from xrayjax.geometry import project, rotation_matrix

RIG = sim.Rig(binning=8)  # 276 x 336: the angles do not depend on the binning
POSES = (
    (180.0, 0.0, 180.0),
    (120.0, 30.0, 150.0),
    (240.0, 90.0, 210.0),
    (150.0, -120.0, 20.0),
    (200.0, 60.0, 300.0),
    (95.0, 170.0, 0.5),
    (265.0, -179.0, 359.0),
)


def _alone(kind="handgun", center=(0.0, 0.0, 0.0)):
    threat = sim.procedural_threat(kind, center=center)
    return sim.make_scene([], threat=threat, threat_name=kind)


@pytest.fixture(scope="module")
def scenes():
    """The handgun alone on the stage axis, the razor blade off the axis (right, towards the
    source, above) and the handgun of a twin bag."""
    bag = sim.make_bag(jax.random.key(11), threat="handgun", n_clutter=2, textures="procedural")
    return {
        "axis": _alone(),
        "off_axis": _alone("razor_blade", center=(60.0, -40.0, 30.0)),
        "bag": bag,
    }


def _with_angles(scene, angles):
    """The scene with its threat's slab angles (wx, wy, wz) replaced."""
    return eqx.tree_at(lambda s: s.threat.angles, scene, jnp.asarray(angles)[None, :])


def _angle_error(a, b):
    """Absolute differences of angles in degrees, modulo 360."""
    return np.abs((np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0)


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("where", ("axis", "off_axis", "bag"))
def test_paper_pose_round_trip(scenes, where, pose):
    posed = sim.paper_pose_scene(scenes[where], RIG, *pose)
    got = np.asarray(sim.paper_pose_angles(posed, RIG, 0.0))
    assert _angle_error(got, pose).max() < 1e-8
    assert 90.0 <= got[0] <= 270.0 and -180.0 <= got[1] < 180.0 and 0.0 <= got[2] < 360.0
    # only the threat's angles change
    np.testing.assert_array_equal(posed.threat.center, scenes[where].threat.center)
    for a, b in zip(
        jax.tree.leaves(posed.groups), jax.tree.leaves(scenes[where].groups), strict=True
    ):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("pose", POSES[1:4])
def test_paper_pose_round_trip_at_another_view(scenes, pose):
    stage, tilt = np.deg2rad(35.0), np.deg2rad(-10.0)
    posed = sim.paper_pose_scene(scenes["bag"], RIG, *pose, stage_gamma=stage, tilt=tilt)
    got = np.asarray(sim.paper_pose_angles(posed, RIG, stage, tilt))
    assert _angle_error(got, pose).max() < 1e-8


def test_the_angles_of_every_orientation_give_it_back(scenes):
    """From the angles of random orientations, paper_pose_scene rebuilds the same rotation."""
    rng = np.random.default_rng(0)
    scene = scenes["off_axis"]
    for _ in range(10):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        angles = np.array(
            [np.arctan2(-R[1, 2], R[2, 2]), np.arcsin(R[0, 2]), np.arctan2(-R[0, 1], R[0, 0])]
        )
        turned = _with_angles(scene, angles)
        pose = np.asarray(sim.paper_pose_angles(turned, RIG, 0.4))
        back = sim.paper_pose_scene(turned, RIG, *pose, stage_gamma=0.4)
        np.testing.assert_allclose(rotation_matrix(*back.threat.angles[0]), R, rtol=0, atol=1e-9)


def test_face_on_upright_is_the_procedural_default_pose(scenes):
    """(180, 0, 180) is the twin's face-on training pose: the procedural threat's default
    angles, and the default threat is read as (180, 0, 180)."""
    scene = scenes["axis"]
    np.testing.assert_allclose(sim.paper_pose_angles(scene, RIG, 0.0), [180.0, 0.0, 180.0])
    turned = sim.paper_pose_scene(_with_angles(scene, [0.3, -0.2, 1.0]), RIG, 180, 0, 180)
    np.testing.assert_allclose(
        rotation_matrix(*turned.threat.angles[0]),
        rotation_matrix(-np.pi / 2, 0.0, 0.0),
        rtol=0,
        atol=1e-12,
    )


def _camera_points(scene, rig, local, gamma=0.0):
    """Camera-frame coordinates and pixels of points of the threat's local frame."""
    R_view, t = rig.pose(gamma)
    Rt = rotation_matrix(*scene.threat.angles[0])
    X = np.asarray(local) @ np.asarray(Rt).T + np.asarray(scene.threat.center[0])
    cam = X @ np.asarray(R_view).T + np.asarray(t)
    uv = np.asarray(project(rig.projection(gamma), jnp.asarray(X)))
    return cam, uv


def test_directions_of_the_three_rotations(scenes):
    """beta > 0 turns the threat clockwise in the image, alpha > 180 tips its top towards the
    source, gamma > 180 turns its right side away from the source (local x is right, local
    -y up at face-on)."""
    scene = scenes["axis"]
    centre_right_top = [[0.0, 0.0, 0.0], [50.0, 0.0, 0.0], [0.0, -50.0, 0.0]]
    _, uv = _camera_points(sim.paper_pose_scene(scene, RIG, 180, 0, 180), RIG, centre_right_top)
    assert uv[1, 0] > uv[0, 0] + 10 and abs(uv[1, 1] - uv[0, 1]) < 1e-6  # right is right
    assert uv[2, 1] < uv[0, 1] - 10 and abs(uv[2, 0] - uv[0, 0]) < 1e-6  # top is up
    _, uv = _camera_points(sim.paper_pose_scene(scene, RIG, 180, 90, 180), RIG, centre_right_top)
    assert uv[1, 1] > uv[0, 1] + 10 and abs(uv[1, 0] - uv[0, 0]) < 1e-6  # right turned down
    cam, _ = _camera_points(sim.paper_pose_scene(scene, RIG, 210, 0, 180), RIG, centre_right_top)
    np.testing.assert_allclose(cam[2, 2] - cam[0, 2], -50.0 * np.sin(np.deg2rad(30)), atol=1e-9)
    cam, _ = _camera_points(sim.paper_pose_scene(scene, RIG, 180, 0, 210), RIG, centre_right_top)
    np.testing.assert_allclose(cam[1, 2] - cam[0, 2], 50.0 * np.sin(np.deg2rad(30)), atol=1e-9)


@pytest.mark.parametrize("where", ("axis", "off_axis", "bag"))
def test_normal_against_the_ray_is_the_cosine_product(scenes, where):
    """The cosine between the plate's normal and the ray to its centre is
    |cos(alpha - 180) cos(gamma - 180)| whatever beta (the projected area of a thin plate)."""
    scene = scenes[where]
    rng = np.random.default_rng(1)
    for _ in range(6):
        a, b, g = rng.uniform(90, 270), rng.uniform(-180, 180), rng.uniform(0, 360)
        posed = sim.paper_pose_scene(scene, RIG, a, b, g)
        cam, _ = _camera_points(posed, RIG, [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
        normal, ray = cam[1] - cam[0], cam[0] / np.linalg.norm(cam[0])
        want = abs(np.cos(np.deg2rad(a - 180)) * np.cos(np.deg2rad(g - 180)))
        assert abs(abs(normal @ ray) - want) < 1e-9


def test_turning_the_stage_adds_to_gamma(scenes):
    """On the stage axis, a stage turn by d degrees adds d to gamma and leaves alpha and
    beta; off the axis at the axis' height the ray turns too: gamma grows by d plus the
    change of the ray's azimuth atan2(x, z) in the source frame."""
    start = (150.0, 30.0, 170.0)
    posed = sim.paper_pose_scene(scenes["axis"], RIG, *start)
    for d in (-60.0, -30.0, 10.0, 30.0, 60.0, 200.0):
        got = np.asarray(sim.paper_pose_angles(posed, RIG, np.deg2rad(d)))
        assert _angle_error(got, (start[0], start[1], start[2] + d)).max() < 1e-8

    off = _alone("razor_blade", center=(80.0, -50.0, 0.0))
    posed = sim.paper_pose_scene(off, RIG, 180.0, 0.0, 180.0)

    def azimuth(gamma):
        R_view, t = RIG.pose(gamma)
        c = np.asarray(R_view) @ np.asarray(off.threat.center[0]) + np.asarray(t)
        return np.degrees(np.arctan2(c[0], c[2]))

    for d in (-45.0, 20.0, 90.0):
        got = np.asarray(sim.paper_pose_angles(posed, RIG, np.deg2rad(d)))
        want = 180.0 + d + azimuth(np.deg2rad(d)) - azimuth(0.0)
        assert _angle_error(got[2], want) < 1e-8
        assert _angle_error(got[:2], (180.0, 0.0)).max() < 1e-8


def _support_extent(scene):
    """Widths (mm) of the threat's support along its local x and y (from its outline)."""
    local = np.asarray(scene.threat_outline)
    return np.ptp(local[:, 0]), np.ptp(local[:, 1])


@pytest.mark.parametrize(
    ("alpha", "gamma"), ((180.0, 120.0), (180.0, 240.0), (120.0, 180.0), (240.0, 180.0))
)
def test_visibility_of_a_thin_plate_is_the_cosine(alpha, gamma):
    """sim.visibility of the razor blade (a 0.6 mm plate) turned by 60 degrees is cos 60 =
    0.5 of face-on, up to what a parallel projection of a plate of thickness t and width W
    (across the turning axis) adds, t sin 60 / W, and one pixel at the stage axis on each of
    the two moving edges (the footprint's pixel count, 2 p / W): 0.037 across the width
    (gamma), 0.073 across the height (alpha)."""
    rig = sim.Rig()
    scene = _alone("razor_blade")
    face_on = sim.paper_pose_scene(scene, rig, 180, 0, 180)
    assert abs(float(sim.visibility(face_on, rig, 0.0)) - 1.0) < 1e-9
    posed = sim.paper_pose_scene(scene, rig, alpha, 0.0, gamma)
    width_x, width_y = _support_extent(scene)
    width = width_x if alpha == 180.0 else width_y
    t = float(scene.threat.thickness[0])
    pixel = float(rig.pixel_mm * rig.binning / rig.magnification)
    tolerance = (t * np.sin(np.deg2rad(60)) + 2 * pixel) / width
    assert tolerance < 0.08
    assert abs(float(sim.visibility(posed, rig, 0.0)) - 0.5) < tolerance


def test_visibility_of_the_handgun_falls_away_from_face_on():
    """The handgun (a 28 mm plate of varying fill) shows less at gamma 120 than at 150 (and
    at 240 than at 210), at 60 degrees less than face-on and more than the thin-plate cosine:
    its thickness adds t sin(theta) to the width, and the longer oblique chords lift faint
    parts of its fill above the footprint threshold (at 30 degrees the area may exceed
    face-on's)."""
    scene = _alone("handgun")
    vis = {
        g: float(sim.visibility(sim.paper_pose_scene(scene, RIG, 180, 0, g), RIG, 0.0))
        for g in (120.0, 150.0, 180.0, 210.0, 240.0)
    }
    assert abs(vis[180.0] - 1.0) < 1e-9
    for near, far in ((150.0, 120.0), (210.0, 240.0)):
        assert np.cos(np.deg2rad(60)) < vis[far] < min(vis[near], 1.0)


def test_jit_and_derivatives(scenes):
    """Jitted equals eager; the round trip's Jacobian is the identity; d gamma / d stage
    angle is 1 on the stage axis (against finite differences)."""
    scene = scenes["bag"]

    def round_trip(abg):
        posed = sim.paper_pose_scene(scene, RIG, abg[0], abg[1], abg[2])
        return sim.paper_pose_angles(posed, RIG, 0.0)

    abg = jnp.asarray([150.0, 40.0, 200.0])
    np.testing.assert_allclose(jax.jit(round_trip)(abg), round_trip(abg), atol=1e-10)
    np.testing.assert_allclose(jax.jacfwd(round_trip)(abg), np.eye(3), atol=1e-8)

    posed = sim.paper_pose_scene(scenes["axis"], RIG, 200.0, 10.0, 150.0)
    gamma = lambda s: sim.paper_pose_angles(posed, RIG, s)[2]
    h = 1e-6
    fd = (gamma(0.3 + h) - gamma(0.3 - h)) / (2 * h)
    np.testing.assert_allclose(jax.grad(gamma)(0.3), fd, rtol=1e-6)
    np.testing.assert_allclose(jax.grad(gamma)(0.3), 180.0 / np.pi, rtol=1e-9)


def test_errors_name_the_argument(scenes):
    free = sim.make_scene([sim.sphere((0, 0, 0), 5.0, "steel")])
    with pytest.raises(ValueError, match="scene: the scene has no threat"):
        sim.paper_pose_scene(free, RIG, 180, 0, 180)
    with pytest.raises(ValueError, match="scene: the scene has no threat"):
        sim.paper_pose_angles(free, RIG, 0.0)
    # wrong types and shapes: the run-time shape checks (on in the tests) or our own checks
    with pytest.raises((TypeError, TypeCheckError), match="scene"):
        sim.paper_pose_angles("bag", RIG, 0.0)
    with pytest.raises((TypeError, TypeCheckError), match="rig"):
        sim.paper_pose_scene(scenes["axis"], None, 180, 0, 180)
    with pytest.raises((ValueError, TypeCheckError), match="alpha_deg"):
        sim.paper_pose_scene(scenes["axis"], RIG, np.array([180.0, 170.0]), 0, 180)
    with pytest.raises(ValueError, match="beta_deg: expected a finite angle"):
        sim.paper_pose_scene(scenes["axis"], RIG, 180, float("nan"), 180)
    with pytest.raises(ValueError, match="gamma_deg: expected a finite angle"):
        sim.paper_pose_scene(scenes["axis"], RIG, 180, 0, float("inf"))
    with pytest.raises((ValueError, TypeCheckError), match="stage_gamma"):
        sim.paper_pose_angles(scenes["axis"], RIG, np.zeros(2))
    with pytest.raises((ValueError, TypeCheckError), match="tilt"):
        sim.paper_pose_angles(scenes["axis"], RIG, 0.0, np.zeros(2))
