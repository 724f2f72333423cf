"""AISM on real GDXray images (skipped without GDXray) and the train/detect commands."""

import json

import cv2
import numpy as np

from xrayjax.cli import main
from xrayjax.data import GDXray
from xrayjax.detection import DetectConfig, TrainConfig, detect, segment_object, train_aism
from xrayjax.evaluation import iou


def test_segment_revolver_crop_on_flat_background(gdxray_root):
    crop = GDXray(gdxray_root).load_image("B0049", 1)
    mask = segment_object(crop)
    ys, xs = np.nonzero(mask)
    # The revolver is dark, the background bright; the object leaves a margin of background.
    assert np.median(crop[mask]) < 60 and np.median(crop[~mask]) > 180
    assert xs.min() > 0 and ys.min() > 0 and xs.max() < crop.shape[1] - 1
    assert 0.1 < mask.mean() < 0.9


def test_pistol_found_in_its_own_scene(gdxray_root):
    data = GDXray(gdxray_root)
    image = data.load_image("B0009", 1)
    gt = data.ground_truth("B0009")[1][0]
    x1, y1, x2, y2 = np.round(gt).astype(int)
    model = train_aism(
        [image[y1 : y2 + 1, x1 : x2 + 1]],
        TrainConfig(rotations=(0.0,), codebook_size=300),
    )
    dets = detect(model, image, DetectConfig(threshold=0.5))
    assert dets.boxes.shape[0] >= 1
    assert float(iou(dets.boxes[0], gt)) > 0.5


def _crop(seed):
    rng = np.random.default_rng(seed)
    crop = np.full((150, 200), 225, np.uint8)
    cv2.fillPoly(
        crop, [np.array([[20, 70], [100, 15], [185, 40], [160, 130], [60, 120]], np.int32)], 60
    )
    for _ in range(12):
        x, y = int(rng.integers(60, 150)), int(rng.integers(45, 105))
        cv2.circle(crop, (x, y), int(rng.integers(3, 9)), int(rng.integers(100, 200)), -1)
    return cv2.GaussianBlur(crop, (3, 3), 0.8)


def test_train_and_detect_commands(tmp_path, capsys):
    crops = tmp_path / "crops"
    crops.mkdir()
    crop = _crop(0)
    cv2.imwrite(str(crops / "obj_0001.png"), crop)
    cv2.imwrite(str(crops / "obj_0002.png"), cv2.rotate(crop, cv2.ROTATE_90_CLOCKWISE))
    model = tmp_path / "model.npz"
    args = [
        "train",
        "--object",
        "thing",
        str(crops),
        "--out",
        str(model),
        "--rotations",
        "0",
        "--codebook-size",
        "100",
    ]
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["crops"] == 2
    scene = np.full((400, 500), 225, np.uint8)
    scene[200:350, 250:450] = crop
    cv2.imwrite(str(tmp_path / "scene.png"), scene)
    fig = tmp_path / "fig.png"
    assert (
        main(["detect", str(tmp_path / "scene.png"), "--model", str(model), "--out", str(fig)]) == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"boxes", "scores"} and len(out["boxes"]) == len(out["scores"]) >= 1
    box = np.array(out["boxes"][0])
    assert float(iou(box, np.array([270.0, 215, 435, 330]))) > 0.5
    assert cv2.imread(str(fig)).shape == (400, 500, 3)
    capsys.readouterr()
    assert main(["detect", str(tmp_path / "none.png"), "--model", str(model)]) == 2
    assert "error: IMAGE:" in capsys.readouterr().err
    assert main(["train", "--object", "x", str(tmp_path / "nowhere"), "--out", str(model)]) == 2
    assert "error: CROPS_DIR:" in capsys.readouterr().err
