"""`paper_repro/aism_family.py`: its recipes' training renders (and their errors), the
calibration against a brute-force count, the scene calibration's folds, the composites
against the bag they are pasted into, and a tiny run whose tables obey the identities of
Pr / Re / F1."""

import importlib.util
import json
import pathlib

import numpy as np
import pytest

from xrayjax.data import GDXray
from xrayjax.evaluation import iou_matrix
from xrayjax.pipelines import detector_recipe

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def aism_family():
    path = ROOT / "paper_repro" / "aism_family.py"
    spec = importlib.util.spec_from_file_location("aism_family_under_test", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_recipes_read_their_training_renders(aism_family):
    twin = aism_family.twin_renders(detector_recipe("twin-family-handgun"))
    both = aism_family.twin_renders(detector_recipe("twin-family-gdxray-handgun"))
    assert not twin.gdxray_crops and both.gdxray_crops
    # the two twin models are trained on the same renders, apart from the GDXray crops
    assert {**vars(twin), "gdxray_crops": True} == vars(both)
    # no development bag holds a training member, no calibration bag is a negative
    dev_members = {aism_family.DEV_MEMBER_SEED + i for i in range(1, aism_family.DEV_BAGS + 1)}
    assert not dev_members & set(range(twin.member_seed, twin.member_seed + twin.members))
    assert not set(twin.negative_seeds) & set(twin.calibration_seeds)
    assert all(abs(g) <= 30 and abs(t) <= 30 for g, t in twin.poses)  # near face-on


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("members = 96", "members = 0", r"\[protocol\] members: expected an integer >= 1"),
        ("crop_margin = 0.1\n", "", r"\[protocol\] crop_margin: missing"),
        ("gdxray_crops = false", "gdxray_crops = 1", r"gdxray_crops: expected true or false"),
        ("poses = [[0.0, 0.0],", "poses = [[0.0],", r"poses: expected a non-empty list"),
        ("calibration_seeds = [1002, 1003, 1004]", "calibration_seeds = []", "calibration_seeds"),
    ],
)
def test_bad_training_renders_name_the_recipe_and_key(aism_family, tmp_path, old, new, message):
    text = (ROOT / "recipes" / "twin-family-handgun.toml").read_text()
    assert old in text
    path = tmp_path / "twin-family-handgun.toml"
    path.write_text(text.replace(old, new))
    with pytest.raises(ValueError, match=message) as err:
        aism_family.twin_renders(detector_recipe(path))
    assert str(err.value).startswith("recipe twin-family-handgun: [protocol] ")


def test_look_thresholds_against_a_brute_force_count(aism_family):
    rng = np.random.default_rng(4)
    found = []
    for n in (3, 0, 5, 2, 4):
        look = (np.zeros((n, 4)), rng.uniform(0, 5, n), np.ones(n, int))
        found.append([look, (np.zeros((1, 4)), np.array([float(n)]), np.ones(1, int))])
    for rate in (0.0, 0.4, 1.0, 2.5, 10.0):
        thresholds = aism_family.look_thresholds(found, rate)
        for k, t in enumerate(thresholds):
            scores = np.concatenate([f[k][1] for f in found])
            # at t at most rate false alarms per image; just below the smallest kept score more
            assert np.sum(scores >= t) <= rate * len(found) + 1e-9
            if t > 0:
                below = scores[scores < t].max()
                assert np.sum(scores >= below) > rate * len(found)


def test_scene_calibration_takes_the_next_scene_without_its_pistol(aism_family):
    names = ["A", "B", "C"]
    gts = [np.array([[0.0, 0.0, 10.0, 10.0]])] * 3
    on_pistol = np.array([[0.0, 0.0, 10.0, 10.0]])
    elsewhere = np.array([[50.0, 50.0, 60.0, 60.0]])

    def look(score_on, score_off):
        boxes = np.concatenate([on_pistol, elsewhere])
        return boxes, np.array([score_on, score_off]), np.array([5, 5])

    found = [[look(9.0, 1.0)], [look(9.0, 2.0)], [look(9.0, 3.0)]]
    t = aism_family.scene_thresholds(found, gts, names, 0.0)
    # A is calibrated on B, B on C, C on A; the detection on the pistol (9.0) never counts
    assert t["A"][0] == pytest.approx(2.0) and t["A"][0] > 2.0
    assert t["B"][0] == pytest.approx(3.0) and t["B"][0] > 3.0
    assert t["C"][0] == pytest.approx(1.0) and t["C"][0] > 1.0


def test_composites_leave_the_bag_outside_the_revolver(aism_family, gdxray_root):
    data = aism_family.gdx.load_data(GDXray(gdxray_root), small=True)
    images, boxes, ignore = aism_family.composites(data, seed=2, n=3)
    names = list(data.scenes)
    again = aism_family.composites(data, seed=2, n=3)
    for i, (image, box, pistol) in enumerate(zip(images, boxes, ignore, strict=True)):
        bag, scene_pistol = data.scenes[names[i % len(names)]]
        np.testing.assert_array_equal(pistol, np.asarray(scene_pistol, float).reshape(-1, 4))
        np.testing.assert_array_equal(image, again[0][i])  # seeded
        x1, y1, x2, y2 = box[0]
        assert 150 <= max(x2 - x1, y2 - y1) <= 231
        assert float(np.asarray(iou_matrix(box, pistol)).max()) == 0.0
        outside = np.ones(bag.shape, bool)
        outside[int(y1) : int(np.ceil(y2)), int(x1) : int(np.ceil(x2))] = False
        # the crop's flat background passes (almost) everything: the bag changes at the box
        changed = image != bag
        assert changed[outside].mean() < 0.005 and changed[~outside].mean() > 0.3
        # the revolver only darkens the bag (transmissions multiply)
        assert np.all(image.astype(int) <= bag.astype(int) + 1)
        assert image[~outside].mean() < bag[~outside].mean() - 5


def test_tiny_run_writes_tables_that_obey_their_identities(
    aism_family, gdxray_root, tmp_path, monkeypatch
):
    tiny = {
        "members": 1,
        "poses": 1,
        "negative_bags": 1,
        "calibration_bags": 1,
        "views_per_bag": 1,
        "dev_bags": 0,
        "composites": 2,
        "gdxray_crops": 2,
        "codebook_size": 40,
        "clutter_bags": 0,
    }
    monkeypatch.setattr(aism_family, "SMALL", tiny)
    out = tmp_path / "results"
    argv = ["--small", "--gdxray", str(gdxray_root), "--out", str(out)]
    assert aism_family.main(argv) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "aism_family_small.json",
        "aism_family_small.md",
    ]
    report = json.loads((out / "aism_family_small.json").read_text())
    assert "xrayjax" in report["package_versions"] and report["machine"]["platform"]
    assert report["recipes"] == {
        "twin-family-handgun": "twin-family-handgun.toml",
        "twin-family-gdxray-handgun": "twin-family-gdxray-handgun.toml",
        "gdxray-crops": "gdxray-handgun.toml",
    }
    # twin crops alone, twin crops and GDXray crops, GDXray crops alone
    assert report["n_training_crops"] == {
        "twin-family-handgun": 1,
        "twin-family-gdxray-handgun": 3,
        "gdxray-crops": 2,
    }
    text = (out / "aism_family_small.md").read_text()
    sizes = {"pistols (bag scenes)": 5, "revolver composites (seed 1)": 2}
    sizes["revolver composites (seed 2)"] = 2
    rates = {
        "twin-family-handgun": detector_recipe("twin-family-handgun").false_alarms_per_image,
        "twin-family-gdxray-handgun": detector_recipe(
            "twin-family-gdxray-handgun"
        ).false_alarms_per_image,
        "gdxray-crops": detector_recipe("gdxray-handgun").false_alarms_per_image,
    }
    for name, rec in report["models"].items():
        for calibration in ("twin_calibration", "scene_calibration"):
            # each model at its own recipe's calibration rate
            assert list(rec[calibration]) == [f"{rates[name]:g}"]
            tables = rec[calibration][f"{rates[name]:g}"]
            for kind in ("aim", "single_look"):
                assert set(tables[kind]) == set(sizes)
                for set_name, r in tables[kind].items():
                    assert f"| {set_name}: {name} ({rates[name]:g}) |" in text
                    n = sizes[set_name]
                    assert r["n_objects"] == r["n_images"] == n
                    for k in range(3):
                        tp, fp = r["true_positives"][k], r["false_positives"][k]
                        assert tp <= n and r["recall"][k] == pytest.approx(tp / n)
                        if tp + fp:
                            assert r["precision"][k] == pytest.approx(tp / (tp + fp))
                        p, q = r["precision"][k], r["recall"][k]
                        assert r["f1"][k] == pytest.approx(2 * p * q / (p + q) if p + q else 0)
                        assert r["false_alarms_per_image"][k] == pytest.approx(fp / n)
                    # a looser a_o never finds fewer
                    assert r["true_positives"] == sorted(r["true_positives"], reverse=True)
                    assert r["most_false_alarms_in_one_image"] <= r["false_positives"][0]


def test_command_line_errors(aism_family, capsys):
    with pytest.raises(SystemExit):
        aism_family.main(["--members", "0", "--split", "dev"])
    assert "--members: expected an integer >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        aism_family.main(["--members", "8"])
    assert "only with --split dev" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        aism_family.main(["--clutter-bags", "-1", "--split", "dev"])
    assert "--clutter-bags: expected an integer >= 0 with --split dev" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        aism_family.main(["--clutter-bags", "4"])
    assert "with --split test" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        aism_family.main(["--calibration-bags", "0", "--split", "dev"])
    assert "--calibration-bags: expected an integer >= 1" in capsys.readouterr().err


def test_more_calibration_bags_keep_the_recipes_first(aism_family):
    own = aism_family.models_of(False, None)[0].renders.calibration_seeds
    more = aism_family.models_of(False, None, None, len(own) + 2)[0].renders
    assert more.calibration_seeds == (*own, 64001, 64002)
    assert not set(more.calibration_seeds) & set(more.negative_seeds)
    fewer = aism_family.models_of(False, None, None, 1)[0].renders
    assert fewer.calibration_seeds == own[:1]


def test_wide_poses_add_to_the_recipes_poses(aism_family, capsys):
    own = aism_family.models_of(False, None)[0].renders.poses
    twin, both, crops_only = aism_family.models_of(False, None, wide_poses=True)
    assert twin.renders.poses == (*own, *aism_family.WIDE_POSES)
    assert both.renders.poses == twin.renders.poses
    assert len(set(twin.renders.poses)) == len(twin.renders.poses)  # no pose twice
    with pytest.raises(SystemExit):
        aism_family.main(["--wide-poses"])
    assert "--wide-poses: only with --split dev" in capsys.readouterr().err


def test_training_bags_in_clutter_are_an_override_or_a_recipe_key(aism_family, tmp_path):
    (twin, _, crops_only) = aism_family.models_of(False, None, 3)
    seeds = twin.renders.clutter_seeds
    assert seeds == (63001, 63002, 63003) and crops_only.renders.clutter_seeds == seeds
    # disjoint from the training members, the development bags and their members
    used = set(range(twin.renders.member_seed, twin.renders.member_seed + twin.renders.members))
    used |= {aism_family.DEV_BAG_SEED + i for i in range(1, aism_family.DEV_BAGS + 1)}
    used |= {aism_family.DEV_MEMBER_SEED + i for i in range(1, aism_family.DEV_BAGS + 1)}
    assert not used & set(seeds)
    assert aism_family.models_of(False, None)[0].renders.clutter_seeds == ()
    text = (ROOT / "recipes" / "twin-family-handgun.toml").read_text()
    path = tmp_path / "twin-family-handgun.toml"
    path.write_text(text.replace("crop_margin = 0.1\n", "crop_margin = 0.1\nclutter_seeds = [5]\n"))
    assert aism_family.twin_renders(detector_recipe(path)).clutter_seeds == (5,)
    path.write_text(
        text.replace("crop_margin = 0.1\n", "crop_margin = 0.1\nclutter_seeds = [-5]\n")
    )
    with pytest.raises(ValueError, match=r"\[protocol\] clutter_seeds: expected a list of seeds"):
        aism_family.twin_renders(detector_recipe(path))
