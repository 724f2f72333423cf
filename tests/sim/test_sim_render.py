"""Renderer of the twin: exact chords, projection consistency, slabs, gradients, errors."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xraylib
from pixel_rays import pixel_rays

from xrayjax import sim
from xrayjax.geometry import project

ENERGY = 60.0
RIG = sim.Rig(binning=16, energy_kev=ENERGY)  # 138 x 168 pixels of 2.56 mm


def _rotation(angles):
    wx, wy, wz = angles
    cx, sx, cy, sy, cz, sz = np.cos(wx), np.sin(wx), np.cos(wy), np.sin(wy), np.cos(wz), np.sin(wz)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rx @ ry @ rz


def _project_numpy(P, X):
    h = np.asarray(P) @ np.append(np.asarray(X, float), 1.0)
    return h[:2] / h[2]


def _mu(formula, density):
    return xraylib.CS_Total_CP(formula, ENERGY) * density / 10.0


def test_mu_table_matches_xraylib():
    table = np.asarray(sim.mu_table(ENERGY))
    assert table[sim.material_index("aluminium")] == pytest.approx(_mu("Al", 2.70), rel=1e-3)
    assert table[sim.material_index("water")] == pytest.approx(_mu("H2O", 1.0), rel=1e-3)
    assert sim.material_mu("copper", ENERGY) == pytest.approx(_mu("Cu", 8.96), rel=1e-3)


# One scene with a sphere, a rotated box, a rotated cylinder and a hollow box, shared by the
# chord tests so that the renderer compiles once.
SPHERE = ((12.0, -20.0, 8.0), 30.0)
BOX = ((-40.0, 10.0, -30.0), (25.0, 15.0, 35.0), (0.3, -0.5, 0.9))
CYL = ((45.0, 25.0, 40.0), 14.0, 30.0, (1.1, 0.4, -0.2))
SHELL = ((0.0, 60.0, -70.0), (20.0, 12.0, 16.0), (0.2, 0.1, 0.4), 3.0)


@pytest.fixture(scope="module")
def shapes_scene():
    objs = [
        sim.sphere(SPHERE[0], SPHERE[1], "steel"),
        sim.box(BOX[0], BOX[1], "aluminium", BOX[2]),
        sim.cylinder(CYL[0], CYL[1], CYL[2], "water", CYL[3]),
        sim.box(SHELL[0], SHELL[1], "pmma", SHELL[2], wall=SHELL[3]),
    ]
    return sim.make_scene(objs)


def _inside_box(x, center, half, angles):
    local = (x - np.asarray(center)) @ _rotation(angles)
    return np.all(np.abs(local) <= np.asarray(half), axis=-1)


def _inside_cylinder(x, center, radius, half_length, angles):
    local = (x - np.asarray(center)) @ _rotation(angles)
    return (local[..., 0] ** 2 + local[..., 1] ** 2 <= radius**2) & (
        np.abs(local[..., 2]) <= half_length
    )


def _sampled_chord(centre, d, target, radius, inside, n=4000):
    """Chord length by dense sampling of the ray near `target` (error < 2 steps)."""
    t0 = d @ (np.asarray(target) - centre)
    t = t0[:, None] + np.linspace(-radius, radius, n)[None, :]
    x = centre[None, None, :] + t[..., None] * d[:, None, :]
    step = 2 * radius / (n - 1)
    return inside(x).sum(axis=1) * step, 2 * step


def test_sphere_chord_is_exact(shapes_scene):
    gamma = 0.7
    L = np.asarray(sim.line_integrals(shapes_scene, RIG, gamma))
    centre, d = pixel_rays(RIG.projection(gamma), RIG.image_shape)
    c, r = np.asarray(SPHERE[0]), SPHERE[1]
    foot = centre + ((c - centre) @ d.reshape(-1, 3).T).reshape(d.shape[:2])[..., None] * d
    dist2 = np.sum((foot - c) ** 2, axis=-1)
    mu = float(sim.mu_table(ENERGY)[sim.material_index("steel")])
    expected = mu * 2 * np.sqrt(np.maximum(r**2 - dist2, 0.0))
    # only pixels whose rays meet nothing but the sphere
    inner = dist2 < (r - 0.5) ** 2
    alone = np.zeros(RIG.image_shape, bool)
    alone[inner] = _sampled_others(centre, d, inner) == 0
    hit = _erode(alone)
    assert hit.sum() > 100
    np.testing.assert_allclose(L[hit], expected[hit], rtol=1e-9, atol=1e-9)


def _erode(mask):
    """Pixels of `mask` whose 8 neighbours are in it too."""
    out = mask.copy()
    padded = np.pad(mask, 1)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            out &= padded[1 + dy : 1 + dy + mask.shape[0], 1 + dx : 1 + dx + mask.shape[1]]
    return out


def _sampled_others(centre, d, mask):
    """Chords of the rays in `mask` through the box, cylinder and shell (sampled)."""
    out = np.zeros(mask.sum())
    dm = d[mask]
    for target, radius, inside in _others():
        chord, _ = _sampled_chord(centre, dm, target, radius, inside, n=600)
        out += chord
    return out


def _others():
    return [
        (BOX[0], 46.0, lambda x: _inside_box(x, *BOX)),
        (CYL[0], 34.0, lambda x: _inside_cylinder(x, *CYL)),
        (SHELL[0], 29.0, lambda x: _inside_box(x, *SHELL[:3])),
    ]


@pytest.mark.parametrize("which", ["box", "cylinder", "shell"])
def test_box_cylinder_and_shell_chords_match_dense_sampling(shapes_scene, which):
    gamma = 0.7
    L = np.asarray(sim.line_integrals(shapes_scene, RIG, gamma))
    P = RIG.projection(gamma)
    centre, d = pixel_rays(P, RIG.image_shape)
    table = np.asarray(sim.mu_table(ENERGY))
    if which == "box":
        target, radius = BOX[0], 46.0
        mu = table[sim.material_index("aluminium")]

        def inside(x):
            return _inside_box(x, *BOX)
    elif which == "cylinder":
        target, radius = CYL[0], 34.0
        mu = table[sim.material_index("water")]

        def inside(x):
            return _inside_cylinder(x, *CYL)
    else:
        target, radius = SHELL[0], 29.0
        mu = table[sim.material_index("pmma")]
        inner = tuple(np.asarray(SHELL[1]) - SHELL[3])

        def inside(x):
            return _inside_box(x, SHELL[0], SHELL[1], SHELL[2]) & ~_inside_box(
                x, SHELL[0], inner, SHELL[2]
            )

    # pixels around the target's projection
    uv = _project_numpy(P, target)
    rows, cols = RIG.image_shape
    v, u = np.mgrid[0:rows, 0:cols]
    near = np.hypot(u - uv[0], v - uv[1]) < radius * 1.6 / 2.56 + 2
    chord, tol = _sampled_chord(centre, d[near], target, radius, inside)
    others = np.zeros(near.sum())
    for t2, r2, in2 in _others() + [(SPHERE[0], SPHERE[1], _inside_sphere)]:
        if t2 != target:
            others += _sampled_chord(centre, d[near], t2, r2, in2, n=600)[0]
    clear = np.zeros(RIG.image_shape, bool)
    clear[near] = others == 0
    clear = _erode(clear)
    got = L[near][clear[near]] / mu
    want = chord[clear[near]]
    assert (want > 0).sum() > 30
    np.testing.assert_allclose(got, want, atol=tol + 1e-9)


def _inside_sphere(x):
    return np.sum((x - np.asarray(SPHERE[0])) ** 2, axis=-1) <= SPHERE[1] ** 2


def test_centroid_of_small_sphere_lies_at_its_projection():
    rig = sim.Rig(binning=8)
    points = [(0.0, 0.0, 0.0), (80.0, -50.0, 60.0), (-120.0, 70.0, -90.0)]
    scene = sim.make_scene([sim.sphere(x, 2.0, "steel") for x in points])
    for gamma, tilt in ((0.0, 0.0), (0.9, 0.0), (2.5, 0.1), (4.0, -0.15)):
        L = np.asarray(sim.line_integrals(scene, rig, gamma, tilt))
        P = rig.projection(gamma, tilt)
        for x in points:
            uv = np.asarray(project(P, jnp.asarray(x)))
            u0, v0 = np.round(uv).astype(int)
            win = L[v0 - 6 : v0 + 7, u0 - 6 : u0 + 7]
            assert win.sum() > 0
            vv, uu = np.mgrid[v0 - 6 : v0 + 7, u0 - 6 : u0 + 7]
            centroid = np.array([(uu * win).sum(), (vv * win).sum()]) / win.sum()
            assert np.linalg.norm(centroid - uv) < 0.5


def test_projection_agrees_with_pixelpixel_rays():
    P = np.asarray(RIG.projection(1.3, 0.2))
    R, t = (np.asarray(a) for a in RIG.pose(1.3, 0.2))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    K = np.asarray(RIG.intrinsics())
    np.testing.assert_allclose(P, K @ np.concatenate([R, t[:, None]], 1), atol=1e-9)
    rows, cols = RIG.image_shape
    assert K[0, 2] == pytest.approx((cols - 1) / 2) and K[1, 2] == pytest.approx((rows - 1) / 2)
    assert K[0, 0] == pytest.approx(1000.0 / (0.16 * 16))
    # gamma turns the object about its Z axis: the stage axis projects onto the centre column
    for z in (-100.0, 0.0, 100.0):
        u = np.asarray(_project_numpy(RIG.projection(0.4), (0.0, 0.0, z)))
        assert u[0] == pytest.approx((cols - 1) / 2, abs=1e-9)
    # object +Z is up in the image, +X to the right at gamma = 0
    up = np.asarray(_project_numpy(RIG.projection(0.0), (0.0, 0.0, 50.0)))
    right = np.asarray(_project_numpy(RIG.projection(0.0), (50.0, 0.0, 0.0)))
    assert up[1] < (rows - 1) / 2 and right[0] > (cols - 1) / 2


def _face_on_slab_scene(texture, texel_mm, thickness):
    rows, cols = texture.shape
    half = (cols * texel_mm / 2, rows * texel_mm / 2)
    s = sim.slab((0.0, 0.0, 0.0), half, thickness, texture, "aluminium", (-np.pi / 2, 0.0, 0.0))
    return sim.make_scene([s])


def test_face_on_slab_reproduces_its_image():
    rig = sim.Rig(binning=8, energy_kev=ENERGY)  # 276 x 336
    rng = np.random.default_rng(3)
    image = rng.uniform(0.0, 1.0, (40, 60))
    texel = float(rig.pixel_mm * rig.binning / rig.magnification)  # one texel per pixel
    thickness = 0.6
    scene = _face_on_slab_scene(image, texel, thickness)
    L = np.asarray(sim.line_integrals(scene, rig, 0.0))
    rows, cols = rig.image_shape
    r0, c0 = (rows - 40) // 2, (cols - 60) // 2
    mu = float(sim.mu_table(ENERGY)[sim.material_index("aluminium")])
    centre, d = pixel_rays(rig.projection(0.0), rig.image_shape)
    secant = 1.0 / np.abs(d[..., 1])  # slab normal is the object Y axis
    got = L[r0 : r0 + 40, c0 : c0 + 60] / (mu * thickness * secant[r0 : r0 + 40, c0 : c0 + 60])
    # samples along the oblique chord move at most width/2 * tan(theta) off the texel centre
    # (a plate thinner than a pixel is rendered one pixel wide)
    tan = np.sqrt(secant[r0 : r0 + 40, c0 : c0 + 60] ** 2 - 1).max()
    shift = max(thickness, texel) / 2 * tan / texel
    gradient = max(np.abs(np.diff(image, axis=0)).max(), np.abs(np.diff(image, axis=1)).max())
    bound = 2 * shift * gradient + 1e-9
    assert np.abs(got - image).max() <= bound
    assert bound < 0.05


def test_relief_slab_matches_dense_sampling_and_converges():
    # a steel plate 100 x 60 mm, 20 mm thick at its right end and 5 mm at its left end
    half, thickness = np.array([50.0, 30.0]), 20.0
    cols = 24
    xs = (np.arange(cols) + 0.5) / cols * 2 * half[0] - half[0]  # texel centres
    profile = 0.25 + 0.75 * (xs + half[0]) / (2 * half[0])
    relief = np.tile(profile, (12, 1))
    texture = np.ones((12, cols))
    angles = (-np.pi / 2, 0.0, 0.3)
    gamma = 1.1  # rays cross the plate obliquely, along its relief

    def scene(samples, rel=relief):
        plate = sim.slab(
            (0.0, 0.0, 0.0), half, thickness, texture, "steel", angles, 1.0, samples, rel
        )
        return sim.make_scene([plate])

    def fade(a, h, n):
        # bilinear texture of ones: 1 between texel centres, half at the plate's border
        texel = 2 * h / n
        return np.interp(
            a, [-h - texel / 2, -h + texel / 2, h - texel / 2, h + texel / 2], [0, 1, 1, 0]
        )

    def inside(x):  # material density along the ray (texture times the height field)
        local = x @ _rotation(angles)  # R^T x for row vectors
        top = np.interp(local[..., 0], xs, profile) * thickness / 2
        solid = (
            (np.abs(local[..., 0]) <= half[0])
            & (np.abs(local[..., 1]) <= half[1])
            & (np.abs(local[..., 2]) <= top)
        )
        return solid * fade(local[..., 0], half[0], cols) * fade(local[..., 1], half[1], 12)

    centre, d = pixel_rays(RIG.projection(gamma), RIG.image_shape)
    rows, cols_img = RIG.image_shape
    v, u = np.mgrid[0:rows, 0:cols_img]
    uv = _project_numpy(RIG.projection(gamma), (0.0, 0.0, 0.0))
    near = np.hypot(u - uv[0], v - uv[1]) < 62 * 1.2 / 2.56
    want, tol = _sampled_chord(centre, d[near], (0.0, 0.0, 0.0), 62.0, inside)
    mu = float(sim.mu_table(ENERGY)[sim.material_index("steel")])
    errors = {}
    for samples in (4, 16, 64):
        L = np.asarray(sim.line_integrals(scene(samples), RIG, gamma))
        assert np.all(L[~near] == 0)
        errors[samples] = np.abs(L[near] / mu - want)
    assert want.max() > 25.0 and (want > 0).sum() > 100
    # midpoint rule over the chord's segments: first order in the segment length
    assert errors[4].max() < 2.0 and errors[16].max() < 0.5
    assert errors[64].max() < 0.1 + tol
    assert errors[64].mean() < errors[16].mean() / 3 < errors[4].mean() / 9
    # a relief of ones is the plain plate
    flat = np.asarray(sim.line_integrals(scene(4, np.ones_like(relief)), RIG, gamma))
    plain = sim.make_scene([sim.slab((0.0, 0.0, 0.0), half, thickness, texture, "steel", angles)])
    np.testing.assert_allclose(flat, np.asarray(sim.line_integrals(plain, RIG, gamma)), atol=1e-9)
    with pytest.raises(ValueError, match="relief"):
        sim.slab((0.0, 0.0, 0.0), half, thickness, texture, "steel", relief=relief * 2)
    with pytest.raises((ValueError, TypeError), match="relief"):
        sim.slab((0.0, 0.0, 0.0), half, thickness, texture, "steel", relief=relief[:4])


def test_edge_on_footprint_shrinks_as_cos():
    rig = sim.Rig(binning=8)
    texture = np.ones((8, 8))
    areas = []
    angles = (0.0, 30.0, 60.0, 75.0, 90.0)
    for phi in angles:
        s = sim.slab(
            (0.0, 0.0, 0.0),
            (60.0, 40.0),
            0.5,
            texture,
            "steel",
            (-np.pi / 2, np.deg2rad(phi), 0.0),
        )
        scene = sim.make_scene([s])
        L = np.asarray(sim.line_integrals(scene, rig, 0.0))
        areas.append((L > 1e-6).sum())
    a0 = areas[0]
    width = max(0.5, float(rig.pixel_mm * rig.binning / rig.magnification))
    for phi, area in zip(angles[1:4], areas[1:4], strict=True):
        phi = np.deg2rad(phi)
        expected = np.cos(phi) + width / 120.0 * np.sin(phi)  # plate plus its rim
        assert area / a0 == pytest.approx(expected, rel=0.03)
    # exactly edge-on, a 0.5 mm plate still shows as a line one or two pixels wide
    assert 0 < areas[-1] <= 3 * (80.0 * float(rig.magnification) / 1.28)


def test_gradients_match_finite_differences():
    rig = sim.Rig(binning=16)
    objs = [
        sim.sphere((5.0, 0.0, 3.0), 25.0, "aluminium"),
        sim.box((-30.0, 10.0, -20.0), (8.0, 6.0, 10.0), "pmma", (0.2, 0.3, 0.1)),
        sim.slab(
            (10.0, -30.0, 30.0),
            (30.0, 20.0),
            2.0,
            np.random.default_rng(0).uniform(0.2, 1.0, (12, 18)),
            "steel",
            (-1.4, 0.2, 0.1),
        ),
    ]
    scene = sim.make_scene(objs)
    assert [g.center.shape[0] for g in scene.groups] == [1, 1, 1]
    L0 = np.asarray(sim.line_integrals(scene, rig, 0.3, edge_mm=0.2))
    pixels = np.argwhere(L0 > 0.05)
    pixels = pixels[:: max(1, len(pixels) // 40)]

    def with_centers(centers):
        return eqx.tree_at(lambda sc: [g.center for g in sc.groups], scene, list(centers))

    def pixel_sum(centers, rig):
        L = sim.line_integrals(with_centers(centers), rig, 0.3, edge_mm=0.2)
        return jnp.sum(L[pixels[:, 0], pixels[:, 1]])

    centers = [g.center for g in scene.groups]
    grad = jax.grad(pixel_sum)(centers, rig)
    h = 1e-4
    for gi in range(3):
        for axis in range(3):
            delta = np.zeros((1, 3))
            delta[0, axis] = h
            up = [c + delta if i == gi else c for i, c in enumerate(centers)]
            down = [c - delta if i == gi else c for i, c in enumerate(centers)]
            fd = (pixel_sum(up, rig) - pixel_sum(down, rig)) / (2 * h)
            assert float(grad[gi][0, axis]) == pytest.approx(float(fd), rel=1e-4, abs=1e-6)
    # and with respect to a rig parameter (the renderer then uses whole-image windows)
    tangent = jax.tree.map(jnp.zeros_like, rig)
    tangent = eqx.tree_at(lambda r: r.source_object_mm, tangent, jnp.asarray(1.0))
    _, d_rig = jax.jvp(lambda r: pixel_sum(centers, r), (rig,), (tangent,))
    hr = 1e-3
    plus = pixel_sum(centers, sim.Rig(binning=16, source_object_mm=850.0 + hr))
    minus = pixel_sum(centers, sim.Rig(binning=16, source_object_mm=850.0 - hr))
    assert float(d_rig) == pytest.approx(float((plus - minus) / (2 * hr)), rel=1e-4, abs=1e-6)


def test_float32_small_sphere_far_from_source():
    rig32 = jax.tree.map(
        lambda x: x.astype(jnp.float32) if jnp.issubdtype(x.dtype, jnp.floating) else x,
        sim.Rig(binning=8),
    )
    scene = sim.make_scene([sim.sphere((30.0, -60.0, 20.0), 1.5, "steel")])
    scene32 = jax.tree.map(
        lambda x: x.astype(jnp.float32) if jnp.issubdtype(x.dtype, jnp.floating) else x, scene
    )
    L64 = np.asarray(sim.line_integrals(scene, sim.Rig(binning=8), 0.4))
    L32 = np.asarray(sim.line_integrals(scene32, rig32, 0.4))
    assert L32.dtype == np.float32
    assert L64.max() > 1.0
    hit = L64 > 0.3
    np.testing.assert_allclose(L32[hit], L64[hit], rtol=2e-3)


def test_render_vmap_over_gamma_equals_loop_and_display():
    scene = sim.make_scene([sim.sphere((0.0, 0.0, 0.0), 30.0, "aluminium")])
    gammas = jnp.array([0.0, 0.5, 1.0])
    batched = jax.vmap(lambda g: sim.render(scene, RIG, g))(gammas)
    for i, g in enumerate(gammas):
        one = sim.render(scene, RIG, g)
        np.testing.assert_allclose(batched[i], one, atol=1e-9)
    L = np.asarray(sim.line_integrals(scene, RIG, 0.0))
    # linear display: gray = black + (white - black) * (I/I0)**gain
    flat = sim.Rig(binning=16, energy_kev=ENERGY, tone=sim.TONE_KNOTS, gain=1.3, black=5.0)
    gray = np.asarray(sim.render(scene, flat, 0.0, blur=False))
    expected = 5.0 + (float(flat.white) - 5.0) * np.exp(-1.3 * L)
    np.testing.assert_allclose(gray, np.clip(expected, 0, 255), atol=1e-9)
    # the default (fitted) tone curve: piecewise linear in the optical density
    gray = np.asarray(sim.render(scene, RIG, 0.0, blur=False))
    knots, tone = np.asarray(sim.TONE_KNOTS), np.asarray(RIG.tone)
    inside = (L > 0) & (L < knots[-1])
    assert L[inside].max() > 1.0
    shown = np.interp(L[inside], knots, tone)
    expected = float(RIG.black) + (float(RIG.white) - float(RIG.black)) * np.exp(
        -float(RIG.gain) * shown
    )
    np.testing.assert_allclose(gray[inside], expected, atol=1e-9)
    assert gray.max() == pytest.approx(float(RIG.white))
    noisy = sim.render(scene, RIG, 0.0, jax.random.key(0), quantize=True)
    assert noisy.dtype == jnp.uint8
    assert 0 < np.std(np.asarray(noisy)[:10, :10].astype(float)) < 10


def test_tone_curve_extends_linearly_and_inverts():
    apply_tone, invert_tone = sim.apply_tone, sim.invert_tone
    rig = sim.Rig()
    knots, tone = np.asarray(sim.TONE_KNOTS), np.asarray(rig.tone)
    density = np.array([-0.4, -0.01, 0.0, 0.02, 0.5, 1.9, knots[-1], knots[-1] + 2.5])
    shown = np.asarray(apply_tone(jnp.asarray(density), sim.TONE_KNOTS, rig.tone))
    lo = (tone[1] - tone[0]) / (knots[1] - knots[0])
    hi = (tone[-1] - tone[-2]) / (knots[-1] - knots[-2])
    np.testing.assert_allclose(shown[:2], tone[0] + lo * density[:2], rtol=1e-12)
    np.testing.assert_allclose(shown[2:7], np.interp(density[2:7], knots, tone), rtol=1e-12)
    np.testing.assert_allclose(shown[7], tone[-1] + hi * 2.5, rtol=1e-12)
    np.testing.assert_allclose(invert_tone(shown, rig), density, atol=1e-12)
    grad = jax.grad(lambda d: apply_tone(d, sim.TONE_KNOTS, rig.tone))(jnp.asarray(0.7))
    i = np.searchsorted(knots, 0.7)
    assert float(grad) == pytest.approx((tone[i] - tone[i - 1]) / (knots[i] - knots[i - 1]))


def test_bad_inputs_raise_clear_errors():
    scene = sim.make_scene([sim.sphere((0.0, 0.0, 0.0), 10.0, "steel")])
    with pytest.raises((ValueError, TypeError), match="gamma"):
        sim.line_integrals(scene, RIG, jnp.zeros(2))
    with pytest.raises(ValueError, match="binning"):
        sim.Rig(binning=0)
    with pytest.raises(ValueError, match="energy_kev"):
        sim.Rig(energy_kev=5.0)
    with pytest.raises(ValueError, match="source_object_mm"):
        sim.Rig(source_object_mm=1200.0)
    with pytest.raises(ValueError, match="pixel_mm"):
        sim.Rig(pixel_mm=-0.1)
    with pytest.raises(ValueError, match="tone"):
        sim.Rig(tone=np.asarray(sim.TONE_KNOTS)[::-1])
    with pytest.raises(ValueError, match="tone"):
        sim.Rig(tone=(0.0, 1.0))
    with pytest.raises(ValueError, match="material"):
        sim.sphere((0.0, 0.0, 0.0), 1.0, "unobtainium")
    with pytest.raises(ValueError, match="center"):
        sim.sphere((0.0, 0.0), 1.0, "steel")
    with pytest.raises(ValueError, match="center"):
        sim.sphere((0.0, np.nan, 0.0), 1.0, "steel")
    with pytest.raises(ValueError, match="size"):
        sim.box((0.0, 0.0, 0.0), (1.0, -1.0, 1.0), "steel")
    with pytest.raises(ValueError, match="texture"):
        sim.slab((0.0, 0.0, 0.0), (1.0, 1.0), 1.0, -np.ones((4, 4)), "steel")
    with pytest.raises(ValueError, match="edge_mm"):
        sim.line_integrals(scene, RIG, 0.0, edge_mm=-1.0)
    with pytest.raises(TypeError, match="scene"):
        sim.line_integrals("bag", RIG, 0.0)
    far = sim.make_scene([sim.sphere((0.0, 900.0, 0.0), 10.0, "steel")])
    with pytest.raises(ValueError, match="source_object_mm"):
        sim.line_integrals(far, RIG, 0.0)
    with pytest.raises(ValueError, match="energy_kev"):
        sim.material_mu("steel", 500.0)


def _plate(material, half_mm, thickness, y):
    return sim.slab(
        (0.0, y, 0.0),
        (half_mm, half_mm),
        thickness,
        np.ones((4, 4)),
        material,
        (-np.pi / 2, 0.0, 0.0),
    )


def test_threat_contrast_is_beer_lambert_over_the_clutter_in_front():
    # Identity tone, no black level: gray = white * (I/I0)**gain, so a threat of attenuation
    # A behind clutter of attenuation B changes the gray by white * e^{-gain B} (1 - e^{-gain A})
    # (near the axis, rays cross both plates almost square: secants within 0.1%).
    rig = sim.Rig(binning=8, energy_kev=ENERGY, tone=sim.TONE_KNOTS, black=0.0, gain=1.3)
    threat = _plate("steel", 4.0, 0.5, 0.0)
    mu_s = sim.material_mu("steel", ENERGY)
    mu_a = sim.material_mu("aluminium", ENERGY)
    white, gain = float(rig.white), float(rig.gain)
    alone = sim.make_scene([], threat=threat, threat_name="razor_blade")
    expected = white * (1.0 - np.exp(-gain * mu_s * 0.5))
    got = float(sim.threat_contrast(alone, rig, 0.0, blur=False))
    assert got == pytest.approx(expected, rel=2e-3)
    for t_al in (5.0, 20.0):
        scene = sim.make_scene(
            [_plate("aluminium", 30.0, t_al, -40.0)], threat=threat, threat_name="razor_blade"
        )
        expected_c = expected * np.exp(-gain * mu_a * t_al)
        got_c = float(sim.threat_contrast(scene, rig, 0.0, blur=False))
        assert got_c == pytest.approx(expected_c, rel=5e-3)
        assert got_c < got
    # the detector blur and scatter spread the change over the plate's surroundings
    blurred = float(sim.threat_contrast(alone, rig, 0.0))
    assert 0.5 * expected < blurred < got


def test_threat_exposure_is_visibility_and_contrast_at_once():
    rig = sim.Rig(binning=8)
    bag = sim.make_bag(jax.random.key(22001), threat="razor_blade", textures="procedural")
    for gamma, tilt in ((0.3, 0.0), (1.4, 0.2)):
        vis, contrast = sim.threat_exposure(bag, rig, gamma, tilt)
        assert float(vis) == float(sim.visibility(bag, rig, gamma, tilt))
        assert float(contrast) == float(sim.threat_contrast(bag, rig, gamma, tilt))
        sharp = sim.threat_exposure(bag, rig, gamma, tilt, blur=False)[1]
        assert float(sharp) == float(sim.threat_contrast(bag, rig, gamma, tilt, blur=False))
    with pytest.raises(ValueError, match="no threat"):
        sim.threat_exposure(sim.make_scene([_plate("aluminium", 30.0, 5.0, 0.0)]), rig, 0.0)


def test_threat_contrast_refuses_a_scene_without_threat():
    scene = sim.make_scene([_plate("aluminium", 30.0, 5.0, 0.0)])
    with pytest.raises(ValueError, match="no threat"):
        sim.threat_contrast(scene, sim.Rig(binning=8), 0.0)
