"""Calibration on the digital twin's ball-target images (calib_data/ball_target/, with the
exact P_i and ball pixels in views.json): detection accuracy, `xrayjax calibrate` end to end,
robust losses with outliers."""

import json
import math
import pathlib

import cv2
import numpy as np
import pytest
from test_calibration_scenes import project_numpy

from xrayjax.calibration import detect_markers, dlt, load_target, match_markers, refine_projection
from xrayjax.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[2] / "calib_data"
VIEWS = ROOT / "ball_target" / "views.json"
pytestmark = pytest.mark.skipif(not VIEWS.is_file(), reason="twin ball-target images not present")


def twin():
    views = json.loads(VIEWS.read_text())
    X, definition = load_target(ROOT / "ball_target.json")
    images = [
        cv2.imread(str(ROOT / "ball_target" / name), cv2.IMREAD_GRAYSCALE)
        for name in views["images"]
    ]
    return views, X, definition, images


def held_out_points(n=300, seed=0):
    # inside the target's volume (radius 80 mm, height 240 mm)
    rng = np.random.default_rng(seed)
    r, phi = 80 * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(0, 2 * np.pi, n)
    return np.c_[r * np.cos(phi), r * np.sin(phi), rng.uniform(-110, 110, n)]


def rms(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def test_detection_on_twin_images():
    views, X, _, images = twin()
    errors = []
    for k, image in enumerate(images):
        truth = np.asarray(views["ball_pixels"][k])
        centres, _ = detect_markers(image, "dark", max_area=95.0)
        d = np.linalg.norm(centres[:, None] - truth[None], axis=-1)
        found = d.min(axis=0) < 1.5
        # touching pairs of balls (a few per view at the tube's limbs) are rejected as one
        assert found.sum() >= 36, k
        assert (d.min(axis=1) >= 1.5).sum() <= 1, k  # at most one merged or spurious blob
        errors.append(d.min(axis=0)[found])
    assert np.sqrt(np.mean(np.concatenate(errors) ** 2)) < 0.25


def test_calibrate_command_on_twin_images(tmp_path):
    views, X, _, _ = twin()
    paths = [str(ROOT / "ball_target" / name) for name in views["images"]]
    step = views["gammas_deg"][1] - views["gammas_deg"][0]
    out = tmp_path / "out"
    code = main(
        [
            "calibrate",
            *paths,
            "--target",
            str(ROOT / "ball_target.json"),
            "--gammas",
            f"0:{step}",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    saved = np.load(out / "projections.npz")
    report = json.loads((out / "projections.json").read_text())
    assert report["success"] and min(report["markers_matched"]) >= 35
    np.testing.assert_allclose(np.asarray(report["P"]), saved["P"])
    truth_P = np.asarray(views["P"])
    held = held_out_points()
    for k in range(len(paths)):
        truth = project_numpy(truth_P[k], held)
        assert rms(project_numpy(saved["P_views"][k], held), truth) < 0.1  # per view
        assert rms(project_numpy(saved["P"][k], held), truth) < 0.05  # joint rig
    # the rig's intrinsics against OpenCV's decomposition of the exact P, within 4 sigma
    K = cv2.decomposeProjectionMatrix(truth_P[0])[0]
    K = K / K[2, 2]
    for name, value in (("f", K[0, 0]), ("u0", K[0, 2]), ("v0", K[1, 2])):
        assert abs(report["rig"][name] - value) < 4 * report["rig_std"][name] + 1e-9, name
    assert max(abs(a) for a in report["angle_offsets_deg"]) < 0.05
    axis_angles = report["rig"]["axis_angles"]
    assert math.degrees(max(abs(a) for a in axis_angles)) < 0.05  # the stage axis is the z axis
    table = (out / "report.md").read_text()
    assert table.count("\n| ") == len(paths) + 1
    assert cv2.imread(str(out / "residuals.png")) is not None


def test_robust_losses_on_twin_detections_with_outliers():
    views, X, _, images = twin()
    P_true = np.asarray(views["P"][0])
    centres, _ = detect_markers(images[0], "dark", max_area=95.0)
    det, idx = match_markers(centres, X, P_true, max_distance=5.0)
    x, Xm = centres[det], X[idx]
    rng = np.random.default_rng(3)
    n_out = max(1, len(x) // 10)  # 10% of the detections replaced by outliers
    bad = rng.choice(len(x), n_out, replace=False)
    corrupted = x.copy()
    corrupted[bad] += rng.uniform(6.0, 25.0, (n_out, 2)) * rng.choice([-1.0, 1.0], (n_out, 2))
    inlier = np.ones(len(x), bool)
    inlier[bad] = False
    P0 = dlt(Xm, corrupted)
    inlier_rms = {}
    for loss in ("l2", "huber", "cauchy"):
        fit = refine_projection(P0, Xm, corrupted, loss, loss_scale=0.5)
        inlier_rms[loss] = rms(project_numpy(np.asarray(fit.P), Xm[inlier]), x[inlier])
    assert inlier_rms["huber"] < 0.5 and inlier_rms["cauchy"] < 0.5
    assert inlier_rms["l2"] > 2.0 * max(inlier_rms["huber"], inlier_rms["cauchy"])
