"""Calibration-object files (the `xrayjax calibrate` command itself is tested on the twin's
ball-target images in test_calibration_twin.py)."""

import json

import numpy as np
import pytest

from xrayjax.calibration import load_target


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
