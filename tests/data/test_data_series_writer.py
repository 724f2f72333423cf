"""`series_size_bytes`: the disk room a series may take, against real files and its bad input."""

import cv2
import numpy as np
import pytest

from xrayjax.data import series_size_bytes


def test_it_bounds_incompressible_pngs_and_grows_linearly(tmp_path):
    rows, cols = 300, 700  # 210,300 raw bytes: four zlib blocks
    noise = np.random.default_rng(0).integers(0, 256, (rows, cols), dtype=np.uint8)
    path = tmp_path / "noise.png"
    assert cv2.imwrite(str(path), noise)
    per_view = series_size_bytes(rows, cols, 1) - series_size_bytes(rows, cols, 0)
    assert path.stat().st_size <= per_view <= 1.01 * path.stat().st_size + 1024
    assert series_size_bytes(rows, cols, 0) == 1 << 20
    assert series_size_bytes(rows, cols, 7) == 7 * per_view + (1 << 20)


@pytest.mark.parametrize(
    ("args", "name"),
    [((-1, 10, 1), "rows"), ((10, -2, 1), "cols"), ((10, 10, True), "n_views")],
)
def test_bad_input_names_the_argument(args, name):
    with pytest.raises(ValueError, match=f"{name}: expected an integer >= 0"):
        series_size_bytes(*args)
