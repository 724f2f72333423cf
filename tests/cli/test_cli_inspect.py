"""`xrayjax inspect`: the paper's protocol on a twin series written by `xrayjax simulate` (12
views 30 degrees apart), with a small model trained on crops of that series and a recipe of
the test's own; the JSON of every inspection against the loop's rules, the summary's counts
against a recount from the JSON and ground_truth.txt, and the error paths."""

import json
import shutil

import cv2
import numpy as np
import pytest

from xrayjax import pipelines
from xrayjax.cli import main
from xrayjax.data import read_ground_truth, read_image
from xrayjax.detection import TrainConfig, save, train_aism
from xrayjax.evaluation import iou

N_VIEWS, STEP_DEG = 12, 30.0
# Five reference poses (alpha 180, beta 0, the paper's five gammas: one per state) keep the
# twin renders of eq. 1 few.
FEW_REFERENCES = ["--reference-alphas", "180", "--reference-betas", "0"]
SETTINGS = {
    "plain": {"score_threshold": 0.5, "pose_max_distance": float("inf")},
    "G": {
        "score_threshold": 0.5,
        "pose_max_distance": float("inf"),
        "eps0": 20.0,
        "eps1": 40.0,
        "center": "box",
    },
}
ROWS = ("single view", "Q-active", "R-active", "Q-active + G", "R-active + G")


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    """A twin series (handgun), a model trained on four of its ground-truth crops, a recipe."""
    root = tmp_path_factory.mktemp("inspect")
    simulate = ["simulate", "--threat", "handgun", "--views", str(N_VIEWS)]
    simulate += ["--step-deg", str(STEP_DEG), "--binning", "8", "--seed", "5"]
    assert main([*simulate, "--series", "B9002", "--out", str(root / "Baggages")]) == 0
    series = root / "Baggages" / "B9002"
    truth = read_ground_truth(series / "ground_truth.txt")
    crops = []
    for k in (1, 4, 7, 10):
        x1, y1, x2, y2 = np.round(truth[k][0]).astype(int)
        crops.append(read_image(series / f"B9002_{k:04d}.png")[y1 : y2 + 1, x1 : x2 + 1])
    config = TrainConfig(object_size=None, rotations=(0.0,), flip=False, codebook_size=80)
    model = root / "model.npz"
    save(model, train_aism(crops, config))
    recipe = root / "recipe.toml"
    pipelines.write_recipe(recipe, {"handgun": SETTINGS}, "the test's own settings")
    args = [str(series), "--model", str(model), "--recipe", str(recipe), *FEW_REFERENCES]
    return {"root": root, "series": series, "truth": truth, "args": args}


def _summary_rows(text):
    """The summary table's rows: label -> cells."""
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| ") and cells[0] in ROWS:
            rows[cells[0]] = cells[1:]
    return rows


@pytest.mark.slow
def test_every_start_replayed_and_counted(case, capsys, tmp_path):
    out = tmp_path / "out"
    assert main(["inspect", *case["args"], "--out", str(out), "--seed", "3"]) == 0
    printed = capsys.readouterr().out
    summary = (out / "summary.md").read_text()
    assert summary.strip() in printed  # the summary goes to stdout too
    report = json.loads((out / "inspect.json").read_text())
    figure = cv2.imread(str(out / "fig11.png"))
    assert figure is not None and figure.shape[0] > 100

    numbers = list(range(1, N_VIEWS + 1))
    assert report["image_numbers"] == numbers
    np.testing.assert_allclose(report["positions_deg"], STEP_DEG * np.arange(N_VIEWS), atol=1e-3)
    views = {v["image"]: v for v in report["views"]}
    assert [m["label"] for m in report["methods"]] == list(ROWS)
    rows = _summary_rows(summary)
    assert list(rows) == list(ROWS)
    truth = case["truth"]
    rotations = {-60.0, -30.0, 30.0, 60.0} | {a for r in report["policy"].values() for a in r}
    for m in report["methods"]:
        inspections = m["inspections"]
        # One inspection per start, every view a start.
        assert sorted(i["start"] for i in inspections) == numbers
        tp = {0.3: 0, 0.4: 0, 0.5: 0}
        detections = 0
        for ins in inspections:
            images = [s["image"] for s in ins["steps"]]
            assert images[0] == ins["start"] and len(set(images)) == len(images) == ins["n_views"]
            if m["strategy"] == "single":
                assert ins["n_views"] == 1 and ins["stop"] == "single"
            # Every view but the last moves on; a C move turns by a rotation of the policy
            # (Table 1's moves, best first) or, for R-active, one of Table 2's.
            for s in ins["steps"][:-1]:
                assert s["move"] in ("C", "D")
                if s["move"] == "C":
                    assert s["action_deg"] in rotations
            assert ins["steps"][-1]["move"] is None
            if ins["final_step"] is None:
                assert ins["final_box"] is None
                continue
            final = ins["steps"][ins["final_step"]]
            assert ins["final_image"] == final["image"]
            # The final box is a detection of its final view: among the step's candidates and
            # among the detections recorded once for that view.
            assert ins["final_box"] in final["boxes"]
            assert ins["final_box"] in views[final["image"]]["boxes"]
            assert ins["final_score"] >= m["score_threshold"]
            detections += 1
            a_o = float(iou(np.array(ins["final_box"]), truth[final["image"]][0]))
            assert ins["overlap"] == pytest.approx(a_o, abs=2e-3)
            for theta in tp:
                tp[theta] += a_o > theta
        cells = rows[m["label"]]
        assert cells[3] == " / ".join(str(tp[t]) for t in (0.3, 0.4, 0.5))
        assert cells[4] == str(detections) and cells[5] == str(N_VIEWS)
        assert [p["tp"] for p in m["prf"]] == [tp[0.3], tp[0.4], tp[0.5]]
        pr, re = tp[0.3] / max(detections, 1), tp[0.3] / N_VIEWS
        assert cells[0].startswith(f"{pr:.4f} / {re:.4f}")
    # The inspections move: Q-active takes more than one view from some start.
    q = next(m for m in report["methods"] if m["label"] == "Q-active")
    assert max(i["n_views"] for i in q["inspections"]) > 1
    assert sum(m["prf"][0]["tp"] for m in report["methods"]) > 0


def test_one_start_without_ground_truth(case, capsys, tmp_path):
    # The same series without its ground truth (a bag of unknown content).
    series = tmp_path / "Baggages" / "B9002"
    shutil.copytree(case["series"], series)
    (series / "ground_truth.txt").unlink()
    args = [str(series), *case["args"][1:], "--strategy", "q", "--validate"]
    out = tmp_path / "out"
    assert main(["inspect", *args, "--start", "4", "--figure-start", "4", "--out", str(out)]) == 0
    summary = (out / "summary.md").read_text()
    assert "No ground_truth.txt" in summary and "Q-active + G" in summary
    report = json.loads((out / "inspect.json").read_text())
    assert report["ground_truth"] is None
    (method,) = report["methods"]
    assert method["label"] == "Q-active + G" and method["prf"] is None
    (ins,) = method["inspections"]
    assert ins["start"] == 4 and ins["overlap"] is None
    assert (out / "fig11.png").is_file()
    capsys.readouterr()


def _error(capsys, args):
    """Runs `inspect` expecting a usage error; returns its message."""
    try:
        code = main(["inspect", *args])
    except SystemExit as stop:  # argparse
        code = stop.code
    assert code == 2
    return capsys.readouterr().err


def test_errors_name_the_argument(case, capsys, tmp_path):
    args = case["args"]
    err = _error(capsys, [str(tmp_path / "nowhere"), *args[1:]])
    assert "SEQUENCE_DIR" in err and "is not a folder" in err
    # A folder with the images but no projections.
    bare = tmp_path / "Baggages" / "B9003"
    bare.mkdir(parents=True)
    for k in (1, 2):
        shutil.copy(case["series"] / f"B9002_{k:04d}.png", bare / f"B9003_{k:04d}.png")
    err = _error(capsys, [str(bare), *args[1:]])
    assert "SEQUENCE_DIR" in err and "has no projections.npz" in err
    assert len(err.strip().splitlines()) == 1
    err = _error(capsys, [*args, "--threat", "knife"])
    assert "--threat: invalid choice: 'knife'" in err
    for bad in ("0", "first", "-2"):
        err = _error(capsys, [*args, "--start", bad])
        assert "--start: expected an image number >= 1 or 'all'" in err
    err = _error(capsys, [*args, "--start", "99"])
    assert "--start: expected the image number of one of the views (1-12) or all, got 99" in err
    err = _error(capsys, [*args, "--start", "2", "--figure-start", "3"])
    assert "--figure-start: expected an image an inspection starts from (2" in err
    err = _error(capsys, [*args, "--model", str(tmp_path / "none.npz")])
    assert "--model" in err and "does not exist" in err
    err = _error(capsys, [*args, "--recipe", str(tmp_path / "none.toml")])
    assert "--recipe: no such file" in err
    err = _error(capsys, [*args, "--recipe", "no-such-recipe"])
    assert "--recipe: no recipe named 'no-such-recipe'" in err
    partial = tmp_path / "partial.toml"
    pipelines.write_recipe(partial, {"handgun": {"plain": SETTINGS["plain"]}})
    err = _error(capsys, [*args, "--recipe", str(partial)])
    assert "--recipe" in err and "[handgun.G] lacks score_threshold" in err
    err = _error(capsys, [*args, "--threat", "razor_blade"])
    assert "--recipe" in err and "has no [razor_blade] settings" in err
