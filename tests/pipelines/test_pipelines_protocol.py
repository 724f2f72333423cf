"""The recorded-sequence protocol: cached sequences, replay, scoring (eq. 7, eq. 8) and the
bootstrap, on scripted sequences whose outcomes are known by construction."""

import numpy as np
import pytest
from scripted_sequences import EMPTY, POSITIONS, PS, TRUTH, N, sequence, view

from xrayjax import active, pipelines

POLICY = {"DE1": [-30.0], "D1": [60.0], "DE2": [30.0], "D2": [-60.0], "ND": [60.0]}


def method(strategy="q", validate=False, **kw):
    return pipelines.Method("m", active.PaperLoopConfig(strategy=strategy, validate=validate, **kw))


def test_all_good_pose_true_detections_score_one():
    seq = sequence([view([TRUTH[0]], [5.0], ["GP"])] * N)
    r = pipelines.replay([seq], method(), POLICY, progress=False)
    o = pipelines.outcomes([seq], r)
    p = pipelines.prf(o, 0.3)
    assert (p["tp"], p["fp"], p["n_p"]) == (N, 0, N)
    assert p["pr"] == p["re"] == p["f1"] == 1.0
    assert np.all(o.views[o.valid] == 1)


def test_scoring_counts_against_hand_count():
    # Views alternate: a true GP detection (even), a GP false alarm far from the truth (odd).
    far = [400.0, 300.0, 450.0, 380.0]
    views = [view([TRUTH[0]] if i % 2 == 0 else [far], [5.0], ["GP"]) for i in range(N)]
    seq = sequence(views)
    free = sequence([view([far], [5.0], ["GP"])] * 6 + [EMPTY] * (N - 6), truth=None, name="free")
    r = pipelines.replay([seq, free], method(), POLICY, progress=False)
    p = pipelines.prf(pipelines.outcomes([seq, free], r), 0.3)
    assert (p["tp"], p["fp"], p["n_p"]) == (N // 2, N // 2, N)
    assert p["pr"] == pytest.approx(0.5) and p["re"] == pytest.approx(0.5)
    # The threat-free bag: starts 0-5 stop on their false alarm; the others move at most
    # D_max = 3 times to new positions drawn at random and may meet one.
    fa = p["false_alarms"]
    assert 6 / N <= fa <= 1.0


def test_overlap_threshold_of_eq7():
    # a_o of a box shifted by half its width: (50 * 120) / (150 * 120) = 1/3.
    shifted = TRUTH[0] + np.array([50.0, 0.0, 50.0, 0.0])
    seq = sequence([view([shifted], [5.0], ["GP"])] * N)
    o = pipelines.outcomes([seq], pipelines.replay([seq], method(), POLICY, progress=False))
    np.testing.assert_allclose(o.overlap[o.valid], 1.0 / 3.0)
    assert pipelines.prf(o, 0.3)["tp"] == N
    assert pipelines.prf(o, 0.4)["tp"] == 0


def test_no_detection_is_a_miss_and_not_a_false_positive():
    seq = sequence([EMPTY] * N)
    p = pipelines.prf(
        pipelines.outcomes([seq], pipelines.replay([seq], method(), POLICY, progress=False))
    )
    assert (p["tp"], p["fp"], p["n_p"], p["re"]) == (0, 0, N, 0.0)


def test_pose_distance_cut_turns_far_poses_into_nd():
    v = view([TRUTH[0], TRUTH[0] + 300], [5.0, 4.0], ["GP", "D1"], [0.2, 0.6])
    seq = sequence([v] * N)
    assert seq.observe(0, "box", 0.5).states == ("GP", "ND")
    assert seq.observe(0, "box").states == ("GP", "D1")
    with pytest.raises(ValueError, match="center"):
        seq.observe(0, "middle")
    with pytest.raises(ValueError, match="max_distance"):
        seq.observe(0, "box", float("nan"))


def test_replay_is_reproducible_and_independent_of_the_starts_subset():
    rng = np.random.default_rng(0)
    views = [
        view([TRUTH[0]], [5.0], [rng.choice(["D1", "D2", "DE1", "GP"])])
        if rng.random() < 0.6
        else EMPTY
        for _ in range(N)
    ]
    seq = sequence(views)
    m = method("random")
    a = pipelines.replay([seq], m, POLICY, progress=False)
    b = pipelines.replay([seq], m, POLICY, starts=[[5, 7]], progress=False)
    steps = lambda ins: [s.index for s in ins.steps]
    assert steps(a.inspections[0][5]) == steps(b.inspections[0][0])
    assert steps(a.inspections[0][7]) == steps(b.inspections[0][1])


def test_bootstrap_collapses_without_variance_and_brackets_the_estimate():
    seq = sequence([view([TRUTH[0]], [5.0], ["GP"])] * N)
    o = pipelines.outcomes(
        [seq, seq], pipelines.replay([seq, seq], method(), POLICY, progress=False)
    )
    iv = pipelines.bootstrap_prf(o, 0.3, n=200)
    assert iv["pr"] == (1.0, 1.0) and iv["re"] == (1.0, 1.0)
    # Half true, half missed, in bags of different rates: the interval holds the estimate.
    views = [view([TRUTH[0]], [5.0], ["GP"]) if i < 24 else EMPTY for i in range(N)]
    other = [view([TRUTH[0]], [5.0], ["GP"]) if i < 12 else EMPTY for i in range(N)]
    seqs = [sequence(views), sequence(other)]
    o = pipelines.outcomes(seqs, pipelines.replay(seqs, method("single"), POLICY, progress=False))
    re = pipelines.prf(o)["re"]
    assert re == pytest.approx(0.5)
    lo, hi = pipelines.bootstrap_prf(o, 0.3, n=500)["re"]
    assert lo < re < hi and 0.2 < lo and hi < 0.8


def test_sequence_save_load_round_trip(tmp_path):
    v = view([TRUTH[0], TRUTH[0] + 5], [5.0, 1.5], ["GP", "DE2"], [0.1, np.inf])
    seq = pipelines.RecordedSequence(
        "bag 1", POSITIONS, PS, TRUTH, tuple(["GP"] * N), tuple([v, EMPTY] * (N // 2)), 0.25
    )
    seq.save(tmp_path / "s.npz")
    back = pipelines.RecordedSequence.load(tmp_path / "s.npz")
    assert back.name == "bag 1" and back.true_states == seq.true_states
    assert back.seconds_per_view == 0.25
    np.testing.assert_array_equal(back.P, PS)
    for a, b in zip(seq.views, back.views, strict=True):
        np.testing.assert_array_equal(a.boxes, b.boxes)
        np.testing.assert_array_equal(a.distances, b.distances)
        assert a.states == b.states
        for c in pipelines.CENTERS:
            np.testing.assert_array_equal(a.centers[c], b.centers[c])
    assert not (tmp_path / "s.npz.part").exists()


def test_attenuation_center_against_brute_force():
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (60, 80)).astype(np.uint8)
    box = np.array([10.0, 5.0, 40.0, 30.0])
    w = 255.0 - image[5:31, 10:41].astype(float)
    xs, ys = np.meshgrid(np.arange(10, 41), np.arange(5, 31))
    expected = [(w * xs).sum() / w.sum(), (w * ys).sum() / w.sum()]
    np.testing.assert_allclose(pipelines.attenuation_center(image, box), expected)
    white = np.full((60, 80), 255, np.uint8)
    np.testing.assert_allclose(pipelines.attenuation_center(white, box), [25.0, 17.5])


def test_record_sequence_checks_its_arguments():
    detect = lambda image: None
    pose = lambda d, k: ("GP", 0.0)
    with pytest.raises(ValueError, match="P: expected shape"):
        pipelines.record_sequence("s", [], [0.0, 10.0], np.zeros((1, 3, 4)), detect, pose)
    with pytest.raises(ValueError, match="truth"):
        pipelines.record_sequence(
            "s", [], [0.0], np.zeros((1, 3, 4)), detect, pose, truth=np.zeros((2, 4))
        )
    with pytest.raises(ValueError, match="center"):
        pipelines.Method("m", active.PaperLoopConfig(), center="middle")


def test_recipe_round_trip_and_errors(tmp_path):
    data = {
        "name": "r",
        "n": 3,
        "cut": float("inf"),
        "flag": True,
        "split": {"development": {"handgun": [1, 2]}},
        "handgun": {"plain": {"score_threshold": 2.5, "center": 'a "b"'}},
        "rows": {"Q-active + G": {"f1": 0.5}, "a.b": 1},
    }
    path = tmp_path / "r.toml"
    pipelines.write_recipe(path, data, "a header\nsecond line")
    back = pipelines.load_recipe(path)
    assert back["path"] == str(path)
    del back["path"]
    assert back == data
    assert path.read_text().startswith("# a header\n# second line\n")
    with pytest.raises(ValueError, match="NaN"):
        pipelines.write_recipe(path, {"x": float("nan")})
    assert pipelines.load_recipe(path)["n"] == 3  # the failed write left the file intact
    with pytest.raises(ValueError, match="no recipe named"):
        pipelines.load_recipe("no-such-recipe")
    bad = tmp_path / "bad.toml"
    bad.write_text("x = = 1")
    with pytest.raises(ValueError, match="not valid TOML"):
        pipelines.load_recipe(bad)


def test_method_from_settings_takes_each_row_its_own_settings():
    settings = {
        "plain": {"score_threshold": 2.0, "pose_max_distance": 0.5},
        "G": {
            "score_threshold": 1.0,
            "pose_max_distance": 0.7,
            "eps0": 12.0,
            "eps1": 30.0,
            "center": "keypoints",
        },
    }
    plain = pipelines.method_from_settings("Q-active", "q", False, settings)
    g = pipelines.method_from_settings("R-active + G", "random", True, settings)
    assert (plain.loop.threshold, plain.max_distance, plain.loop.validate) == (2.0, 0.5, False)
    assert (g.loop.threshold, g.max_distance, g.loop.validate) == (1.0, 0.7, True)
    assert (g.loop.eps0, g.loop.eps1, g.center, g.loop.strategy) == (
        12.0,
        30.0,
        "keypoints",
        "random",
    )
    with pytest.raises(ValueError, match="center"):
        pipelines.method_from_settings(
            "x", "q", True, {**settings, "G": {**settings["G"], "center": "x"}}
        )


def test_paper_policy_ranks_table2_first():
    policy = pipelines.paper_policy()
    assert {s: r[0] for s, r in policy.items()} == active.PAPER_TABLE2
