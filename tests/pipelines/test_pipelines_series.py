"""A series folder with projections read for the protocol: views in stage-angle order, the
angles of the twin (radians) and of `xrayjax calibrate` (degrees), ground truth per view,
and the errors."""

import cv2
import numpy as np
import pytest

from xrayjax import pipelines
from xrayjax.data import write_ground_truth


def _series(tmp_path, angles_deg, name="B9101", key="gammas", truth=True, images=None):
    folder = tmp_path / "Baggages" / name
    folder.mkdir(parents=True)
    n = len(angles_deg)
    for k in images or range(1, n + 1):
        cv2.imwrite(str(folder / f"{name}_{k:04d}.png"), np.full((8, 10), 10 * k, np.uint8))
    P = np.stack([np.hstack([np.eye(3), [[k], [0.0], [1.0]]]) for k in range(n)])
    values = np.asarray(angles_deg, float)
    np.savez(
        folder / "projections.npz", P=P, **{key: np.deg2rad(values) if key == "gammas" else values}
    )
    if truth:
        write_ground_truth(
            folder / "ground_truth.txt",
            {k: np.array([[k, 1.0, k + 3.0, 5.0]]) for k in range(1, n + 1)},
        )
    return folder


def test_views_in_stage_angle_order(tmp_path):
    # A turn that starts at 300 degrees: the angles wrap past 360.
    folder = _series(tmp_path, [300.0, 330.0, 360.0, 390.0])
    s = pipelines.read_series(folder)
    assert s.name == "B9101" and len(s) == 4
    np.testing.assert_allclose(s.positions_deg, [0.0, 30.0, 300.0, 330.0], atol=1e-9)
    assert s.image_numbers.tolist() == [3, 4, 1, 2]
    # P, truth and images follow the same order: image k has P[k - 1] and its own box.
    np.testing.assert_array_equal(s.P[:, 0, 3], [2.0, 3.0, 0.0, 1.0])
    np.testing.assert_array_equal(s.truth[:, 0], [3.0, 4.0, 1.0, 2.0])
    assert s.image(0)[0, 0] == 30


def test_degrees_from_calibrate_and_no_ground_truth(tmp_path):
    folder = _series(tmp_path, [0.0, 10.0, 20.0], key="gammas_deg", truth=False)
    s = pipelines.read_series(folder)
    np.testing.assert_allclose(s.positions_deg, [0.0, 10.0, 20.0])
    assert s.truth is None
    np.testing.assert_allclose(
        pipelines.read_series(_series(tmp_path, [0, 5, 9], "B9102"), "rad").positions_deg,
        [0.0, 5.0, 9.0],
    )


def test_errors_name_the_problem(tmp_path):
    with pytest.raises(FileNotFoundError, match="folder: .* is not a folder"):
        pipelines.read_series(tmp_path / "none")
    folder = _series(tmp_path, [0.0, 360.0], "B9103")
    with pytest.raises(ValueError, match="images 1 and 2 have the same stage angle"):
        pipelines.read_series(folder)
    folder = _series(tmp_path, [0.0, 10.0], "B9104", images=[1, 2, 3])
    with pytest.raises(ValueError, match=r"images \[3\] have no projection matrix"):
        pipelines.read_series(folder)
    folder = _series(tmp_path, [0.0, 10.0], "B9105")
    write_ground_truth(folder / "ground_truth.txt", {1: np.array([[1.0, 1.0, 4.0, 5.0]])})
    with pytest.raises(ValueError, match=r"one box .* every view; images 2 \(0 boxes\)"):
        pipelines.read_series(folder)
    folder = _series(tmp_path, [0.0, 10.0], "B9106", key="angles")
    with pytest.raises(ValueError, match="has no stage angles"):
        pipelines.read_series(folder)
    (folder / "projections.npz").unlink()
    with pytest.raises(FileNotFoundError, match="has no projections.npz"):
        pipelines.read_series(folder)
    with pytest.raises(ValueError, match="angle_unit: expected"):
        pipelines.read_series(folder, "grad")
