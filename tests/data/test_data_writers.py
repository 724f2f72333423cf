"""The one image decoder (complete decodes only), atomic writes, and series folders written
view by view and marked incomplete until their last file."""

import json

import cv2
import numpy as np
import pytest

from xrayjax.data import (
    SERIES_INCOMPLETE,
    SERIES_RECORD,
    GDXray,
    IncompleteSeriesError,
    SeriesWriter,
    atomic_write,
    check_series_target,
    decode_image,
    read_ground_truth,
    read_image,
    write_image,
    write_text,
    written_by_xrayjax,
)

_RNG = np.random.default_rng(3)
SMOOTH = cv2.GaussianBlur(_RNG.integers(0, 256, (90, 120)).astype(np.uint8), (7, 7), 2)


def _partials(folder):
    return [p for p in folder.iterdir() if p.name.endswith(".partial")]


@pytest.mark.parametrize("suffix", [".png", ".jpg", ".bmp", ".tif"])
@pytest.mark.parametrize("keep", [0.2, 0.6, 0.97])
def test_a_cut_short_image_is_an_error_in_every_format(tmp_path, suffix, keep):
    whole = cv2.imencode(suffix, SMOOTH)[1].tobytes()
    path = tmp_path / f"cut{suffix}"
    path.write_bytes(whole[: int(len(whole) * keep)])
    with pytest.raises(ValueError, match=r"cut\.\w+: not a (complete|readable)"):
        read_image(path)


def test_a_truncated_jpeg_that_libjpeg_fills_with_gray_is_refused(tmp_path):
    whole = cv2.imencode(".jpg", SMOOTH)[1].tobytes()
    path = tmp_path / "cut.jpg"
    path.write_bytes(whole[: len(whole) // 2])
    # OpenCV's own file reader returns an image (its lower rows a flat gray, as libjpeg
    # only warns); the decoder of xrayjax refuses the file.
    filled = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if filled is not None:
        assert filled.shape == SMOOTH.shape
        assert np.ptp(filled[-10:]) == 0  # the missing rows: one flat gray
    with pytest.raises(ValueError, match="not a complete JPEG image .*truncated"):
        read_image(path)
    # The whole file decodes as OpenCV decodes it.
    path.write_bytes(whole)
    np.testing.assert_array_equal(read_image(path), cv2.imread(str(path), cv2.IMREAD_GRAYSCALE))


@pytest.mark.parametrize(
    ("data", "message"),
    [(b"", "the file is empty"), (b"hello, not an image", "not a readable image")],
)
def test_empty_and_wrong_type_files(data, message):
    with pytest.raises(ValueError, match=message):
        decode_image(data, "x.png")


def test_16_bit_kept_on_request(tmp_path):
    deep = (SMOOTH.astype(np.uint16) * 257 + 3).astype(np.uint16)
    write_image(tmp_path / "deep.png", deep)
    np.testing.assert_array_equal(read_image(tmp_path / "deep.png", keep_16bit=True), deep)
    expected = ((deep.astype(np.uint32) + 128) // 257).astype(np.uint8)
    np.testing.assert_array_equal(read_image(tmp_path / "deep.png"), expected)


@pytest.mark.parametrize("suffix", [".png", ".bmp", ".tif", ".tiff"])
def test_write_image_round_trip(tmp_path, suffix):
    path = tmp_path / f"a{suffix}"
    write_image(path, SMOOTH)
    np.testing.assert_array_equal(read_image(path), SMOOTH)
    np.testing.assert_array_equal(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), SMOOTH)
    assert not _partials(tmp_path)


def test_write_image_errors(tmp_path):
    with pytest.raises(ValueError, match="ending in .png"):
        write_image(tmp_path / "a.txt", SMOOTH)
    with pytest.raises(ValueError, match="uint8 or uint16"):
        write_image(tmp_path / "a.png", SMOOTH.astype(np.float32))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        write_image(tmp_path / "no" / "a.png", SMOOTH)
    assert list(tmp_path.iterdir()) == []


def test_atomic_write_keeps_the_old_file_on_any_failure(tmp_path):
    path = tmp_path / "f.txt"
    write_text(path, "old\n")
    path.chmod(0o640)
    for error in (KeyboardInterrupt, OSError):
        with pytest.raises(error):
            with atomic_write(path, "w") as fh:
                fh.write("new, half")
                raise error
        assert path.read_text() == "old\n" and not _partials(tmp_path)
    with atomic_write(path, "w") as fh:
        fh.write("new\n")
        assert path.read_text() == "old\n"  # replaced only on a normal exit
    assert path.read_text() == "new\n" and (path.stat().st_mode & 0o777) == 0o640
    with pytest.raises(ValueError, match="mode"):
        with atomic_write(path, "a"):
            pass
    with pytest.raises(IsADirectoryError):
        with atomic_write(tmp_path, "w"):
            pass


def _write_series(folder, name, n, finish=True, **kwargs):
    writer = SeriesWriter(folder, name, **kwargs)
    images = [np.full((20, 30), 10 * k, np.uint8) for k in range(1, n + 1)]
    for k, image in enumerate(images, start=1):
        writer.add_image(k, image)
    if finish:
        writer.finish(
            ground_truth={k: np.array([[1.0, 2, 3 + k, 4]]) for k in range(1, n + 1)},
            arrays={"P": np.ones((n, 3, 4)), "gammas": np.arange(n, dtype=float)},
            record={"seed": 7},
        )
    return images


def test_series_writer_round_trip_through_the_reader(tmp_path):
    folder = tmp_path / "Baggages" / "B9100"
    images = _write_series(folder, "B9100", 3)
    assert not (folder / SERIES_INCOMPLETE).exists() and written_by_xrayjax(folder)
    data = GDXray(tmp_path)
    assert data.image_numbers("B9100") == [1, 2, 3]
    for k, image in enumerate(images, start=1):
        np.testing.assert_array_equal(data.load_image("B9100", k), image)
    np.testing.assert_array_equal(data.projections("B9100"), np.ones((3, 3, 4)))
    np.testing.assert_array_equal(data.stage_angles("B9100"), [0.0, 1.0, 2.0])
    truth = read_ground_truth(folder / "ground_truth.txt")
    np.testing.assert_array_equal(truth[3], [[1.0, 2, 6, 4]])
    record = json.loads((folder / SERIES_RECORD).read_text())
    assert record == {"series": "B9100", "images": [1, 2, 3], "seed": 7}


def test_an_unfinished_series_is_refused_by_the_reader(tmp_path):
    folder = tmp_path / "Baggages" / "B9101"
    _write_series(folder, "B9101", 2, finish=False)
    assert (folder / SERIES_INCOMPLETE).is_file()
    data = GDXray(tmp_path)
    assert data.series("Baggages") == ["B9101"]  # listed, but no part of it is read
    for read in (
        lambda: data.image_numbers("B9101"),
        lambda: data.load_image("B9101", 1),
        lambda: data.ground_truth("B9101"),
    ):
        with pytest.raises(IncompleteSeriesError, match="B9101 is incomplete .*--overwrite"):
            read()


def test_overwrite_replaces_only_a_series_xrayjax_wrote(tmp_path):
    folder = tmp_path / "B9102"
    _write_series(folder, "B9102", 4)
    (folder / "notes.md").write_text("mine\n")
    with pytest.raises(ValueError, match="pass --overwrite"):
        check_series_target(folder)
    _write_series(folder, "B9102", 2, overwrite=True)
    names = sorted(p.name for p in folder.iterdir())
    assert names == [
        "B9102_0001.png",
        "B9102_0002.png",
        "ground_truth.txt",
        "notes.md",  # not a file of the series: kept
        "projections.npz",
        SERIES_RECORD,
    ]
    assert sorted(read_ground_truth(folder / "ground_truth.txt")) == [1, 2]
    # A folder xrayjax did not write (a GDXray series) is refused even with overwrite.
    real = tmp_path / "B0009"
    real.mkdir()
    write_image(real / "B0009_0001.png", SMOOTH)
    before = (real / "B0009_0001.png").read_bytes()
    for overwrite in (False, True):
        with pytest.raises(ValueError, match="not a series written by xrayjax"):
            SeriesWriter(real, "B0009", overwrite=overwrite)
    assert sorted(p.name for p in real.iterdir()) == ["B0009_0001.png"]
    assert (real / "B0009_0001.png").read_bytes() == before
    with pytest.raises(ValueError, match="not a folder"):
        check_series_target(real / "B0009_0001.png")
    check_series_target(tmp_path / "new")  # missing: fine
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / ".hidden").write_text("")
    check_series_target(tmp_path / "empty")  # hidden files aside, empty


def test_series_writer_errors(tmp_path):
    with pytest.raises(ValueError, match="name"):
        SeriesWriter(tmp_path / "a", "../x")
    writer = SeriesWriter(tmp_path / "a", "A0001")
    with pytest.raises(ValueError, match="positive image number"):
        writer.add_image(0, SMOOTH)
    writer.finish()
    with pytest.raises(ValueError, match="finished"):
        writer.add_image(1, SMOOTH)
    with pytest.raises(ValueError, match="already finished"):
        writer.finish()


def test_real_gdxray_series_read_without_any_marker(gdxray_root):
    data = GDXray(gdxray_root)
    for series in ("B0009", "B0049"):
        folder = data.series_path(series)
        assert not written_by_xrayjax(folder)
        k = data.image_numbers(series)[0]
        image = data.load_image(series, k)
        path = data.image_path(series, k)
        np.testing.assert_array_equal(image, cv2.imread(str(path), cv2.IMREAD_GRAYSCALE))
