"""Bags, threats, ground-truth boxes, visibility and sequences of the twin."""

import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from xrayjax import sim
from xrayjax.geometry import rotation_matrix

RIG = sim.Rig(binning=8)  # 276 x 336


@pytest.fixture(scope="module")
def bag():
    return sim.make_bag(jax.random.key(7), threat="handgun", n_clutter=6, textures="procedural")


def _leaves(scene):
    return [np.asarray(x) for x in jax.tree.leaves(scene)]


def test_make_bag_textures_are_procedural_unless_asked_for(bag, monkeypatch, tmp_path):
    # a GDXray folder in the environment changes nothing unless textures="gdxray"
    monkeypatch.setenv("XRAYJAX_GDXRAY", str(tmp_path))
    default = sim.make_bag(jax.random.key(7), threat="handgun", n_clutter=6)
    assert all(np.array_equal(a, b) for a, b in zip(_leaves(bag), _leaves(default), strict=True))


def test_make_bag_is_deterministic_and_varies_with_key(bag):
    again = sim.make_bag(jax.random.key(7), threat="handgun", n_clutter=6, textures="procedural")
    other = sim.make_bag(jax.random.key(8), threat="handgun", n_clutter=6, textures="procedural")
    assert all(np.array_equal(a, b) for a, b in zip(_leaves(bag), _leaves(again), strict=True))
    assert not np.array_equal(np.asarray(bag.threat.center), np.asarray(other.threat.center))
    assert bag.threat_name == "handgun" and bag.threat is not None
    # the threat lies inside the bag, its plate normal within ~26 degrees of horizontal
    Rt = np.asarray(rotation_matrix(*bag.threat.angles[0]))
    assert abs(Rt[2, 2]) < np.sin(np.deg2rad(27))
    assert np.all(np.abs(np.asarray(bag.threat.center[0])) < 150)


def test_bag_renders_finite_gdxray_like_image(bag):
    image = np.asarray(sim.render(bag, RIG, 0.3, jax.random.key(0), quantize=True))
    assert image.shape == RIG.image_shape and image.dtype == np.uint8
    assert np.median(image[:5]) > 230  # white background above the bag
    stats = sim.bag_statistics(image)
    assert 0.2 < stats["area"] / image.size < 0.95
    assert 0.0 < stats["near_black"] < 0.6
    float_image = sim.render(bag, RIG, 0.3)
    assert bool(jnp.all(jnp.isfinite(float_image)))


def test_bag_line_integrals_match_the_numpy_reference_without_windows(bag):
    L = np.asarray(sim.line_integrals(bag, RIG, 0.3))
    reference = sim.line_integrals_numpy(bag, RIG, 0.3, windows=False)
    assert reference.max() > 5.0
    np.testing.assert_allclose(L, reference, rtol=1e-9, atol=1e-9)


def _compilations(caplog) -> int:
    """The XLA compilations `jax.log_compiles` has reported so far, of any function."""
    return sum(r.getMessage().startswith("Compiling ") for r in caplog.records)


def test_bags_share_one_compiled_renderer_and_padding_changes_nothing(bag, caplog):
    key = jax.random.key(8)
    other = sim.make_bag(key, threat="handgun", n_clutter=6, textures="procedural")
    smaller = sim.make_bag(jax.random.key(9), threat="handgun", n_clutter=2, difficulty=0.0)
    for scene in (other, smaller):
        assert jax.tree.structure(scene) == jax.tree.structure(bag)
        assert [x.shape for x in jax.tree.leaves(scene)] == [x.shape for x in jax.tree.leaves(bag)]
    unpadded = sim.make_bag(key, threat="handgun", n_clutter=6, layout=None)
    assert sum(x.size for x in jax.tree.leaves(unpadded)) < sum(
        x.size for x in jax.tree.leaves(other)
    )
    caplog.set_level(logging.WARNING, logger="jax")
    with jax.log_compiles():
        L_bag = sim.line_integrals(bag, RIG, 0.3)  # compiles unless an earlier test did
        box_bag = sim.threat_box(bag, RIG, 0.3)
        before = _compilations(caplog)
        L = np.asarray(sim.line_integrals(other, RIG, 0.3))
        box = np.asarray(sim.threat_box(other, RIG, 0.3))
        L_smaller = np.asarray(sim.line_integrals(smaller, RIG, 0.3))
        np.asarray(sim.threat_box(smaller, RIG, 0.3))
        # Other bags, of other sizes: nothing compiled at all.
        assert _compilations(caplog) == before
        L_unpadded = np.asarray(sim.line_integrals(unpadded, RIG, 0.3))
        box_unpadded = np.asarray(sim.threat_box(unpadded, RIG, 0.3))
        assert _compilations(caplog) > before  # the counter sees compilations
    assert not np.allclose(L, np.asarray(L_bag))
    assert not np.allclose(L_smaller, L)
    assert not np.allclose(box, np.asarray(box_bag))
    assert L.max() > 5.0
    # placeholders and wider windows add nothing: same sums in another order
    np.testing.assert_allclose(L, L_unpadded, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(box, box_unpadded, atol=1e-9)


def _threat_alone(kind, center, angles, relief=False):
    threat = sim.procedural_threat(kind, center=center, angles=angles, relief=relief)
    return sim.make_scene([], threat=threat, threat_name=kind)


@pytest.mark.parametrize(
    "kind, relief", [("handgun", False), ("razor_blade", False), ("handgun", True)]
)
def test_threat_box_contains_the_threats_pixels_and_is_tight(kind, relief):
    rng = np.random.default_rng(1 if kind == "handgun" else 2)
    rig = sim.Rig(binning=8)
    for _ in range(2):
        angles = rng.uniform(-np.pi, np.pi, 3)
        center = rng.uniform(-60, 60, 3)
        scene = _threat_alone(kind, center, angles, relief)
        for gamma in (0.0, 1.1, 2.3):
            L = np.asarray(sim.line_integrals(scene, rig, gamma, only_threat=True))
            dark = np.argwhere(L > 1e-3)
            assert len(dark) > 5
            x1, y1, x2, y2 = np.asarray(sim.threat_box(scene, rig, gamma))
            rows, cols = dark[:, 0], dark[:, 1]
            assert x1 - 1 <= cols.min() and cols.max() <= x2 + 1
            assert y1 - 1 <= rows.min() and rows.max() <= y2 + 1
            # tight: within a texel-and-a-pixel of the extreme dark pixels
            assert cols.min() - x1 < 3 and x2 - cols.max() < 3
            assert rows.min() - y1 < 3 and y2 - rows.max() < 3


def test_visibility_is_one_face_on_and_falls_as_cos():
    # face-on at gamma = 0 (its normal along the beam), turning edge-on with the stage
    scene = _threat_alone("razor_blade", (0.0, 0.0, 0.0), (-np.pi / 2, 0.0, 0.0))
    rig = sim.Rig(binning=4)
    face_on = float(sim.visibility(scene, rig, 0.0))
    assert face_on == pytest.approx(1.0, abs=0.02)
    for deg in (40.0, 70.0):
        vis = float(sim.visibility(scene, rig, np.deg2rad(deg)))
        assert vis == pytest.approx(np.cos(np.deg2rad(deg)), abs=0.05)
    assert float(sim.visibility(scene, rig, np.deg2rad(90.0))) < 0.1
    gun = _threat_alone("handgun", (20.0, -10.0, 0.0), (-np.pi / 2, 0.0, 0.3))
    vis = [float(sim.visibility(gun, RIG, np.deg2rad(d))) for d in (0.0, 45.0, 90.0)]
    assert vis[0] == pytest.approx(1.0, abs=0.05)
    assert vis[0] > vis[1] > vis[2]
    assert vis[2] < 0.5  # edge-on, a 28 mm thick pistol keeps a bar of its length


def test_sequence_images_boxes_and_projections(bag):
    gammas = jnp.deg2rad(jnp.array([0.0, 2.0, 90.0]))
    images, boxes, P = sim.sequence(bag, RIG, gammas, jax.random.key(3))
    assert images.shape == (3,) + RIG.image_shape and images.dtype == jnp.uint8
    for i, g in enumerate(gammas):
        np.testing.assert_allclose(boxes[i], sim.threat_box(bag, RIG, g), atol=1e-9)
        np.testing.assert_allclose(P[i], RIG.projection(g), atol=1e-9)
    one = sim.render(bag, RIG, gammas[1], jax.random.split(jax.random.key(3), 3)[1], quantize=True)
    np.testing.assert_array_equal(images[1], one)
    # the threat's box holds its darkest pixels in the rendered image
    L = np.asarray(sim.line_integrals(bag, RIG, gammas[0], only_threat=True))
    rows, cols = np.nonzero(L > 0.5)
    x1, y1, x2, y2 = np.asarray(boxes[0])
    assert np.all((cols >= x1 - 1) & (cols <= x2 + 1) & (rows >= y1 - 1) & (rows <= y2 + 1))
    assert np.mean(np.asarray(images[0])[rows, cols]) < 60


def test_bag_without_threat():
    scene = sim.make_bag(jax.random.key(1), threat=None, n_clutter=2, textures="procedural")
    assert scene.threat is None
    with pytest.raises(ValueError, match="no threat"):
        sim.threat_box(scene, RIG, 0.0)


def test_make_bag_rejects_bad_arguments(monkeypatch):
    key = jax.random.key(0)
    with pytest.raises(ValueError, match="threat"):
        sim.make_bag(key, threat="shuriken")
    with pytest.raises(ValueError, match="difficulty"):
        sim.make_bag(key, difficulty=1.5)
    with pytest.raises(ValueError, match="n_clutter"):
        sim.make_bag(key, n_clutter=-1)
    with pytest.raises(ValueError, match="textures"):
        sim.make_bag(key, textures="photoreal")
    with pytest.raises(ValueError, match="textures"):
        sim.make_bag(key, textures="auto")
    monkeypatch.delenv("XRAYJAX_GDXRAY", raising=False)
    with pytest.raises(FileNotFoundError, match="XRAYJAX_GDXRAY"):
        sim.make_bag(key, textures="gdxray")
    with pytest.raises(ValueError, match="gammas"):
        sim.sequence(sim.make_scene([sim.sphere((0, 0, 0), 5.0, "steel")]), RIG, jnp.zeros(0))


def test_gdxray_crop_threat_keeps_the_crops_attenuation_and_size(gdxray_root):
    import cv2

    path = gdxray_root / "Baggages" / "B0049" / "B0049_0001.jpg"
    rig = sim.Rig(binning=4)
    threat = sim.gdxray_threat(path, "handgun", rig)
    gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    atten = sim.attenuation_from_crop(gray)
    area_mm2 = (atten > 0).sum() * sim.GDXRAY_CROP_MM_PER_PIXEL**2
    scene = sim.make_scene([], threat=threat, threat_name="handgun")
    L = np.asarray(sim.line_integrals(scene, rig, 0.0, only_threat=True))
    pixel_mm = float(rig.pixel_mm * rig.binning / rig.magnification)  # at the stage axis
    rendered_mm2 = (L > 0.04).sum() * pixel_mm**2
    assert rendered_mm2 == pytest.approx(area_mm2, rel=0.1)
    # face-on, gain * tone(line integral) is the crop's display attenuation (saturated too)
    knots, tone = np.asarray(sim.TONE_KNOTS), np.asarray(rig.tone)
    slope = (tone[-1] - tone[-2]) / (knots[-1] - knots[-2])  # linear beyond the last knot
    shown = np.interp(L, knots, tone) + slope * np.maximum(L - knots[-1], 0.0)
    inside = L > 0.04
    assert float(rig.gain) * np.percentile(shown[inside], 90) == pytest.approx(
        np.percentile(atten[atten > 0.04], 90), rel=0.1
    )
    assert float(rig.gain) * np.percentile(shown[inside], 50) == pytest.approx(
        np.percentile(atten[atten > 0.04], 50), rel=0.15
    )


def test_make_bag_with_gdxray_textures(gdxray_root, monkeypatch):
    monkeypatch.setenv("XRAYJAX_GDXRAY", str(gdxray_root))
    scene = sim.make_bag(jax.random.key(5), threat="razor_blade", n_clutter=2, textures="gdxray")
    assert scene.threat.texture.shape[1:] == (147, 287)
    poly = sim.material_index("polycarbonate")
    real = [
        t
        for g in scene.groups
        if isinstance(g, sim.Slabs)
        for t, m, d in zip(g.texture, g.material, g.density, strict=True)
        if int(m) == poly and float(d) != 0
    ]
    assert len(real) >= 4
    assert all(float(jnp.max(t)) > 0 for t in real)
    # each patch fades to zero at its border: no straight cut edges
    for t in real:
        t = np.asarray(t)
        assert np.all(t[[0, -1], :] == 0.0) and np.all(t[:, [0, -1]] == 0.0)


def test_invert_tone_gives_the_density_step_that_restores_a_gray_over_its_fabric():
    # How a real clutter patch (a displayed step over its fabric) becomes a density step.
    rig = sim.Rig()
    knots = np.asarray(sim.TONE_KNOTS)
    tone = np.asarray(rig.tone)

    def shown(density):  # displayed density: the tone curve by linear interpolation (NumPy)
        return np.interp(density, knots, tone)

    rng = np.random.default_rng(0)
    fabric = rng.uniform(0.0, 1.5, 200)
    detail = rng.uniform(0.0, 1.2, 200)  # fabric + detail within the knots
    # the fabric's own optical density, by bisection on the increasing curve
    lo, hi = np.zeros_like(fabric), np.full_like(fabric, knots[-1])
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = np.where(shown(mid) < fabric, mid, lo), np.where(shown(mid) < fabric, hi, mid)
    g = float(rig.gain)

    def density_step(detail, fabric):
        return sim.invert_tone((fabric + detail) / g, rig) - sim.invert_tone(fabric / g, rig)

    step = density_step(detail, fabric)
    np.testing.assert_allclose(shown(lo + step), fabric + detail, atol=1e-9)
    # a dense fabric needs a larger density step for the same displayed step (concave curve)
    assert density_step(1.0, 1.5) > density_step(1.0, 0.0)
    assert np.all(density_step(np.zeros(3), np.ones(3)) == 0.0)


def _dark_ratio(gray):
    """Median gray of the segmented object over its crop's background level."""
    from xrayjax.detection import background_level, segment_object

    return float(np.median(gray[segment_object(gray)])) / background_level(gray)


def test_procedural_razor_blade_is_as_dark_as_the_gdxray_blades(gdxray_root):
    from xrayjax.data import GDXray

    data = GDXray(gdxray_root)
    real = [_dark_ratio(data.load_image("B0051", k)) for k in data.image_numbers("B0051")[::4]]
    scene = _threat_alone("razor_blade", (0.0, 0.0, 0.0), (-np.pi / 2, 0.0, 0.0))
    rig = sim.Rig(binning=4)
    image = np.asarray(sim.render(scene, rig, 0.0, jax.random.key(0), quantize=True))
    x1, y1, x2, y2 = np.round(np.asarray(sim.threat_box(scene, rig, 0.0))).astype(int)
    pad = 10
    twin = _dark_ratio(image[y1 - pad : y2 + pad, x1 - pad : x2 + pad])
    # Same measurement on both: the face-on twin blade within the real blades' spread.
    assert min(real) <= twin <= max(real)
    assert abs(twin - float(np.median(real))) < 0.06
