"""The ball calibration target: definition, committed images, exact projections."""

import json
import pathlib

import cv2
import jax.numpy as jnp
import numpy as np
import pytest

from xrayjax import sim

CALIB = pathlib.Path(__file__).resolve().parents[2] / "calib_data"


def test_definition_has_enough_non_coplanar_balls_and_matches_the_committed_file():
    definition = sim.ball_target_definition()
    X = np.asarray(definition["positions_mm"])
    assert X.shape[0] >= 30
    spread = np.linalg.svd(X - X.mean(0), compute_uv=False)
    assert spread.min() > 10 * np.sqrt(X.shape[0])  # far from any plane
    d = np.linalg.norm(X[:, None] - X[None], axis=-1) + np.eye(len(X)) * 1e9
    assert d.min() > 4 * definition["ball_radius_mm"]
    committed = sim.load_ball_target(CALIB / "ball_target.json")
    assert committed == json.loads(json.dumps(definition))


def _dark_centroid(image, uv, radius=5):
    """Attenuation-weighted centroid of the dark blob near `uv`, a plane fitted to the
    window's border (the frame's attenuation) removed."""
    u0, v0 = np.round(uv).astype(int)
    win = image[v0 - radius : v0 + radius + 1, u0 - radius : u0 + radius + 1].astype(float)
    atten = -np.log(np.clip(win, 1, None) / 255.0)
    vv, uu = np.mgrid[v0 - radius : v0 + radius + 1, u0 - radius : u0 + radius + 1]
    border = np.ones(win.shape, bool)
    border[2:-2, 2:-2] = False
    design = np.c_[uu[border], vv[border], np.ones(border.sum())]
    coef, *_ = np.linalg.lstsq(design, atten[border], rcond=None)
    weight = atten - (coef[0] * uu + coef[1] * vv + coef[2])
    weight[weight < 0.2 * weight.max()] = 0
    return np.array([(uu * weight).sum(), (vv * weight).sum()]) / weight.sum()


def _isolated(pixels, distance):
    d = np.linalg.norm(pixels[:, None] - pixels[None], axis=-1) + np.eye(len(pixels)) * 1e9
    return d.min(axis=1) > distance


def test_committed_images_agree_with_their_projection_matrices():
    views = json.loads((CALIB / "ball_target" / "views.json").read_text())
    rig = sim.Rig(binning=views["rig"]["binning"])
    X = np.asarray(sim.ball_target_definition()["positions_mm"])
    assert len(views["images"]) >= 8
    for i in (0, 4, 9):
        P = np.asarray(views["P"][i])
        np.testing.assert_allclose(P, np.asarray(rig.projection(views["gammas_rad"][i])), rtol=1e-9)
        h = np.c_[X, np.ones(len(X))] @ P.T
        pixels = h[:, :2] / h[:, 2:]
        np.testing.assert_allclose(pixels, views["ball_pixels"][i], atol=1e-3)
        image = cv2.imread(str(CALIB / "ball_target" / views["images"][i]), cv2.IMREAD_GRAYSCALE)
        assert image.shape == tuple(views["image_shape"])
        ok = _isolated(pixels, 12.0)
        assert ok.sum() >= 20
        errors = [np.linalg.norm(_dark_centroid(image, uv) - uv) for uv in pixels[ok]]
        assert np.max(errors) < 0.5


def test_ball_target_images_put_balls_at_their_projections():
    rig = sim.Rig(binning=8)
    gammas = jnp.asarray(np.deg2rad([15.0, 200.0]))
    images, P, pixels = sim.ball_target_images(rig, gammas)
    assert images.shape == (2,) + rig.image_shape
    for i in range(2):
        px = np.asarray(pixels[i])
        ok = _isolated(px, 8.0)
        errors = [
            np.linalg.norm(_dark_centroid(np.asarray(images[i]), uv, radius=3) - uv)
            for uv in px[ok]
        ]
        assert ok.sum() >= 15 and np.max(errors) < 0.5
    with pytest.raises(FileNotFoundError, match="path"):
        sim.load_ball_target(CALIB / "missing.json")
