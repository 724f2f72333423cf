"""`xrayjax calibrate` on rendered marker images of the twin's rig."""

import json

import cv2
import numpy as np
import pytest
from test_calibration_scenes import project_numpy, render_blobs

from xrayjax.calibration import load_target
from xrayjax.cli import main
from xrayjax.sim import Rig


def test_calibrate_command_writes_projections_and_report(tmp_path):
    rig = Rig(offset_mm=(0.8, -0.4))
    rows, cols = rig.image_shape
    rng = np.random.default_rng(0)
    # a helix of balls about the stage axis: distinct heights keep their images apart
    k = np.arange(16)
    X = np.stack([35 * np.cos(0.87 * k), 35 * np.sin(0.87 * k), 6.0 * (k - 7.5)], axis=1)
    (tmp_path / "target.json").write_text(
        json.dumps(
            {"units": "mm", "polarity": "dark", "markers": [{"position": p} for p in X.tolist()]}
        )
    )
    gammas = [0.0, 30.0, 60.0, 90.0, 120.0]
    paths = []
    for k, g in enumerate(gammas):
        P = np.asarray(rig.projection(np.deg2rad(g)))
        image = render_blobs(
            (rows, cols), project_numpy(P, X), sigma=1.8, contrast=0.4, noise=0.004, seed=k
        )
        path = tmp_path / f"view_{k}.png"
        cv2.imwrite(str(path), np.clip(np.round(image * 255), 0, 255).astype(np.uint8))
        paths.append(str(path))
    out = tmp_path / "out"
    code = main(
        [
            "calibrate",
            *paths,
            "--target",
            str(tmp_path / "target.json"),
            "--gammas",
            "0:30",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    saved = np.load(out / "projections.npz")
    report = json.loads((out / "projections.json").read_text())
    assert saved["P"].shape == (5, 3, 4) and saved["P_views"].shape == (5, 3, 4)
    np.testing.assert_allclose(np.asarray(report["P"]), saved["P"])
    assert report["success"] and report["markers_matched"] == [16] * 5
    held = rng.uniform(-45.0, 45.0, (100, 3))
    for k, g in enumerate(gammas):
        truth = project_numpy(np.asarray(rig.projection(np.deg2rad(g))), held)
        for P in (saved["P"][k], saved["P_views"][k]):
            assert np.sqrt(np.mean(np.sum((project_numpy(P, held) - truth) ** 2, axis=1))) < 0.1
    assert (out / "report.md").read_text().count("\n| ") == 6
    assert cv2.imread(str(out / "residuals.png")) is not None


def test_load_target_formats_and_errors(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps({"balls": [[0, 0, 0], [1, 2, 3]], "radius_mm": 1}))
    X, definition = load_target(tmp_path / "a.json")
    np.testing.assert_array_equal(X, [[0, 0, 0], [1, 2, 3]])
    assert definition["radius_mm"] == 1
    (tmp_path / "b.json").write_text(json.dumps([[0, 0, 1]]))
    assert load_target(tmp_path / "b.json")[0].shape == (1, 3)
    with pytest.raises(FileNotFoundError, match="target: no calibration-object file"):
        load_target(tmp_path / "missing.json")
    (tmp_path / "c.json").write_text(json.dumps({"markers": [[0, 1]]}))
    with pytest.raises(ValueError, match=r"\[x, y, z\]"):
        load_target(tmp_path / "c.json")
    (tmp_path / "d.json").write_text(json.dumps({"things": []}))
    with pytest.raises(ValueError, match="none of the keys"):
        load_target(tmp_path / "d.json")
