"""GDXray reader: layout, images, rig files and errors, on a fake folder and on the real subset."""

import pathlib

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from xrayjax.data import (
    GDXray,
    default_gdxray_root,
    manipulator_poses,
    read_hyperbolic_parameters,
    read_image,
    read_manipulator_positions,
)

_RNG = np.random.default_rng(7)
GRAY = _RNG.integers(0, 256, size=(30, 40), dtype=np.uint8)
RGB = _RNG.integers(0, 256, size=(20, 24, 3), dtype=np.uint8)  # BGR order as cv2 writes it
DEEP = _RNG.integers(0, 65536, size=(16, 18), dtype=np.uint16)
DEEP[0, :4] = [0, 128, 129, 65535]
SMOOTH = np.tile(np.linspace(40, 200, 32).astype(np.uint8), (24, 1))
HYPERBOLIC = [4.7, 280.0, 379.0, 884.0, 332.0, 363.0, 2.05, 2.13]
POSITIONS = np.array(
    [
        [1.2, 88.0, 510.0, 0.03, -0.0, 0.0095],
        [1.2, 88.0, 510.0, 0.03, 0.2, 0.0979],
        [-3.0, 12.5, 480.0, -1.1, 0.7, 3.0],
        [0.0, 0.0, 500.0, 0.0, 0.0, 0.3],
    ]
)


def _gray_reference(bgr):
    b, g, r = (bgr[..., i].astype(np.float64) for i in range(3))
    return 0.299 * r + 0.587 * g + 0.114 * b


def _snapshot(root):
    return sorted(
        (str(p.relative_to(root)), p.stat().st_size, p.stat().st_mtime_ns) for p in root.rglob("*")
    )


@pytest.fixture
def fake_root(tmp_path):
    root = tmp_path / "GDXray"
    bag = root / "Baggages" / "B0001"
    bag.mkdir(parents=True)
    assert cv2.imwrite(str(bag / "B0001_0001.png"), GRAY)
    assert cv2.imwrite(str(bag / "B0001_0002.jpg"), np.dstack([SMOOTH] * 3))
    assert cv2.imwrite(str(bag / "B0001_0003.png"), RGB)
    assert cv2.imwrite(str(bag / "B0001_0004.png"), DEEP)
    assert cv2.imwrite(str(bag / "B0001_0005.png"), np.dstack([RGB, RGB[..., :1]]))  # BGRA
    assert cv2.imwrite(str(bag / "B0001_0012.jpeg"), SMOOTH)
    assert cv2.imwrite(str(bag / "B0001_0012.png"), GRAY)  # PNG preferred over JPEG
    (bag / "ground_truth.txt").write_text("1 10 20 30 40\n12 1 2 4 3\n")
    (bag / "notes.txt").write_text("not an image\n")
    (bag / "broken.png").write_bytes(b"not a png")
    (root / "Baggages" / "B0002").mkdir()
    cast = root / "Castings" / "C0001"
    cast.mkdir(parents=True)
    for k in (1, 2, 3):
        assert cv2.imwrite(str(cast / f"C0001_{k:04d}.png"), GRAY)
    (cast / "HyperbolicModel.txt").write_text("".join(f"   {v:.7e}\n" for v in HYPERBOLIC))
    np.savetxt(cast / "ManipulatorPosition.txt", POSITIONS, fmt="%15.7e")
    np.savetxt(cast / "ManipulatorPositionbak.txt", -POSITIONS, fmt="%15.7e")
    settings = root / "Settings" / "S0002"
    settings.mkdir(parents=True)
    assert cv2.imwrite(str(settings / "plate.png"), GRAY)
    # A series stored under an unexpected group is found by search.
    (root / "Extras" / "B0099").mkdir(parents=True)
    assert cv2.imwrite(str(root / "Extras" / "B0099" / "B0099_0007.png"), GRAY)
    (root / ".hidden").mkdir()
    return root


# Root ---------------------------------------------------------------------------------


def test_root_from_argument_environment_and_home(fake_root, monkeypatch, tmp_path):
    monkeypatch.setenv("XRAYJAX_GDXRAY", str(fake_root))
    assert GDXray().root == fake_root
    assert GDXray(str(fake_root)) == GDXray(fake_root)
    monkeypatch.delenv("XRAYJAX_GDXRAY")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert default_gdxray_root() == tmp_path / "GDXray"
    assert GDXray().root == fake_root  # fake_root is tmp_path/GDXray


def test_missing_root_says_path_and_variable(tmp_path, monkeypatch):
    missing = tmp_path / "nowhere"
    with pytest.raises(
        FileNotFoundError, match=r"GDXray root not found: .*nowhere.*XRAYJAX_GDXRAY"
    ):
        GDXray(missing)
    monkeypatch.setenv("XRAYJAX_GDXRAY", str(missing))
    with pytest.raises(FileNotFoundError, match="nowhere"):
        GDXray()


# Layout -------------------------------------------------------------------------------


def test_groups_and_series(fake_root):
    data = GDXray(fake_root)
    assert data.groups() == ["Baggages", "Castings", "Extras", "Settings"]
    assert data.series("Baggages") == ["B0001", "B0002"]
    assert data.series_path("B0001") == fake_root / "Baggages" / "B0001"
    assert data.series_path("S0002") == fake_root / "Settings" / "S0002"
    assert data.series_path("B0099") == fake_root / "Extras" / "B0099"


def test_missing_group_and_series_list_what_exists(fake_root):
    data = GDXray(fake_root)
    with pytest.raises(
        FileNotFoundError, match=r"group 'Welds' not found.*groups: Baggages, Castings"
    ):
        data.series("Welds")
    with pytest.raises(
        FileNotFoundError, match=r"series 'B0003' not found.*Baggages: B0001, B0002"
    ):
        data.series_path("B0003")
    with pytest.raises(FileNotFoundError, match=r"series 'W0001' not found.*groups: Baggages"):
        data.load_image("W0001", 1)
    with pytest.raises(ValueError, match="series must be a series name"):
        data.series_path("../B0001")


def test_image_numbers_and_files(fake_root):
    data = GDXray(fake_root)
    assert data.image_numbers("B0001") == [1, 2, 3, 4, 5, 12]
    assert data.image_numbers("B0002") == []
    assert data.image_path("B0001", 12).name == "B0001_0012.png"
    assert data.image_path("B0001", np.int64(2)).name == "B0001_0002.jpg"
    assert "notes.txt" not in data.image_files("B0001")
    assert data.image_files("S0002") == ["plate.png"]
    assert data.image_numbers("S0002") == []
    assert data.image_path("S0002", "plate") == fake_root / "Settings/S0002/plate.png"
    assert data.image_path("S0002", "plate.png") == fake_root / "Settings/S0002/plate.png"


# Images -------------------------------------------------------------------------------


def test_load_png_gray_exact(fake_root):
    image = GDXray(fake_root).load_image("B0001", 1)
    assert image.dtype == np.uint8 and image.shape == (30, 40)
    np.testing.assert_array_equal(image, GRAY)
    np.testing.assert_array_equal(GDXray(fake_root).load_image("S0002", "plate"), GRAY)


def test_load_jpeg_with_three_equal_channels(fake_root):
    data = GDXray(fake_root)
    image = data.load_image("B0001", 2)
    assert image.dtype == np.uint8 and image.shape == SMOOTH.shape
    decoded = cv2.imread(str(data.image_path("B0001", 2)), cv2.IMREAD_COLOR)
    assert np.abs(image - _gray_reference(decoded)).max() <= 1.0
    assert np.abs(image.astype(int) - SMOOTH).max() <= 3  # JPEG is lossy


def test_load_colour_png_converted_to_gray(fake_root):
    data = GDXray(fake_root)
    for k in (3, 5):  # BGR and BGRA
        image = data.load_image("B0001", k)
        assert image.dtype == np.uint8 and image.shape == RGB.shape[:2]
        assert np.abs(image - _gray_reference(RGB)).max() <= 1.0


def test_load_16_bit_scaled_by_fixed_rule(fake_root):
    image = GDXray(fake_root).load_image("B0001", 4)
    assert image.dtype == np.uint8 and image.shape == DEEP.shape
    np.testing.assert_array_equal(image, np.round(DEEP / 257.0).astype(np.uint8))
    np.testing.assert_array_equal(image[0, :4], [0, 0, 1, 255])


def test_read_image_errors(fake_root):
    with pytest.raises(ValueError, match=r"broken\.png: not a readable image"):
        read_image(fake_root / "Baggages/B0001/broken.png")
    with pytest.raises(FileNotFoundError, match=r"image file not found: .*absent\.png"):
        read_image(fake_root / "absent.png")


def test_missing_image_and_bad_k(fake_root):
    data = GDXray(fake_root)
    with pytest.raises(
        FileNotFoundError, match=r"image 6 of series B0001 not found.*1, 2, 3, 4, 5, 12"
    ):
        data.load_image("B0001", 6)
    with pytest.raises(FileNotFoundError, match=r"image 1 of series B0002.*no image numbers"):
        data.image_path("B0002", 1)
    with pytest.raises(FileNotFoundError, match=r"image 'grid' not found.*plate\.png"):
        data.image_path("S0002", "grid")
    for bad in (0, -3, True):
        with pytest.raises(ValueError, match="k must be a positive image number"):
            data.image_path("B0001", bad)


def test_ground_truth_of_series(fake_root):
    data = GDXray(fake_root)
    boxes = data.ground_truth("B0001")
    np.testing.assert_array_equal(boxes[1], [[9, 29, 19, 39]])
    np.testing.assert_array_equal(boxes[12], [[0, 2, 1, 3]])  # swapped y ordered
    with pytest.raises(
        FileNotFoundError, match=r"series B0002 has no ground truth.*ground_truth\.txt"
    ):
        data.ground_truth("B0002")


# Rig ----------------------------------------------------------------------------------


def _check_poses(poses, positions):
    assert poses.shape == (len(positions), 4, 4)
    for pose, (tx, ty, tz, wx, wy, wz) in zip(poses, positions, strict=True):
        # Intrinsic x-y-z Euler angles: Rx(wx) @ Ry(wy) @ Rz(wz).
        reference = Rotation.from_euler("XYZ", [wx, wy, wz]).as_matrix()
        np.testing.assert_allclose(pose[:3, :3], reference, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(pose[:3, 3], [tx, ty, tz])
        np.testing.assert_array_equal(pose[3], [0, 0, 0, 1])
        np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)
        assert np.linalg.det(pose[:3, :3]) == pytest.approx(1.0, abs=1e-12)


def test_manipulator_poses_match_scipy_euler(fake_root):
    positions = read_manipulator_positions(fake_root / "Castings/C0001/ManipulatorPosition.txt")
    np.testing.assert_allclose(positions, POSITIONS, rtol=1e-7)
    _check_poses(manipulator_poses(positions), positions)


def test_rotation_agrees_with_geometry():
    from xrayjax.geometry import rotation_matrix

    poses = manipulator_poses(POSITIONS)
    for pose, (_, _, _, wx, wy, wz) in zip(poses, POSITIONS, strict=True):
        np.testing.assert_allclose(
            pose[:3, :3], np.asarray(rotation_matrix(wx, wy, wz)), atol=1e-12
        )


def test_castings_rig(fake_root):
    from xrayjax.geometry import HyperbolicModel

    parameters = read_hyperbolic_parameters(fake_root / "Castings/C0001/HyperbolicModel.txt")
    assert list(parameters) == ["alpha", "u0", "v0", "f", "a", "b", "kx", "ky"]
    np.testing.assert_allclose(list(parameters.values()), HYPERBOLIC, rtol=1e-7)
    model, poses = GDXray(fake_root).castings_rig()
    assert isinstance(model, HyperbolicModel)
    np.testing.assert_allclose(
        [float(getattr(model, name)) for name in parameters], HYPERBOLIC, rtol=1e-7
    )
    # 3 images, 4 positions: image k gets row k (1-based); the .bak file is not used.
    _check_poses(poses, np.loadtxt(fake_root / "Castings/C0001/ManipulatorPosition.txt")[:3])


def test_rig_errors(fake_root):
    folder = fake_root / "Castings/C0001"
    data = GDXray(fake_root)
    assert cv2.imwrite(str(folder / "C0001_0009.png"), GRAY)
    with pytest.raises(ValueError, match=r"has 4 positions but series C0001 has image 9"):
        data.castings_rig()
    (folder / "ManipulatorPosition.txt").write_text("1 2 3 4 5 6\n1 2 3 4 5\n")
    with pytest.raises(ValueError, match=r"position 2 has 5 numbers, expected 6"):
        data.castings_rig()
    (folder / "ManipulatorPosition.txt").unlink()
    with pytest.raises(FileNotFoundError, match=r"manipulator-position file not found.*C0001"):
        data.castings_rig()
    (folder / "HyperbolicModel.txt").write_text("1 2 3\n4 5 6 7\n")
    with pytest.raises(ValueError, match=r"HyperbolicModel\.txt: expected 8 numbers .* got 7"):
        data.castings_rig()
    (folder / "HyperbolicModel.txt").unlink()
    with pytest.raises(FileNotFoundError, match=r"hyperbolic-model file not found"):
        data.castings_rig()
    with pytest.raises(FileNotFoundError, match="hyperbolic-model file not found"):
        data.castings_rig("B0001")


# Projections of twin sequences ---------------------------------------------------------


def test_projections_file(fake_root):
    data = GDXray(fake_root)
    folder = data.series_path("B0001")
    with pytest.raises(
        FileNotFoundError, match=r"series B0001 has no projection matrices.*projections\.npz"
    ):
        data.projections("B0001")
    matrices = _RNG.normal(size=(5, 3, 4))
    gammas = np.linspace(0.0, 1.0, 5)
    np.savez(folder / "projections.npz", P=matrices)
    np.testing.assert_array_equal(data.projections("B0001"), matrices)
    with pytest.raises(ValueError, match=r"has no stage angles \(key 'gammas'\)"):
        data.stage_angles("B0001")
    np.savez(folder / "projections.npz", P=matrices, gammas=gammas)
    np.testing.assert_array_equal(data.projections("B0001"), matrices)
    np.testing.assert_array_equal(data.stage_angles("B0001"), gammas)
    np.savez(folder / "projections.npz", P=matrices, gammas=gammas[:3])
    with pytest.raises(ValueError, match=r"'gammas' has shape \(3,\), expected \(5,\)"):
        data.stage_angles("B0001")
    np.savez(folder / "projections.npz", P=matrices[:, :2])
    with pytest.raises(ValueError, match=r"'P' has shape \(5, 2, 4\), expected \(V, 3, 4\)"):
        data.projections("B0001")
    np.savez(folder / "projections.npz", Q=matrices)
    with pytest.raises(ValueError, match=r"has no key 'P'; keys: Q"):
        data.projections("B0001")
    matrices[1, 2, 3] = np.nan
    np.savez(folder / "projections.npz", P=matrices)
    with pytest.raises(ValueError, match="non-finite"):
        data.projections("B0001")


def test_reader_never_writes(fake_root):
    before = _snapshot(fake_root)
    data = GDXray(fake_root)
    for series in ("B0001", "C0001", "S0002", "B0099"):
        for k in data.image_numbers(series):
            data.load_image(series, k)
    data.load_image("S0002", "plate")
    data.ground_truth("B0001")
    data.castings_rig()
    assert _snapshot(fake_root) == before


# Real data ----------------------------------------------------------------------------


def test_real_layout(gdxray_root):
    data = GDXray(gdxray_root)
    assert {"Baggages", "Castings", "Settings"} <= set(data.groups())
    assert "B0009" in data.series("Baggages")
    assert data.image_numbers("C0001") == list(range(1, 73))


def test_real_images(gdxray_root):
    data = GDXray(gdxray_root)
    bag = data.load_image("B0009", 1)
    assert bag.dtype == np.uint8 and bag.shape == (452, 612)
    np.testing.assert_array_equal(
        bag, cv2.imread(str(data.image_path("B0009", 1)), cv2.IMREAD_UNCHANGED)
    )
    crop = data.load_image("B0049", 1)
    assert crop.dtype == np.uint8 and crop.ndim == 2
    decoded = cv2.imread(str(data.image_path("B0049", 1)), cv2.IMREAD_COLOR)
    assert crop.shape == decoded.shape[:2]
    assert np.abs(crop - _gray_reference(decoded)).max() <= 1.0
    plate = data.load_image("S0002", "plate")
    assert plate.dtype == np.uint8 and plate.shape == (572, 748)
    assert data.load_image("C0001", 72).shape == (572, 768)


def test_real_castings_rig(gdxray_root):
    data = GDXray(gdxray_root)
    folder = data.series_path("C0001")
    before = _snapshot(folder)
    model, poses = data.castings_rig("C0001")
    assert poses.shape == (72, 4, 4) and poses.dtype == np.float64
    rows = np.loadtxt(folder / "ManipulatorPosition.txt")
    assert rows.shape == (73, 6)
    _check_poses(poses, rows[:72])
    hyperbolic = np.loadtxt(folder / "HyperbolicModel.txt")
    names = ["alpha", "u0", "v0", "f", "a", "b", "kx", "ky"]
    np.testing.assert_array_equal([float(getattr(model, n)) for n in names], hyperbolic)
    assert _snapshot(folder) == before


def test_real_missing_image_lists_numbers(gdxray_root):
    with pytest.raises(
        FileNotFoundError, match=r"image 2 of series B0009 not found.*image numbers: 1$"
    ):
        GDXray(gdxray_root).load_image("B0009", 2)
    assert isinstance(GDXray(gdxray_root).series_path("B0046"), pathlib.Path)
