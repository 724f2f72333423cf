"""The bad-input table of the `xrayjax` command: missing, empty, corrupt and wrong-type
inputs; NaN, infinite, negative, zero and huge numbers; unknown names; unwritable,
existing and input-equal outputs; interrupts and failures during a write.

Every case fails before any training, rendering or fitting (the table runs in seconds):
each asserts the exit status, one line `xrayjax <command>: error: <flag>: ...` naming the
argument, no traceback, and that no input changed and no output was left half-written.
"""

import hashlib
import json
import pathlib
import subprocess
import sys
import types

import cv2
import jax.numpy as jnp
import numpy as np
import pytest

import xrayjax.calibration
import xrayjax.detection
import xrayjax.sim
from xrayjax.cli import UsageError, main
from xrayjax.data import (
    SERIES_INCOMPLETE,
    SERIES_RECORD,
    GDXray,
    IncompleteSeriesError,
    SeriesWriter,
    read_image,
    write_ground_truth,
)
from xrayjax.detection import AISMModel, TrainConfig, load, save

REPO = pathlib.Path(__file__).resolve().parents[2]
TARGET = REPO / "calib_data" / "ball_target.json"
MARKERS = sorted((REPO / "calib_data" / "ball_target").glob("*.png"))


def _model(codebook_value: float = 0.5) -> AISMModel:
    """A small, valid AISM model built by hand (no training)."""
    rng = np.random.default_rng(0)
    k, o = 4, 2
    codebook = rng.random((k, 128)).astype(np.float32)
    codebook[0, 0] = codebook_value
    return AISMModel(
        codebook=jnp.asarray(codebook),
        entry_weights=jnp.ones(k),
        occurrence_boxes=jnp.asarray(np.tile([-1.0, -1.0, 1.0, 1.0], (k, o, 1))),
        occurrence_scales=jnp.ones((k, o)),
        occurrence_offsets=jnp.zeros((k, o, 2)),
        occurrence_angles=jnp.zeros((k, o)),
        occurrence_outlines=jnp.zeros((k, o), int),
        outlines=jnp.asarray(np.array([[[-5.0, -5.0], [5.0, -5.0], [5.0, 5.0], [-5.0, 5.0]]])),
        occurrence_counts=jnp.full(k, o, int),
        object_size=40.0,
        n_views=1,
        config=TrainConfig(rotations=(0.0,)),
    )


def _image(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    image = np.full((120, 160), 210, np.uint8)
    for _ in range(12):
        x, y = int(rng.integers(10, 150)), int(rng.integers(10, 110))
        cv2.circle(image, (x, y), int(rng.integers(3, 12)), int(rng.integers(20, 180)), -1)
    return image


def _snapshot(folder: pathlib.Path) -> dict[str, str]:
    """Every file under `folder` and the SHA-256 of its bytes."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _partials(folder: pathlib.Path) -> list[pathlib.Path]:
    return [p for p in folder.rglob("*") if p.name.endswith(".partial")]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> pathlib.Path:
    """The inputs of every case (never to change): images good and bad, models good and
    bad, crop and series folders, a ball-target marker image set."""
    d = tmp_path_factory.mktemp("inputs")
    good = _image()
    cv2.imwrite(str(d / "good.png"), good)
    png = (d / "good.png").read_bytes()
    (d / "trunc.png").write_bytes(png[: len(png) // 2])
    jpeg = cv2.imencode(".jpg", good)[1].tobytes()
    (d / "trunc.jpg").write_bytes(jpeg[: int(len(jpeg) * 0.6)])  # libjpeg only warns
    (d / "empty.png").write_bytes(b"")
    (d / "text.png").write_text("not an image\n")
    (d / "folder.png").mkdir()
    (d / "notes.txt").write_text("a file\n")
    save(d / "model.npz", _model())
    save(d / "nan_model.npz", _model(float("nan")))
    data = dict(np.load(d / "model.npz"))
    meta = json.loads(str(data["meta"]))
    data["meta"] = np.array(json.dumps({**meta, "version": 99}))
    np.savez(d / "future_model.npz", **data)
    blob = (d / "model.npz").read_bytes()
    (d / "cut_model.npz").write_bytes(blob[: len(blob) // 2])
    for name, files in (("crops", ["good.png"]), ("bad_crops", ["trunc.jpg"]), ("no_crops", [])):
        (d / name).mkdir()
        for f in files:
            (d / name / f"crop_{f}").write_bytes((d / f).read_bytes())
    # A GDXray-like series whose ground-truth box lies outside its image.
    (d / "X0001").mkdir()
    cv2.imwrite(str(d / "X0001" / "X0001_0001.png"), good)
    write_ground_truth(d / "X0001" / "ground_truth.txt", {1: np.array([[500.0, 5, 600, 50]])})
    (d / "X0002").mkdir()  # no ground truth
    cv2.imwrite(str(d / "X0002" / "X0002_0001.png"), good)
    np.save(d / "nan.npy", np.full((20, 20), np.nan))
    (d / "calib").mkdir()  # a marker image named as an output of `calibrate`
    (d / "calib" / "residuals.png").write_bytes(MARKERS[0].read_bytes())
    (d / "bad.json").write_text("{not json")
    # A complete series xrayjax wrote (three small views) and an incomplete one.
    for name, finish in (("B9001", True), ("B9002", False)):
        writer = SeriesWriter(d / "root" / "Baggages" / name, name)
        for k in (1, 2, 3):
            writer.add_image(k, _image(k))
        if finish:
            P = np.stack([np.hstack([np.eye(3), [[k], [0.0], [500.0]]]) for k in (1, 2, 3)])
            writer.finish(arrays={"P": P, "gammas": np.deg2rad([0.0, 5.0, 10.0])})
    # A copy of a GDXray series (no xrayjax record): never to be overwritten.
    real = d / "root" / "Baggages" / "B0009"
    real.mkdir()
    cv2.imwrite(str(real / "B0009_0001.png"), good)
    write_ground_truth(real / "ground_truth.txt", {1: np.array([[10.0, 10, 50, 50]])})
    return d


def _run(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as stop:  # argparse's own errors
        return stop.code


# Each case: (id, argv as a function of the inputs folder and a fresh output folder, the
# flag the message must name, and a text it must hold).
# fmt: off
DETECT = [
    ("missing image", ["detect", "{d}/none.png", "--model", "{d}/model.npz"], "IMAGE", "does not exist"),
    ("empty image", ["detect", "{d}/empty.png", "--model", "{d}/model.npz"], "IMAGE", "empty"),
    ("truncated jpeg", ["detect", "{d}/trunc.jpg", "--model", "{d}/model.npz"], "IMAGE", "not a complete JPEG"),
    ("truncated png", ["detect", "{d}/trunc.png", "--model", "{d}/model.npz"], "IMAGE", "truncated or corrupt"),
    ("text as image", ["detect", "{d}/text.png", "--model", "{d}/model.npz"], "IMAGE", "not a readable image"),
    ("folder as image", ["detect", "{d}/folder.png", "--model", "{d}/model.npz"], "IMAGE", "not a file"),
    ("missing model", ["detect", "{d}/good.png", "--model", "{d}/none.npz"], "--model", "does not exist"),
    ("image as model", ["detect", "{d}/good.png", "--model", "{d}/good.png"], "--model", "not an .npz model"),
    ("nan model", ["detect", "{d}/good.png", "--model", "{d}/nan_model.npz"], "--model", "non-finite"),
    ("future model", ["detect", "{d}/good.png", "--model", "{d}/future_model.npz"], "--model", "format version 99"),
    ("cut model", ["detect", "{d}/good.png", "--model", "{d}/cut_model.npz"], "--model", "not an .npz model file"),
    ("nan threshold", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--threshold", "nan"], "--threshold", "expected a number >= 0"),
    ("inf threshold", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--threshold", "inf"], "--threshold", "expected a number"),
    ("negative threshold", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--threshold", "-1"], "--threshold", "expected a number"),
    ("negative max side", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--max-side", "-5"], "--max-side", "expected an integer >= 1"),
    ("zero max side", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--max-side", "0"], "--max-side", "expected an integer >= 1"),
    ("huge upscale", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--upscale", "1e9"], "--upscale", "in [1, 16]"),
    ("small upscale", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--upscale", "0.5"], "--upscale", "in [1, 16]"),
    ("keypoint box 2", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--keypoint-box", "2"], "--keypoint-box", "in [0, 1]"),
    ("out is the image", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--out", "{d}/good.png"], "--out", "is an input"),
    ("out is the model", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--out", "{d}/model.npz"], "--out", "ending in"),
    ("out in no folder", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--out", "{out}/no/f.png"], "--out", "does not exist"),
    ("out under a file", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--out", "{d}/notes.txt/f.png"], "--out", "is not a folder"),
    ("out is a folder", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--out", "{d}/folder.png"], "--out", "is a folder"),
    ("out of no image type", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--out", "{out}/f.txt"], "--out", "ending in .png"),
    ("unknown flag", ["detect", "{d}/good.png", "--model", "{d}/model.npz", "--frobnicate"], "unrecognized arguments", "--frobnicate"),
]
SIMULATE = [
    ("zero views", ["simulate", "--out", "{out}", "--views", "0"], "--views", "expected an integer >= 1"),
    ("nan views", ["simulate", "--out", "{out}", "--views", "nan"], "--views", "expected an integer"),
    ("huge exponent views", ["simulate", "--out", "{out}", "--views", "1e400"], "--views", "expected an integer"),
    ("nan step", ["simulate", "--out", "{out}", "--step-deg", "nan"], "--step-deg", "expected a finite number"),
    ("inf step", ["simulate", "--out", "{out}", "--step-deg", "inf"], "--step-deg", "expected a finite number"),
    ("zero step", ["simulate", "--out", "{out}", "--step-deg", "0"], "--step-deg", "moves the stage"),
    ("full-turn step", ["simulate", "--out", "{out}", "--step-deg", "360"], "--step-deg", "moves the stage"),
    ("difficulty 2", ["simulate", "--out", "{out}", "--difficulty", "2"], "--difficulty", "in [0, 1]"),
    ("nan difficulty", ["simulate", "--out", "{out}", "--difficulty", "nan"], "--difficulty", "in [0, 1]"),
    ("negative clutter", ["simulate", "--out", "{out}", "--clutter", "-1"], "--clutter", "in [0, 200]"),
    ("huge clutter", ["simulate", "--out", "{out}", "--clutter", "1000000"], "--clutter", "in [0, 200]"),
    ("zero binning", ["simulate", "--out", "{out}", "--binning", "0"], "--binning", "expected an integer >= 1"),
    ("huge binning", ["simulate", "--out", "{out}", "--binning", "100000"], "--binning", "fewer than 2 pixels"),
    ("negative seed", ["simulate", "--out", "{out}", "--seed", "-1"], "--seed", "in [0, 4294967295]"),
    ("huge seed", ["simulate", "--out", "{out}", "--seed", str(2**40)], "--seed", "in [0, 4294967295]"),
    ("bad series name", ["simulate", "--out", "{out}", "--series", "bag1"], "--series", "like B9001"),
    ("series as a path", ["simulate", "--out", "{out}", "--series", "../B9001"], "--series", "like B9001"),
    ("unknown threat", ["simulate", "--out", "{out}", "--threat", "knife"], "--threat", "invalid choice: 'knife'"),
    ("out under a file", ["simulate", "--out", "{d}/notes.txt/twin"], "--out", "not a folder"),
    ("out is a file", ["simulate", "--out", "{d}/notes.txt"], "--out", "not a folder"),
    ("over a GDXray series", ["simulate", "--out", "{d}/root/Baggages", "--series", "B0009"], "--out", "never overwritten"),
    ("over a GDXray series, --overwrite", ["simulate", "--out", "{d}/root/Baggages", "--series", "B0009", "--overwrite"], "--out", "never overwritten"),
    ("over an xrayjax series", ["simulate", "--out", "{d}/root/Baggages", "--series", "B9001"], "--out", "pass --overwrite"),
    ("over an incomplete series", ["simulate", "--out", "{d}/root/Baggages", "--series", "B9002"], "--out", "an incomplete series"),
]
CALIBRATE = [
    ("missing image", ["calibrate", "{d}/none.png", "--target", "{target}", "--gammas", "0", "--out", "{out}"], "images", "does not exist"),
    ("truncated image", ["calibrate", "{d}/trunc.jpg", "--target", "{target}", "--gammas", "0", "--out", "{out}"], "images", "not a complete JPEG"),
    ("text image", ["calibrate", "{d}/text.png", "--target", "{target}", "--gammas", "0", "--out", "{out}"], "images", "not a readable image"),
    ("nan npy image", ["calibrate", "{d}/nan.npy", "--target", "{target}", "--gammas", "0", "--out", "{out}"], "images", "non-finite"),
    ("missing target", ["calibrate", "{m0}", "--target", "{d}/none.json", "--gammas", "0", "--out", "{out}"], "--target", "does not exist"),
    ("bad target", ["calibrate", "{m0}", "--target", "{d}/bad.json", "--gammas", "0", "--out", "{out}"], "--target", "not valid JSON"),
    ("nan gamma", ["calibrate", "{m0}", "{m1}", "--target", "{target}", "--gammas", "0,nan", "--out", "{out}"], "--gammas", "finite angles"),
    ("inf step", ["calibrate", "{m0}", "{m1}", "--target", "{target}", "--gammas", "0:inf", "--out", "{out}"], "--gammas", "finite angles"),
    ("zero step", ["calibrate", "{m0}", "{m1}", "--target", "{target}", "--gammas", "0:0", "--out", "{out}"], "--gammas", "moves the stage"),
    ("three-part gammas", ["calibrate", "{m0}", "--target", "{target}", "--gammas", "0:1:2", "--out", "{out}"], "--gammas", "start:step"),
    ("too few gammas", ["calibrate", "{m0}", "{m1}", "--target", "{target}", "--gammas", "0", "--out", "{out}"], "--gammas", "expected 2 angles"),
    ("words as gammas", ["calibrate", "{m0}", "--target", "{target}", "--gammas", "north", "--out", "{out}"], "--gammas", "finite angles"),
    ("zero max distance", ["calibrate", "{m0}", "--target", "{target}", "--gammas", "0", "--out", "{out}", "--max-distance", "0"], "--max-distance", "expected a number > 0"),
    ("nan max rms", ["calibrate", "{m0}", "--target", "{target}", "--gammas", "0", "--out", "{out}", "--max-rms", "nan"], "--max-rms", "expected a number > 0"),
    ("negative min area", ["calibrate", "{m0}", "--target", "{target}", "--gammas", "0", "--out", "{out}", "--min-area", "-4"], "--min-area", "expected a number > 0"),
    ("max area below min", ["calibrate", "{m0}", "--target", "{target}", "--gammas", "0", "--out", "{out}", "--min-area", "50", "--max-area", "10"], "--max-area", "more than --min-area"),
    ("zero loss scale", ["calibrate", "{m0}", "--target", "{target}", "--gammas", "0", "--out", "{out}", "--loss-scale", "0"], "--loss-scale", "expected a number > 0"),
    ("unknown loss", ["calibrate", "{m0}", "--target", "{target}", "--gammas", "0", "--out", "{out}", "--loss", "l7"], "--loss", "invalid choice"),
    ("missing nominal", ["calibrate", "{m0}", "--target", "{target}", "--gammas", "0", "--out", "{out}", "--nominal", "{d}/none.json"], "--nominal", "does not exist"),
    ("bad nominal", ["calibrate", "{m0}", "--target", "{target}", "--gammas", "0", "--out", "{out}", "--nominal", "{d}/bad.json"], "--nominal", "not valid JSON"),
    ("out is a file", ["calibrate", "{m0}", "--target", "{target}", "--gammas", "0", "--out", "{d}/notes.txt"], "--out", "not a folder"),
    ("out would replace an input", ["calibrate", "{d}/calib/residuals.png", "--target", "{target}", "--gammas", "0", "--out", "{d}/calib"], "--out", "is an input"),
]
TRAIN = [
    ("missing crops", ["train", "{d}/none", "--object", "x", "--out", "{tmp}/m.npz"], "CROPS_DIR", "does not exist"),
    ("crops is a file", ["train", "{d}/good.png", "--object", "x", "--out", "{tmp}/m.npz"], "CROPS_DIR", "not a folder"),
    ("no crop images", ["train", "{d}/no_crops", "--object", "x", "--out", "{tmp}/m.npz"], "CROPS_DIR", "holds no image"),
    ("truncated crop", ["train", "{d}/bad_crops", "--object", "x", "--out", "{tmp}/m.npz"], "CROPS_DIR", "not a complete JPEG"),
    ("no object", ["train", "{d}/crops", "--out", "{tmp}/m.npz"], "--object", "name the target"),
    ("out onto a crop", ["train", "{d}/crops", "--object", "x", "--out", "{d}/crops/crop_good.png"], "--out", "is an input"),
    ("out onto a non-model", ["train", "{d}/crops", "--object", "x", "--out", "{d}/notes.txt"], "--out", "not an xrayjax model"),
    ("out in no folder", ["train", "{d}/crops", "--object", "x", "--out", "{out}/no/m.npz"], "--out", "does not exist"),
    ("out is a folder", ["train", "{d}/crops", "--object", "x", "--out", "{d}/crops"], "--out", "is a folder"),
    ("nan rotation", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--rotations", "0", "nan"], "--rotations", "finite number"),
    ("inf rotation", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--rotations", "inf"], "--rotations", "finite number"),
    ("zero codebook", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--codebook-size", "0"], "--codebook-size", "integer >= 1"),
    ("zero every", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--every", "0"], "--every", "integer >= 1"),
    ("nan object size", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--object-size", "nan"], "--object-size", "in (0, 4096]"),
    ("huge object size", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--object-size", "1e9"], "--object-size", "in (0, 4096]"),
    ("zero contrast", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--contrast-threshold", "0"], "--contrast-threshold", "in (0, 1]"),
    ("negative clutter copies", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--clutter-copies", "-1"], "--clutter-copies", "integer >= 0"),
    ("clutter copies, no scenes", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--clutter-copies", "2"], "--clutter-copies", "no --scenes"),
    ("nan false alarms", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--false-alarms-per-image", "nan"], "--false-alarms-per-image", "number >= 0"),
    ("box outside its image", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--scenes", "{d}/X0001"], "--scenes", "leaves no pixel"),
    ("scene without ground truth", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--scene-crops", "{d}/X0002"], "--scene-crops", "no ground_truth.txt"),
    ("missing negatives", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--negatives", "{d}/none.png", "--false-alarms-per-image", "1"], "--negatives", "does not exist"),
    ("truncated negative", ["train", "{d}/crops", "--object", "x", "--out", "{tmp}/m.npz", "--negatives", "{d}/trunc.jpg", "--false-alarms-per-image", "1"], "--negatives", "not a complete JPEG"),
    ("unknown recipe", ["train", "{d}/crops", "--out", "{tmp}/m.npz", "--recipe", "no-such-recipe"], "--recipe", "no recipe named"),
]
INSPECT = [
    ("missing sequence", ["inspect", "{d}/none", "--model", "{d}/model.npz", "--out", "{out}"], "SEQUENCE_DIR", "not a folder"),
    ("incomplete sequence", ["inspect", "{d}/root/Baggages/B9002", "--model", "{d}/model.npz", "--out", "{out}"], "SEQUENCE_DIR", "incomplete"),
    ("negative seed", ["inspect", "{d}/root/Baggages/B9001", "--model", "{d}/model.npz", "--seed", "-1"], "--seed", "in [0, 4294967295]"),
    ("nan reference", ["inspect", "{d}/root/Baggages/B9001", "--model", "{d}/model.npz", "--reference-gammas", "nan"], "--reference-gammas", "finite number"),
    ("nan model", ["inspect", "{d}/root/Baggages/B9001", "--model", "{d}/nan_model.npz", "--out", "{out}"], "--model", "non-finite"),
    ("out is a file", ["inspect", "{d}/root/Baggages/B9001", "--model", "{d}/model.npz", "--out", "{d}/notes.txt"], "--out", "not a folder"),
    ("start beyond the views", ["inspect", "{d}/root/Baggages/B9001", "--model", "{d}/model.npz", "--start", "9"], "--start", "one of the views (1-3)"),
]
OTHER = [
    ("unknown script", ["repro", "--only", "table9"], "--only", "unknown script(s) ['table9']"),
    ("no command flag", ["info", "--gdxray"], "--gdxray", "expected one argument"),
]
# fmt: on
CASES = [
    pytest.param(argv, flag, text, id=f"{argv[0]}: {name}")
    for name, argv, flag, text in DETECT + SIMULATE + CALIBRATE + TRAIN + INSPECT + OTHER
]


@pytest.mark.parametrize(("argv", "flag", "text"), CASES)
def test_bad_input_is_one_line_naming_the_argument(argv, flag, text, inputs, tmp_path, capsys):
    out = tmp_path / "out"
    fill = {"d": inputs, "out": out, "tmp": tmp_path, "target": TARGET}
    fill.update(m0=MARKERS[0], m1=MARKERS[1])
    argv = [a.format(**fill) for a in argv]
    before = _snapshot(inputs)
    code = _run(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"xrayjax {argv[0]}: error: "), err
    assert flag in lines[0] and text in lines[0], err
    # Nothing was changed, made or left half-written.
    assert _snapshot(inputs) == before
    assert list(tmp_path.iterdir()) == [] and not _partials(inputs)


def test_textures_from_gdxray_need_its_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("XRAYJAX_GDXRAY", raising=False)
    code = _run(["simulate", "--out", str(tmp_path / "twin"), "--textures", "gdxray"])
    err = capsys.readouterr().err
    assert code == 2 and "--textures: 'gdxray' needs XRAYJAX_GDXRAY" in err
    assert list(tmp_path.iterdir()) == []


def test_debug_shows_the_traceback_and_unexpected_failures_say_so(inputs, capsys, monkeypatch):
    args = ["detect", str(inputs / "none.png"), "--model", str(inputs / "model.npz")]
    with pytest.raises(UsageError, match="IMAGE: .* does not exist"):
        main(["--debug", *args])
    with pytest.raises(UsageError):
        main([*args, "--debug"])

    def broken(*_, **__):
        raise RuntimeError("a bug")

    monkeypatch.setattr(xrayjax.detection, "detect", broken)
    args = ["detect", str(inputs / "good.png"), "--model", str(inputs / "model.npz")]
    assert main([*args, "--threshold", "0"]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0] == (
        "xrayjax detect: failed: RuntimeError: a bug (rerun with --debug for the traceback)"
    )
    with pytest.raises(RuntimeError, match="a bug"):
        main(["--debug", *args, "--threshold", "0"])


def test_the_command_in_its_own_process_exits_2_with_one_line(inputs):
    code = "import sys; from xrayjax.cli import main; sys.exit(main(sys.argv[1:]))"
    args = ["detect", str(inputs / "trunc.jpg"), "--model", str(inputs / "model.npz")]
    done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert done.returncode == 2
    (line,) = done.stderr.strip().splitlines()  # not even libjpeg's warning
    assert line.startswith(f"xrayjax detect: error: IMAGE: {inputs / 'trunc.jpg'}: ")
    assert "not a complete JPEG image (truncated or corrupt: image file is truncated" in line


def _fake_detect(boxes):
    def detect(model, image, config):
        return types.SimpleNamespace(boxes=np.asarray(boxes, float), scores=np.ones(len(boxes)))

    return detect


def test_detect_out_replaced_atomically_or_kept_on_interrupt(inputs, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(xrayjax.detection, "detect", _fake_detect([[20.0, 30, 60, 70]]))
    figure = tmp_path / "figure.png"
    args = ["detect", str(inputs / "good.png"), "--model", str(inputs / "model.npz")]
    assert main([*args, "--threshold", "0", "--out", str(figure)]) == 0
    assert json.loads(capsys.readouterr().out) == {
        "boxes": [[20.0, 30.0, 60.0, 70.0]],
        "scores": [1.0],
    }
    drawn = read_image(figure)
    assert drawn.shape == (120, 160)
    first = figure.read_bytes()
    # An interrupt once the new figure's bytes are written, before it replaces the old one.
    monkeypatch.setattr(xrayjax.detection, "detect", _fake_detect([[5.0, 5, 15, 15]]))

    def interrupted(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr("os.fsync", interrupted)
    assert main([*args, "--threshold", "0", "--out", str(figure)]) == 130
    assert capsys.readouterr().err.strip().startswith("xrayjax detect: interrupted (each output")
    assert figure.read_bytes() == first and not _partials(tmp_path)


def test_detect_says_when_a_model_is_used_off_its_working_scale(tmp_path, capsys, monkeypatch):
    """A flag that moves the looks of a model's operating point off the scale their
    thresholds were calibrated at, and an image smaller than the objects the model finds,
    each get a note (the detection still runs)."""
    monkeypatch.setattr(xrayjax.detection, "detect_looks", _fake_detect([]))
    monkeypatch.setattr(xrayjax.detection, "detect", _fake_detect([]))
    point = xrayjax.detection.OperatingPoint((xrayjax.detection.DetectConfig(upscale=2.0),))
    save(tmp_path / "razor.npz", xrayjax.detection.with_operating_point(_model(), point))
    cv2.imwrite(str(tmp_path / "bag.png"), _image())
    args = ["detect", str(tmp_path / "bag.png"), "--model", str(tmp_path / "razor.npz")]
    assert main(args) == 0
    assert capsys.readouterr().err == ""  # at its working scale: no note
    assert main([*args, "--upscale", "1"]) == 0
    err = capsys.readouterr().err
    assert "note: --upscale 1.0 moves the model's looks off their working scale (upscale 2.0" in err
    # An image whose shorter side (15 px at upscale 1) is below the model's object size (40).
    cv2.imwrite(str(tmp_path / "small.png"), _image()[:15, :30])
    small = ["detect", str(tmp_path / "small.png"), "--model", str(_plain_model(tmp_path))]
    assert main([*small, "--threshold", "1"]) == 0
    err = capsys.readouterr().err
    assert "objects of about 40 px" in err and "shorter side (15 px)" in err


def _plain_model(folder):
    """The hand-built model, without an operating point, saved in `folder`."""
    path = folder / "plain.npz"
    save(path, _model())
    return path


class _Interrupted(KeyboardInterrupt):
    pass


def test_model_save_interrupted_or_disk_full_keeps_the_old_model(
    inputs, tmp_path, capsys, monkeypatch
):
    """`train --out` over a model: an interrupt or a full disk in the middle of writing the
    new one leaves the old file whole (the training itself is replaced by a stand-in)."""
    path = tmp_path / "m.npz"
    save(path, _model(0.25))
    old = path.read_bytes()
    monkeypatch.setattr(xrayjax.detection, "train_aism", lambda crops, config, **_: _model(0.75))
    real_savez = np.savez_compressed
    for error, code in ((_Interrupted(), 130), (OSError(28, "No space left on device"), 1)):

        def half_then_fail(fh, error=error, **arrays):
            fh.write(b"PK\x03\x04 half of a model")
            raise error

        monkeypatch.setattr(np, "savez_compressed", half_then_fail)
        args = ["train", str(inputs / "crops"), "--object", "x", "--out", str(path)]
        assert main(args) == code
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1].startswith("xrayjax train: ")
        assert path.read_bytes() == old and not _partials(tmp_path)
    monkeypatch.setattr(np, "savez_compressed", real_savez)
    assert main(args) == 0
    capsys.readouterr()
    assert float(load(path).codebook[0, 0]) == 0.75 and not _partials(tmp_path)


def _fake_views(monkeypatch, fail_at=None):
    """`simulate` with a stand-in renderer (constant images; an interrupt at view
    `fail_at`) and bag."""
    calls = []

    def render(scene, rig, gamma, key, quantize=False):
        calls.append(float(gamma))
        if fail_at is not None and len(calls) == fail_at:
            raise KeyboardInterrupt
        return jnp.full(rig.image_shape, 100 + len(calls), jnp.uint8)

    monkeypatch.setattr(xrayjax.sim, "render", render)
    monkeypatch.setattr(xrayjax.sim, "make_bag", lambda *a, **k: None)
    monkeypatch.setattr(
        xrayjax.sim, "threat_box", lambda scene, rig, gamma: jnp.asarray([1.0, 2, 30, 40])
    )
    return calls


def test_simulate_interrupted_series_is_refused_then_overwritten(tmp_path, capsys, monkeypatch):
    out = tmp_path / "Baggages"
    args = ["simulate", "--views", "4", "--binning", "16", "--out", str(out), "--series", "B9005"]
    _fake_views(monkeypatch, fail_at=3)
    assert main(args) == 130
    capsys.readouterr()
    folder = out / "B9005"
    # Two views written, the series marked incomplete, no ground truth or projections yet.
    assert sorted(p.name for p in folder.iterdir()) == [
        "B9005_0001.png",
        "B9005_0002.png",
        SERIES_INCOMPLETE,
    ]
    with pytest.raises(IncompleteSeriesError, match="incomplete"):
        GDXray(tmp_path).image_numbers("B9005")
    assert main(args) == 2  # not without --overwrite
    assert "an incomplete series written by xrayjax; pass --overwrite" in capsys.readouterr().err
    calls = _fake_views(monkeypatch)
    assert main([*args, "--overwrite", "--threat", "none", "--views", "2"]) == 0
    capsys.readouterr()
    assert len(calls) == 2
    # Only the second run's files: no old image, no ground truth (no threat), complete.
    assert sorted(p.name for p in folder.iterdir()) == [
        "B9005_0001.png",
        "B9005_0002.png",
        "projections.npz",
        SERIES_RECORD,
    ]
    data = GDXray(tmp_path)
    assert data.image_numbers("B9005") == [1, 2]
    assert data.projections("B9005").shape == (2, 3, 4)
    np.testing.assert_array_equal(data.load_image("B9005", 2), np.full((138, 168), 102))
    record = json.loads((folder / SERIES_RECORD).read_text())
    assert record["images"] == [1, 2] and record["settings"]["threat"] == "none"


def _fake_fit(rms: float, n_views: int):
    """A stand-in for `calibrate_rig`'s result: a fit with RMS `rms` (success below 1 px)."""
    rig = xrayjax.calibration.StageRig(
        f=1000.0, u0=300.0, v0=250.0, rotation=[1.5, 0.0, 0.0], translation=[0.0, 0.0, 900.0]
    )
    P = np.tile(np.hstack([np.eye(3), np.ones((3, 1))]), (n_views, 1, 1)) * (1 + rms)
    fits = [types.SimpleNamespace(P=P[i], inlier_rms=rms, success=rms < 1) for i in range(n_views)]
    return types.SimpleNamespace(
        success=rms < 1,
        view_fits=fits,
        view=np.repeat(np.arange(n_views), 8),
        projections=P,
        angle_offsets=np.zeros(n_views),
        rig=rig,
        rig_std=rig,
        view_rms=np.full(n_views, rms),
        rms=rms,
        residuals=np.full((8 * n_views, 2), rms),
    )


def test_failed_calibration_writes_nothing_over_a_good_one(tmp_path, capsys, monkeypatch):
    out = tmp_path / "calib"
    args = ["calibrate", *map(str, MARKERS), "--target", str(TARGET), "--out", str(out)]
    fits = {"0:30": _fake_fit(0.096, len(MARKERS)), "0:-30": _fake_fit(20.4, len(MARKERS))}
    monkeypatch.setattr(
        xrayjax.calibration,
        "calibrate_rig",
        lambda images, gammas, *a, **k: fits["0:30" if gammas[1] > 0 else "0:-30"],
    )
    assert main([*args, "--gammas", "0:30"]) == 0
    capsys.readouterr()
    good = _snapshot(out)
    assert sorted(good) == ["projections.json", "projections.npz", "report.md", "residuals.png"]
    with np.load(out / "projections.npz") as archive:
        assert bool(archive["success"]) and float(archive["rig_rms_px"]) == pytest.approx(0.096)
        assert json.loads(str(archive["settings"]))["gammas"] == "0:30"
    report = json.loads((out / "projections.json").read_text())
    assert report["success"] and report["settings"]["max_rms"] == 1.0
    # The failed run: exit 1, the good files untouched, its diagnosis beside them.
    assert main([*args, "--gammas", "0:-30"]) == 1
    assert "left as they were" in capsys.readouterr().out
    after = _snapshot(out)
    assert {k: after[k] for k in good} == good
    assert sorted(set(after) - set(good)) == [
        "failed_projections.json",
        "failed_report.md",
        "failed_residuals.png",
    ]
    failed = json.loads((out / "failed_projections.json").read_text())
    assert failed["success"] is False and failed["rig_rms_px"] == pytest.approx(20.4)
    assert "FAILED" in (out / "failed_report.md").read_text()
    # A later success removes the stale diagnosis.
    assert main([*args, "--gammas", "0:30"]) == 0
    assert sorted(_snapshot(out)) == sorted(good) and not _partials(tmp_path)
