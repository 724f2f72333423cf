"""ground_truth.txt: every layout, errors, write/read round trip, the real files."""

import math

import hypothesis.extra.numpy as hnp
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from xrayjax.data import GDXray, read_ground_truth, write_ground_truth


def _write(path, text):
    path.write_text(text)
    return path


# 5 columns ----------------------------------------------------------------------------


def test_five_columns_matlab_format(tmp_path):
    path = _write(
        tmp_path / "gt.txt",
        "   1.0000000e+00   2.1200000e+02   3.5500000e+02   1.6400000e+02   3.6600000e+02\n"
        "   1.0000000e+00   1.0000000e+00   5.0000000e+00   2.0000000e+00   9.0000000e+00\n"
        "   3.0000000e+00   4.5000000e+01   6.0000000e+01   7.0000000e+01   8.0000000e+01\n",
    )
    boxes = read_ground_truth(path)
    assert list(boxes) == [1, 3]
    np.testing.assert_array_equal(boxes[1], [[211, 163, 354, 365], [0, 1, 4, 8]])
    np.testing.assert_array_equal(boxes[3], [[44, 69, 59, 79]])
    assert boxes[1].dtype == np.float64 and boxes[1].shape == (2, 4)


def test_five_columns_swapped_ranges_are_ordered(tmp_path):
    # k x1 x2 y1 y2 with y1 > y2 (as in some GDXray series) and with x1 > x2.
    path = _write(tmp_path / "gt.txt", "2 10 20 50 30\n2 40 35 5 6\n")
    np.testing.assert_array_equal(read_ground_truth(path)[2], [[9, 29, 19, 49], [34, 4, 39, 5]])


def test_blank_lines_comments_separators_and_notation(tmp_path):
    path = _write(
        tmp_path / "gt.txt",
        "\n% written by MATLAB\n# comment\n  \n"
        "5\t1.5E+01\t2.5e1\t3e+00\t4.0\n"
        "\n"
        "4, 1, 2, 3, 4\n"
        "5 1e0 2e0 3e0 4e0   \r\n",
    )
    boxes = read_ground_truth(path)
    assert list(boxes) == [4, 5]  # sorted keys
    np.testing.assert_array_equal(boxes[4], [[0, 2, 1, 3]])
    np.testing.assert_array_equal(boxes[5], [[14, 2, 24, 3], [0, 2, 1, 3]])


def test_empty_file_gives_no_boxes(tmp_path):
    assert read_ground_truth(_write(tmp_path / "gt.txt", "\n\n")) == {}


# 9 columns ----------------------------------------------------------------------------


def _rotated_rectangle(rng):
    centre = rng.uniform(-200.0, 2800.0, size=2)
    half = rng.uniform(5.0, 900.0, size=2)
    angle = rng.uniform(-math.pi, math.pi)
    c, s = math.cos(angle), math.sin(angle)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
    return centre + local @ np.array([[c, s], [-s, c]])


def _brute_force_hull(corners):
    # Sample the four edges densely (end points included) and take extremes of all samples.
    t = np.linspace(0.0, 1.0, 257)[:, None]
    samples = [a + t * (b - a) for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True)]
    pts = np.concatenate(samples)
    return np.array([pts[:, 0].min(), pts[:, 1].min(), pts[:, 0].max(), pts[:, 1].max()])


def test_nine_columns_axis_aligned_hull(tmp_path):
    rng = np.random.default_rng(0)
    rectangles = {k: [_rotated_rectangle(rng) for _ in range(1 + k % 3)] for k in range(1, 21)}
    lines = []
    for k, rects in rectangles.items():
        for corners in rects:
            values = " ".join(f"{v:15.7e}" for v in corners.ravel())  # x1 y1 x2 y2 x3 y3 x4 y4
            lines.append(f"{float(k):15.7e} {values}")
    boxes = read_ground_truth(_write(tmp_path / "gt.txt", "\n".join(lines) + "\n"))
    assert list(boxes) == list(range(1, 21))
    assert any(np.any(b < 0) for b in boxes.values())  # corners outside the image are kept
    for k, rects in rectangles.items():
        # The file holds 8 significant digits; compare against the rounded corners.
        expected = [
            _brute_force_hull(np.array([float(f"{v:15.7e}") for v in c.ravel()]).reshape(4, 2))
            for c in rects
        ]
        np.testing.assert_allclose(boxes[k], np.array(expected) - 1.0, rtol=0, atol=1e-9)


def test_clip_to_image_size(tmp_path):
    rotated = _write(tmp_path / "rotated.txt", "1 -20 5 -3 40 300 50 100 -10\n")
    np.testing.assert_array_equal(read_ground_truth(rotated)[1], [[-21, -11, 299, 49]])
    clipped = read_ground_truth(rotated, clip_to=(452, 612))
    np.testing.assert_array_equal(clipped[1], [[0, 0, 299, 49]])
    path = _write(tmp_path / "gt.txt", "2 0 700 3 600\n")
    np.testing.assert_array_equal(read_ground_truth(path)[2], [[-1, 2, 699, 599]])
    np.testing.assert_array_equal(
        read_ground_truth(path, clip_to=(452, 612))[2], [[0, 2, 611, 451]]
    )
    with pytest.raises(ValueError, match="clip_to"):
        read_ground_truth(path, clip_to=(0, 612))


# Errors -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("1 2 3 4 5\n\n1 2 3 4 5 6\n", r"gt\.txt, line 3: expected 5 columns .* got 6"),
        ("1 2 3 4\n", r"line 1: expected 5 columns"),
        ("1 2 3 4 5\n1 2 x 4 5\n", r"line 2: expected numbers"),
        ("1 2 3 4 5\n1 2 3 4 5 6 7 8 9\n", r"line 2: has 9 columns but earlier rows have 5"),
        ("1 2 nan 4 5\n", r"line 1: non-finite"),
        ("1 2 inf 4 5\n", r"line 1: non-finite"),
        ("1.5 2 3 4 5\n", r"line 1: image number k must be a positive integer"),
        ("0 2 3 4 5\n", r"line 1: image number k must be a positive integer"),
        ("-2 2 3 4 5\n", r"line 1: image number k must be a positive integer"),
    ],
)
def test_malformed_rows_name_file_and_line(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        read_ground_truth(_write(tmp_path / "gt.txt", text))


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"ground-truth file not found: .*nothere\.txt"):
        read_ground_truth(tmp_path / "nothere.txt")


@pytest.mark.parametrize(
    ("boxes", "match"),
    [
        ({1: np.zeros((2, 3))}, r"boxes_per_image\[1\]: expected an array of shape \(n, 4\)"),
        ({1: np.zeros(4)}, r"shape \(n, 4\)"),
        ({2: np.array([[5.0, 0.0, 4.0, 1.0]])}, r"x1 <= x2 and y1 <= y2"),
        ({2: np.array([[0.0, 5.0, 4.0, 1.0]])}, r"x1 <= x2 and y1 <= y2"),
        ({3: np.array([[0.0, np.nan, 4.0, 1.0]])}, r"boxes_per_image\[3\]: boxes must be finite"),
        ({0: np.zeros((1, 4))}, r"keys must be positive image numbers"),
        ({True: np.zeros((1, 4))}, r"keys must be positive image numbers"),
    ],
)
def test_write_rejects_bad_boxes(tmp_path, boxes, match):
    with pytest.raises(ValueError, match=match):
        write_ground_truth(tmp_path / "gt.txt", boxes)


# Writing ------------------------------------------------------------------------------


def test_write_uses_gdxray_layout(tmp_path):
    path = tmp_path / "gt.txt"
    write_ground_truth(path, {7: np.array([[10, 20, 30, 40], [0, 1, 2, 3]]), 2: np.zeros((0, 4))})
    table = np.loadtxt(path, ndmin=2)
    # k x1 x2 y1 y2, 1-based; image 2 has no box and writes no row.
    np.testing.assert_array_equal(table, [[7, 11, 31, 21, 41], [7, 1, 3, 2, 4]])
    write_ground_truth(path, {np.int64(3): [[0.5, 1.5, 2.5, 3.5]]})  # nested lists, numpy keys
    np.testing.assert_array_equal(np.loadtxt(path, ndmin=2), [[3, 1.5, 3.5, 2.5, 4.5]])


_dyadic = st.integers(-(2**20), 2**33).map(lambda i: i / 1024.0)
_box = st.tuples(_dyadic, _dyadic, _dyadic, _dyadic).map(
    lambda v: (min(v[0], v[2]), min(v[1], v[3]), max(v[0], v[2]), max(v[1], v[3]))
)
_boxes_per_image = st.dictionaries(
    st.integers(1, 10_000),
    st.lists(_box, min_size=1, max_size=5).map(lambda b: np.array(b, dtype=np.float64)),
    max_size=6,
)


@settings(max_examples=60, deadline=None)
@given(boxes=_boxes_per_image)
def test_write_read_round_trip_is_exact(tmp_path_factory, boxes):
    path = tmp_path_factory.mktemp("gt") / "ground_truth.txt"
    write_ground_truth(path, boxes)
    back = read_ground_truth(path)
    assert list(back) == sorted(boxes)
    for k, b in boxes.items():
        np.testing.assert_array_equal(back[k], b)


@settings(max_examples=40, deadline=None)
@given(
    boxes=hnp.arrays(
        np.float64,
        st.tuples(st.integers(1, 4), st.just(4)),
        elements=st.floats(-1e6, 1e6, allow_nan=False, allow_subnormal=False),
    )
)
def test_write_read_round_trip_any_float_within_one_ulp(tmp_path_factory, boxes):
    boxes = np.concatenate(
        [np.minimum(boxes[:, :2], boxes[:, 2:]), np.maximum(boxes[:, :2], boxes[:, 2:])], axis=1
    )
    path = tmp_path_factory.mktemp("gt") / "ground_truth.txt"
    write_ground_truth(path, {3: boxes})
    back = read_ground_truth(path)[3]
    np.testing.assert_allclose(back, boxes, rtol=0, atol=float(np.spacing(1e6 + 1.0)))


# Real data ----------------------------------------------------------------------------


def test_real_b0009_image_1_row(gdxray_root):
    table = np.loadtxt(gdxray_root / "Baggages/B0009/ground_truth.txt", ndmin=2)
    row = table[table[:, 0] == 1][0]
    k, x1, x2, y1, y2 = row
    boxes = GDXray(gdxray_root).ground_truth("B0009")
    np.testing.assert_array_equal(boxes[1], [[x1 - 1, y1 - 1, x2 - 1, y2 - 1]])
    assert sum(len(b) for b in boxes.values()) == len(table)


def test_real_b0046_rotated_rectangles(gdxray_root):
    table = np.loadtxt(gdxray_root / "Baggages/B0046/ground_truth.txt", ndmin=2)
    assert table.shape[1] == 9
    boxes = GDXray(gdxray_root).ground_truth("B0046")
    for k in (1, 2, int(table[-1, 0])):
        rows = table[table[:, 0] == k]
        expected = [_brute_force_hull(r[1:].reshape(4, 2)) - 1.0 for r in rows]
        np.testing.assert_allclose(boxes[k], expected, rtol=0, atol=1e-9)
    assert all(np.all(b[:, :2] <= b[:, 2:]) for b in boxes.values())


def test_real_c0001_ground_truth(gdxray_root):
    table = np.loadtxt(gdxray_root / "Castings/C0001/ground_truth.txt", ndmin=2)
    boxes = GDXray(gdxray_root).ground_truth("C0001")
    assert sum(len(b) for b in boxes.values()) == len(table) == 226
    assert set(boxes) == set(int(k) for k in table[:, 0])
    first = table[table[:, 0] == 1]
    np.testing.assert_array_equal(boxes[1], first[:, [1, 3, 2, 4]] - 1)
