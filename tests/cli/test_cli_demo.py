"""`xrayjax demo`: the paper's Fig. 2 inspection of a live twin bag, its detector trained and
its reference poses rendered once, then read from the model cache."""

import re

import numpy as np
import pytest

from xrayjax import active, detection, pipelines
from xrayjax.cli import main

DEMO = ["demo", "--quick", "--start", "60"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """The xrayjax cache of these tests ($XRAYJAX_CACHE)."""
    return tmp_path_factory.mktemp("demo-cache")


def _must_not_train(*args, **kwargs):
    raise AssertionError("the detector was trained")


def _printed_table(text: str) -> np.ndarray:
    """The Q matrix the demo prints (rows and columns in PAPER_STATES order; '-' is 0)."""
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] in active.PAPER_STATES and len(cells) == 7:
            rows[cells[0]] = [0.0 if c == "-" else float(c) for c in cells[1:]]
    return np.array([rows[s] for s in active.PAPER_STATES])


def test_demo_command(cache, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XRAYJAX_CACHE", str(cache))
    out = tmp_path / "demo.png"
    code = main([*DEMO, "--out", str(out)])
    captured = capsys.readouterr()
    text = captured.out
    assert code == 0 and out.is_file() and out.stat().st_size > 10_000
    # Table 1 and Table 2 as the paper prints them (PAPER_TABLE1 holds the printed values).
    header = next(line for line in text.splitlines() if line.startswith("| s \\ s'"))
    assert header.split("|")[2:-1] == [f" {s} " for s in active.PAPER_STATES]
    np.testing.assert_array_equal(_printed_table(text), np.asarray(active.PAPER_TABLE1))
    assert "DE1 -> D1 (-30 deg)" in text and "DE2 -> D2 (+30 deg)" in text
    # The stage positions are 2 degrees apart: 60 degrees is position 30.
    assert "from position 30 (60 deg): Q-active + G" in text
    steps = re.findall(r"^step (\d+): position (\d+) \((\d+) deg\)", text, flags=re.M)
    assert steps and steps[0] == ("1", "30", "60")
    assert [int(s[0]) for s in steps] == list(range(1, len(steps) + 1))
    positions = [int(s[1]) for s in steps]
    assert len(set(positions)) == len(positions)  # never a position twice
    assert all(int(g) == 2 * int(p) for _, p, g in steps)
    assert re.search(r"^stop (GP|c_max|d_max|no_new_position): ", text, flags=re.M)
    assert "ground truth: " in text
    assert "handgun alone" in captured.err and "kept in" in captured.err
    assert "paper reference poses: 10 renders" in captured.err
    assert "view 30 at 60 deg: rendered and detected" in captured.err
    assert len(list(cache.glob("models/twin-handgun-quick-*.paper-references.npz"))) == 1


@pytest.mark.slow
def test_family_demo_inspects_the_member_of_the_bag_seed(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XRAYJAX_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "demo.png"
    code = main([*DEMO, "--family", "--seed", "21001", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0 and out.is_file()
    assert "inspecting bag 21001 (handgun, its family member) from position 30" in captured.out
    assert "settings of twin-paper-protocol-family.toml" in captured.out
    assert "ground truth: " in captured.out
    # the quick family recipe: 3 members at 3 poses; references of 1 member at 10 poses
    assert "handgun alone" in captured.err and "paper reference poses: 10 renders" in captured.err
    assert len(list((tmp_path / "cache").glob("models/twin-handgun-quick-*.npz"))) == 2


def test_second_demo_reads_the_cache_and_retrain_trains(cache, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XRAYJAX_CACHE", str(cache))
    if not list(cache.glob("models/twin-handgun-quick-*.paper-references.npz")):
        assert main([*DEMO, "--out", str(tmp_path / "first.png")]) == 0
    capsys.readouterr()
    monkeypatch.setattr(detection, "train_aism", _must_not_train)
    assert main([*DEMO, "--out", str(tmp_path / "again.png")]) == 0
    captured = capsys.readouterr()
    assert captured.err.count("from the cache") == 2  # the model and the reference poses
    assert "paper reference poses:" not in captured.err
    assert "from position 30 (60 deg)" in captured.out
    (references,) = cache.glob("models/twin-handgun-quick-*.paper-references.npz")
    model_path = str(references).removesuffix(".paper-references.npz") + ".npz"
    model, calls = detection.load(model_path), []

    def counted(*args, **kwargs):
        calls.append(1)
        return model

    monkeypatch.setattr(detection, "train_aism", counted)
    assert main([*DEMO, "--retrain", "--out", str(tmp_path / "retrained.png")]) == 0
    err = capsys.readouterr().err
    assert calls == [1] and "kept in" in err and "paper reference poses: 10 renders" in err


def test_live_bag_is_the_recorded_sequence(cache, monkeypatch):
    """The demo's live bag sees what the recorded protocol records: the same detections,
    poses and centres per view (4 views, 90 degrees apart), and an inspection on it equals
    the one replayed on the recorded sequence with the same generator."""
    monkeypatch.setenv("XRAYJAX_CACHE", str(cache))
    monkeypatch.setattr(detection, "train_aism", _must_not_train)
    system = pipelines.paper_twin_system("handgun", quick=True, cache=True)
    live = pipelines.LiveTwinBag(system, 2101, "handgun", n_views=4, step_deg=90.0)
    recorded = pipelines.twin_bag_sequence(
        system.model,
        system.references,
        2101,
        "handgun",
        system.detect_config,
        system.rig,
        n_views=4,
        step_deg=90.0,
        progress=False,
    )
    np.testing.assert_array_equal(live.P, recorded.P)
    for i in range(4):
        a, b = live.record(i), recorded.views[i]
        np.testing.assert_allclose(a.boxes, b.boxes)
        np.testing.assert_allclose(a.scores, b.scores)
        assert a.states == b.states
        np.testing.assert_allclose(a.distances, b.distances)
        for c in pipelines.CENTERS:
            np.testing.assert_allclose(a.centers[c], b.centers[c])
        np.testing.assert_allclose(live.truth(i), recorded.truth[i])
        assert live.true_state(i) == recorded.true_states[i]
    for strategy, validate in [("q", True), ("random", False)]:
        method = system.method(strategy, validate)
        (row,) = pipelines.replay(
            [recorded], method, system.policy, [[1]], progress=False
        ).inspections
        ours = live.inspect(1, method, np.random.default_rng([0, 0, 1]))
        assert [s.index for s in ours.steps] == [s.index for s in row[0].steps]
        assert ours.stop == row[0].stop and ours.final_step == row[0].final_step


def _fails(argv, message, capsys):
    """The command exits with status 2 and one line on standard error matching `message`."""
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(message, err), err


def test_demo_names_a_bad_recipe(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('kind = "handgun"\n')
    _fails([*DEMO, "--recipe", str(bad)], r"--recipe: bad\.toml: missing train_poses", capsys)
    _fails([*DEMO, "--recipe", "nothing"], "--recipe: no recipe named 'nothing'", capsys)
    _fails(
        [*DEMO, "--protocol", str(bad)],
        r"--protocol: .*bad\.toml has no \[handgun\] settings",
        capsys,
    )


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--step", "7"], "--step: expected a divisor of 360 degrees, got 7"),
        (["--out", "no/such/folder/demo.png"], "--out: the folder 'no/such/folder' does not"),
        (["--out", "demo.jpg"], r"--out: expected a \.png file"),
    ],
)
def test_demo_checks_its_arguments_before_any_work(flags, message, monkeypatch, capsys):
    monkeypatch.setattr(detection, "train_aism", _must_not_train)
    _fails([*DEMO, *flags], message, capsys)


def test_demo_names_a_missing_family_recipe(monkeypatch, capsys):
    found = pipelines.recipe_path

    def without_the_razor_family(recipe):
        if recipe == "twin-razor_blade-family":
            raise ValueError(f"recipe: no recipe named {recipe!r}")
        return found(recipe)

    monkeypatch.setattr(pipelines, "recipe_path", without_the_razor_family)
    monkeypatch.setattr(detection, "train_aism", _must_not_train)
    _fails(
        [*DEMO, "--family", "--threat", "razor_blade"],
        r"--family: no family detector recipe for the razor_blade \(twin-razor_blade-family",
        capsys,
    )


@pytest.mark.parametrize("flags", [["--seed", "-1"], ["--start", "nan"], ["--step", "0"]])
def test_demo_rejects_bad_numbers(flags, capsys):
    with pytest.raises(SystemExit) as raised:
        main([*DEMO, *flags])
    assert raised.value.code == 2 and flags[0] in capsys.readouterr().err
