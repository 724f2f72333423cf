"""The paper's inspection loop (Fig. 2) on scripted detections: C_max, D_max, the GP stop,
no position twice, the strategies' rotations, nearest-position rounding, and the tracking
by the epipolar (eq. 5) and trifocal (eq. 6) constraints at their tolerances."""

import numpy as np
import pytest

from xrayjax import active

GRID = np.arange(0.0, 360.0, 2.0)  # the paper's 180 positions, 2 degrees apart
X0 = np.array([20.0, -10.0, 60.0])  # the threat's centre of mass (object frame, mm)
POLICY = {
    "DE1": (-30.0, 30.0, -60.0, 60.0),
    "D1": (60.0, -60.0, 30.0, -30.0),
    "DE2": (30.0, -30.0, 60.0, -60.0),
    "D2": (-60.0, 60.0, -30.0, 30.0),
    "ND": (60.0, -60.0, 30.0, -30.0),
}


def projection(gamma_deg: float) -> np.ndarray:
    """`K [R | t]` of a stage view: the object turns by gamma about its Z axis, which the
    camera sees along its image columns, 850 mm from the source."""
    g = np.deg2rad(gamma_deg)
    c, s = np.cos(g), np.sin(g)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    v = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    k = np.array([[4000.0, 0.0, 1344.0], [0.0, 4000.0, 1104.0], [0.0, 0.0, 1.0]])
    return k @ np.c_[v @ rz, [0.0, 0.0, 850.0]]


def project(P: np.ndarray, X: np.ndarray) -> np.ndarray:
    x = P @ np.r_[X, 1.0]
    return x[:2] / x[2]


def camera_centre(P: np.ndarray) -> np.ndarray:
    c = np.linalg.svd(P)[2][-1]
    return c[:3] / c[3]


def line_direction(P_from: np.ndarray, P_to: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Unit direction in view `P_to` of the epipolar line of X's image in view `P_from`:
    the image of X's ray in `P_from`, from two of its points (no fundamental matrix)."""
    ray = X - camera_centre(P_from)
    u = project(P_to, X + 100.0 * ray / np.linalg.norm(ray)) - project(P_to, X)
    return u / np.linalg.norm(u)


def perpendicular(u: np.ndarray) -> np.ndarray:
    return np.array([-u[1], u[0]])


def truth(gamma_deg: float) -> np.ndarray:
    return project(projection(gamma_deg), X0)


def detections(gamma_deg: float, *candidates) -> active.ViewDetections:
    """A view with candidates `(centre, score, state)`, boxes 40 x 30 about the centres."""
    centers = np.array([c for c, _, _ in candidates], float).reshape(-1, 2)
    boxes = np.concatenate([centers - [20.0, 15.0], centers + [20.0, 15.0]], axis=1)
    return active.ViewDetections(
        P=projection(gamma_deg),
        boxes=boxes,
        scores=np.array([s for _, s, _ in candidates], float),
        centers=centers,
        states=tuple(st for _, _, st in candidates),
    )


class Scripted:
    """A recorded sequence: `script(i, gamma_deg) -> candidates` of position i; counts the
    calls (each view is observed once)."""

    def __init__(self, script, positions=GRID):
        self.script, self.positions, self.calls = script, positions, []

    def __call__(self, i):
        self.calls.append(i)
        g = float(self.positions[i])
        return detections(g, *self.script(i, g))


def run(script, start=0, policy=POLICY, positions=GRID, seed=0, **config):
    observe = Scripted(script, positions)
    result = active.paper_inspect(
        positions,
        observe,
        start,
        policy,
        active.PaperLoopConfig(**config),
        np.random.default_rng(seed),
    )
    assert observe.calls == [s.index for s in result.steps], "each view observed once"
    return result


def always(state, score=2.0):
    return lambda i, g: [(truth(g), score, state)]


def never(i, g):
    return []


def check_moves(result, positions=GRID):
    """Each move went to the recorded position nearest to the commanded rotation (C, and D
    with nd_move "policy"), or to the drawn one (D with nd_move "new"), never seen before."""
    indices = [s.index for s in result.steps]
    assert len(set(indices)) == len(indices), "a position was taken twice"
    for a, b in zip(result.steps[:-1], result.steps[1:], strict=True):
        assert a.move in ("C", "D") and a.action_deg is not None
        gap = abs((positions - (a.gamma_deg + a.action_deg) + 180.0) % 360.0 - 180.0)
        assert gap[b.index] == pytest.approx(gap.min(), abs=1e-9)
    assert result.steps[-1].move is None and result.steps[-1].action_deg is None


# --- the stops of Fig. 2 ---


@pytest.mark.parametrize("strategy", ["q", "random"])
@pytest.mark.parametrize("validate", [False, True])
def test_c_max(strategy, validate):
    result = run(always("D1"), start=10, strategy=strategy, validate=validate)
    assert result.n_views == 1 + 4 and result.stop == "c_max"
    assert [s.move for s in result.steps] == ["C"] * 4 + [None]
    assert all(s.state == "D1" and s.tracked == 0 for s in result.steps)
    if strategy == "q":
        assert [s.action_deg for s in result.steps[:-1]] == [60.0] * 4
        assert [s.gamma_deg for s in result.steps] == [20.0, 80.0, 140.0, 200.0, 260.0]
    check_moves(result)
    # The true object is tracked (and confirmed with G) in every view: the final detection is
    # the last view's.
    assert result.final_step == 4 and result.threat
    np.testing.assert_allclose(result.final_box, result.steps[4].boxes[0])
    if validate:
        assert not any(s.dropped.any() for s in result.steps)
        np.testing.assert_allclose(
            np.concatenate([s.d0[:1] for s in result.steps[1:]]), 0, atol=1e-6
        )
        np.testing.assert_allclose(
            np.concatenate([s.d1[:1] for s in result.steps[2:]]), 0, atol=1e-6
        )


@pytest.mark.parametrize("strategy", ["q", "random"])
@pytest.mark.parametrize("nd_move", ["new", "spread", "policy"])
def test_d_max(strategy, nd_move):
    result = run(never, start=7, strategy=strategy, nd_move=nd_move, validate=True)
    assert result.n_views == 1 + 3 and result.stop == "d_max"
    assert [s.move for s in result.steps] == ["D"] * 3 + [None]
    assert all(s.state == "ND" and s.tracked == -1 for s in result.steps)
    assert result.final_step is None and result.final_box is None and not result.threat
    check_moves(result)
    actions = [s.action_deg for s in result.steps[:-1]]
    if nd_move == "policy" and strategy == "q":
        assert actions == [60.0] * 3
    elif nd_move == "policy":
        assert set(actions) <= set(active.PaperLoopConfig().random_rotations)


def brute_spread(positions, seen, current):
    """The spread rule by enumeration, in plain Python: every unseen position's smallest
    distance modulo 180 degrees to a seen one; the largest wins, then the smaller turn, then
    the positive turn, then the lower index."""
    best = None
    for i, g in enumerate(positions):
        if i in seen:
            continue
        gap = min(min(abs(g - positions[s]) % 180, 180 - abs(g - positions[s]) % 180) for s in seen)
        turn = (g - positions[current] + 180) % 360 - 180
        key = (-round(gap, 9), round(abs(turn), 9), turn < 0, i)
        best = key if best is None or key < best else best
    return None if best is None else best[-1]


def test_spread_position_closed_forms():
    # One view seen: a quarter turn (positive first); then the quarter between them.
    assert GRID[active.spread_position(GRID, [10], 10)] == 110.0
    quarter = np.arange(0.0, 360.0, 45.0)
    assert quarter[active.spread_position(quarter, [0], 0)] == 90.0
    assert quarter[active.spread_position(quarter, [0, 2], 2)] == 135.0
    # Seen 0, 90, 135: the largest gap modulo 180 is (0, 90): 45, reached by a -45 turn from
    # 90... but the current view is 135, so 45 (a -90 turn) and 225 (+90) tie; positive wins.
    assert quarter[active.spread_position(quarter, [0, 2, 3], 3)] == 225.0
    assert active.spread_position(quarter, range(8), 0) is None


def test_spread_position_matches_enumeration():
    rng = np.random.default_rng(3)
    for _ in range(200):
        n = int(rng.integers(2, 40))
        positions = np.sort(rng.choice(np.arange(0.0, 360.0, 2.0), n, replace=False))
        seen = set(rng.choice(n, int(rng.integers(1, n)), replace=False).tolist())
        current = int(rng.choice(sorted(seen)))
        assert active.spread_position(positions, seen, current) == brute_spread(
            positions, seen, current
        )


def test_d_moves_spread_over_the_half_turn():
    result = run(never, start=5, nd_move="spread", d_max=3)
    # 10 -> 100, a quarter turn. From 100, 56 and 144 are both 44 from a seen view (modulo
    # 180), and +44 wins over -44. Then the gap (10, 100) is the widest: 54, 56, 234 and 236
    # are 44 from its ends, and 56 (-88) is the smallest turn from 144.
    assert [s.gamma_deg for s in result.steps] == [10.0, 100.0, 144.0, 56.0]
    assert [s.action_deg for s in result.steps[:-1]] == [90.0, 44.0, -88.0]


def test_d_move_new_draws_uniformly_among_unseen_positions():
    positions = np.arange(0.0, 360.0, 90.0)
    firsts = [run(never, positions=positions, seed=s, d_max=1).steps[1].index for s in range(240)]
    counts = np.bincount(firsts, minlength=4)
    assert counts[0] == 0 and np.all(np.abs(counts[1:] - 240 / 3) < 30), counts


def test_gp_stop():
    states = {0: "D1", 30: "GP", 60: "GP"}  # +60 deg from 0 reaches a good pose
    result = run(lambda i, g: [(truth(g), 1.0, states.get(i, "DE1"))], start=0)
    assert result.stop == "GP" and result.n_views == 2
    assert [s.state for s in result.steps] == ["D1", "GP"]
    assert result.final_step == 1 and result.final_score == 1.0
    first = run(always("GP"), start=5)
    assert first.stop == "GP" and first.n_views == 1 and first.final_step == 0


def test_a_no_pose_detection_is_a_detection():
    # ND = detected, no pose accepted: a C move with policy["ND"], not a D move.
    result = run(always("ND"), start=0, c_max=1)
    assert [s.move for s in result.steps] == ["C", None] and result.stop == "c_max"
    assert result.steps[0].action_deg == POLICY["ND"][0]
    assert result.final_step == 1


def test_no_position_twice_over_random_runs():
    positions = np.arange(0.0, 360.0, 30.0)
    states = ("D1", "D2", "DE1", "DE2", "ND", "GP")
    stops = set()
    for seed in range(200):
        table = np.random.default_rng(seed).integers(0, 8, size=positions.size)

        def script(i, g, table=table):
            return [] if table[i] >= 6 else [(truth(g), 1.0, states[table[i]])]

        result = run(
            script,
            start=seed % positions.size,
            positions=positions,
            seed=seed,
            strategy=("q", "random")[seed % 2],
            nd_move=("new", "policy")[(seed // 2) % 2],
            c_max=20,
            d_max=20,
        )
        check_moves(result, positions)
        stops.add(result.stop)
    assert stops == {"GP", "no_new_position"}


@pytest.mark.parametrize("nd_move", ["new", "policy"])
def test_random_strategy_only_uses_its_rotations(nd_move):
    rotations = (-60.0, -30.0, 30.0, 60.0)
    used = set()
    for seed in range(20):
        rng = np.random.default_rng(100 + seed)
        table = rng.integers(0, 3, size=GRID.size)

        def script(i, g, table=table):
            return [] if table[i] == 2 else [(truth(g), 1.0, ("D1", "DE2")[table[i]])]

        result = run(script, start=seed, seed=seed, strategy="random", nd_move=nd_move, d_max=10)
        check_moves(result)
        for s in result.steps[:-1]:
            if s.move == "C" or nd_move == "policy":
                assert s.action_deg in rotations
                used.add(s.action_deg)
    assert used == set(rotations), "the rotations are drawn in a random order"


def test_q_follows_the_policy_and_falls_back():
    positions = np.arange(0.0, 360.0, 30.0)
    states = {0: "D1", 2: "D2", 3: "GP"}
    policy = {"D1": (60.0,), "D2": (-60.0, 30.0)}  # -60 from 60 returns to 0: seen
    result = run(
        lambda i, g: [(truth(g), 1.0, states[i])], start=0, positions=positions, policy=policy
    )
    assert [s.index for s in result.steps] == [0, 2, 3]
    assert [s.action_deg for s in result.steps] == [60.0, 30.0, None]
    assert result.stop == "GP"
    # No rotation of the state leads to an unseen position: the loop stops.
    stuck = run(
        lambda i, g: [(truth(g), 1.0, states[i])],
        positions=positions,
        policy={"D1": (60.0,), "D2": (-60.0,)},
    )
    assert stuck.stop == "no_new_position" and stuck.n_views == 2 and stuck.final_step == 1


ODD = np.arange(1.0, 360.0, 2.0)


@pytest.mark.parametrize(
    "positions, start, rotation, expected",
    [
        (GRID, 0, 29.4, 30.0),
        (GRID, 0, 30.6, 30.0),
        (GRID, 0, 31.0, 30.0),  # tie between 30 and 32: the one nearer the current angle
        (GRID, 0, -31.0, 330.0),
        (GRID, 179, 2.6, 0.0),  # 358 + 2.6 = 0.6 modulo 360
        (GRID, 179, 3.0, 0.0),  # 1: a tie between 0 and 2
        (ODD, 0, 30.0, 31.0),  # the grid offset by one degree
        (ODD, 0, 29.0, 29.0),  # 30: a tie between 29 and 31
        (ODD, 0, -2.0, 359.0),
        (np.array([0.0, 10.0, 100.0, 200.0]), 0, 150.0, 100.0),
    ],
)
def test_nearest_position(positions, start, rotation, expected):
    result = run(
        lambda i, g: [(truth(g), 1.0, "D1" if i == start else "GP")],
        start=start,
        positions=positions,
        policy={"D1": (rotation,)},
    )
    assert result.steps[1].gamma_deg == expected and result.steps[0].action_deg == rotation


# --- G: the epipolar and trifocal constraints ---


@pytest.mark.parametrize("delta", [-1e-6, 1e-6])
def test_g_epipolar_tolerance(delta):
    eps0 = 10.0
    P0, P60 = projection(0.0), projection(60.0)
    # Off the epipolar line of the object's centre in view 0 by eps0 + delta.
    off = truth(60.0) + (eps0 + delta) * perpendicular(line_direction(P0, P60, X0))

    def script(i, g):
        return [(truth(g), 1.0, "D1")] if i == 0 else [(off, 1.0, "GP")] if i == 30 else []

    result = run(script, validate=True, eps0=eps0)
    assert [s.index for s in result.steps] == [0, 30] and result.stop == "GP"
    np.testing.assert_allclose(result.steps[1].d0, [eps0 + delta], rtol=0, atol=1e-8)
    assert [s.tracked for s in result.steps] == [0, 0]
    if delta < 0:  # confirmed
        assert result.final_step == 1 and not any(s.dropped.any() for s in result.steps)
    else:
        # View 0's detection is a false alarm; view 1's starts a track that is never
        # confirmed, with two views holding detections: no detection.
        assert result.final_step is None
        assert [s.dropped.tolist() for s in result.steps] == [[True], [True]]
    # Without G the view in GP ends the inspection with its detection.
    loose = run(script)
    assert loose.final_step == 1 and np.isnan(loose.steps[1].d0).all()


@pytest.mark.parametrize("delta", [-1e-6, 1e-6])
def test_g_trifocal_tolerance(delta):
    eps1 = 20.0
    P60, P120 = projection(60.0), projection(120.0)
    # On the epipolar line of the last entry (view 60) in view 120, eps1 + delta from the
    # object's centre, the transfer of the first two entries.
    off = truth(120.0) + (eps1 + delta) * line_direction(P60, P120, X0)

    def script(i, g):
        if i in (0, 30):
            return [(truth(g), 1.0, "D1")]
        return [(off, 1.0, "GP")] if i == 60 else []

    result = run(script, validate=True, eps1=eps1)
    third = result.steps[2]
    assert third.index == 60
    np.testing.assert_allclose(third.d0, [0.0], atol=1e-8)
    np.testing.assert_allclose(third.d1, [eps1 + delta], rtol=0, atol=1e-8)
    if delta < 0:
        assert result.stop == "GP" and result.final_step == 2 and third.tracked == 0
    else:
        # Dropped: the view counts as no detection (D moves), the track stays confirmed.
        assert third.dropped.tolist() == [True] and third.tracked == -1
        assert third.state == "ND" and third.move == "D"
        assert result.stop == "d_max" and result.n_views == 3 + 3
        assert result.final_step == 1 and result.final_score == 1.0


def test_g_chooses_the_tracked_candidate():
    P0, P60, P120 = projection(0.0), projection(60.0), projection(120.0)
    # View 60: a stronger false alarm 40 px off the epipolar line; view 120: a stronger one
    # on the epipolar line of the last entry but 50 px from the trifocal transfer.
    off_line = truth(60.0) + 40.0 * perpendicular(line_direction(P0, P60, X0))
    on_line = truth(120.0) + 50.0 * line_direction(P60, P120, X0)
    candidates = {
        0: [(truth(0.0), 1.0, "D1")],
        30: [(off_line, 3.0, "GP"), (truth(60.0), 1.0, "D1")],
        60: [(on_line, 3.0, "GP"), (truth(120.0), 1.0, "GP")],
    }
    result = run(lambda i, g: candidates.get(i, []), validate=True)
    assert [s.index for s in result.steps] == [0, 30, 60] and result.stop == "GP"
    assert [s.tracked for s in result.steps] == [0, 1, 1]
    assert [s.state for s in result.steps] == ["D1", "D1", "GP"]
    assert [s.dropped.tolist() for s in result.steps] == [[False], [True, False], [True, False]]
    assert result.final_step == 2 and result.final_score == 1.0
    np.testing.assert_allclose(result.final_box[:2], truth(120.0) - [20.0, 15.0])
    # Without G the strongest is tracked: the false alarm in GP ends the inspection.
    loose = run(lambda i, g: candidates.get(i, []))
    assert loose.n_views == 2 and loose.stop == "GP" and loose.final_score == 3.0


def test_g_final_track_unconfirmed():
    far = truth(60.0) + [300.0, 200.0]
    # Two views hold detections that do not correspond: the track ends unconfirmed.
    two = {0: [(truth(0.0), 1.0, "D1")], 30: [(far, 1.0, "D2")]}
    result = run(lambda i, g: two.get(i, []), validate=True, d_max=0)
    assert [s.index for s in result.steps] == [0, 30, 60] and result.stop == "d_max"
    assert [s.move for s in result.steps] == ["C", "C", None]
    assert [s.tracked for s in result.steps] == [0, 0, -1]
    assert result.final_step is None
    assert [s.dropped.tolist() for s in result.steps] == [[True], [True], []]
    # One view holds a detection: it stays, unconfirmed (nothing to check it against).
    one = run(lambda i, g: two.get(i, []) if i == 0 else [], validate=True, d_max=2)
    assert one.stop == "d_max" and one.n_views == 4 and one.final_step == 0
    assert not one.steps[0].dropped.any()


def test_single_strategy():
    two = lambda i, g: [(truth(g), 2.0, "D1"), (truth(g) + 100.0, 1.0, "GP")]
    for validate in (False, True):
        result = run(two, start=3, strategy="single", validate=validate, policy=None)
        assert result.n_views == 1 and result.stop == "single"
        assert result.steps[0].move is None and result.steps[0].action_deg is None
        assert result.final_step == 0 and result.final_score == 2.0
    assert run(never, strategy="single").final_step is None


def test_threshold_and_max_per_view():
    three = lambda i, g: [(truth(g), 0.5, "GP"), (truth(g) + 50, 2.0, "D1"), (truth(g), 1.0, "DE1")]
    result = run(three, threshold=0.8, c_max=0)
    step = result.steps[0]
    np.testing.assert_array_equal(step.scores, [2.0, 1.0])  # sorted strongest first
    assert step.states == ("D1", "DE1") and step.boxes.shape == (2, 4)
    np.testing.assert_allclose(step.centers[0], truth(0.0) + 50)
    assert result.stop == "c_max" and result.final_score == 2.0
    one = run(three, threshold=0.8, max_per_view=1, c_max=0).steps[0]
    assert one.states == ("D1",) and one.centers.shape == (1, 2)
    none = run(three, threshold=5.0, d_max=1)
    assert [s.move for s in none.steps] == ["D", None] and none.final_step is None


def test_replay_is_deterministic_and_summary():
    a = run(never, seed=4, strategy="random")
    b = run(never, seed=4, strategy="random")
    assert [s.index for s in a.steps] == [s.index for s in b.steps]
    text = run(always("D1"), c_max=1).summary().splitlines()
    assert len(text) == 3
    assert text[0].startswith("step 1: position 0 (0 deg), 1 candidate(s)")
    assert "tracked 0 (D1), C move +60 deg" in text[0] and text[1].endswith("stop")
    assert text[2].startswith("stop c_max: THREAT in step 2")
    assert a.summary().splitlines()[-1] == "stop d_max: no threat found"


# --- errors ---


@pytest.mark.parametrize(
    "field, value",
    [
        ("strategy", "greedy"),
        ("c_max", -1),
        ("d_max", -1),
        ("max_per_view", 0),
        ("threshold", float("nan")),
        ("eps0", 0.0),
        ("eps1", float("inf")),
        ("random_rotations", ()),
        ("random_rotations", (30.0, float("nan"))),
        ("nd_move", "arbitrary"),
    ],
)
def test_config_errors(field, value):
    with pytest.raises(ValueError, match=f"^{field}:"):
        active.PaperLoopConfig(**{field: value})


def good_view(i):
    return detections(float(GRID[i]), (truth(float(GRID[i])), 1.0, "D1"))


@pytest.mark.parametrize(
    "positions, start, match",
    [
        (np.array([0.0, np.nan]), 0, "positions_deg: expected finite"),
        (np.array([0.0, 2.0, 2.0]), 0, "positions_deg: expected strictly increasing"),
        (np.array([10.0, 0.0]), 0, "positions_deg: expected strictly increasing"),
        (np.array([0.0, 360.0]), 0, r"positions_deg: expected angles within \[0, 360\)"),
        (np.array([-2.0, 0.0]), 0, r"positions_deg: expected angles within \[0, 360\)"),
        (np.zeros((2, 2)), 0, "positions_deg: expected a non-empty"),
        (GRID, 180, "start: expected an index"),
        (GRID, -1, "start: expected an index"),
    ],
)
def test_argument_errors(positions, start, match):
    with pytest.raises(ValueError, match=match):
        active.paper_inspect(positions, good_view, start, POLICY)


def test_policy_errors():
    with pytest.raises(ValueError, match="policy: no rotations for the state 'D1'"):
        active.paper_inspect(GRID, good_view, 0, {"D2": (60.0,)})
    with pytest.raises(ValueError, match="policy: expected a mapping"):
        active.paper_inspect(GRID, good_view, 0, None)
    with pytest.raises(ValueError, match='policy: missing the state "ND"'):
        active.paper_inspect(
            GRID, good_view, 0, {"D1": (60.0,)}, active.PaperLoopConfig(nd_move="policy")
        )
    with pytest.raises(ValueError, match=r"policy\['D1'\]: expected a non-empty"):
        active.paper_inspect(GRID, good_view, 0, {"D1": ()})
    with pytest.raises(ValueError, match=r"policy\['D1'\]: expected a sequence"):
        active.paper_inspect(GRID, good_view, 0, {"D1": "60"})


def broken(**changes):
    return lambda i: good_view(i)._replace(**changes)


@pytest.mark.parametrize(
    "observe, match",
    [
        (broken(P=np.eye(3)), r"observe: view 0: expected a finite \(3, 4\) P"),
        (broken(boxes=np.zeros((1, 3))), r"observe: view 0: expected boxes of shape \(1, 4\)"),
        (broken(centers=np.zeros((2, 2))), r"expected centers of shape \(1, 2\)"),
        (broken(scores=np.ones((1, 1))), r"expected scores of shape \(K,\)"),
        (broken(states=("D1", "GP")), "expected 1 pose states"),
        (broken(states="D1"), "expected 1 pose states"),
        (broken(scores=np.array([np.nan])), "expected finite scores and centers"),
        (lambda i: (np.eye(3, 4), np.zeros((0, 4))), "observe: view 0: expected a ViewDetections"),
    ],
)
def test_observe_errors(observe, match):
    with pytest.raises(ValueError, match=match):
        active.paper_inspect(GRID, observe, 0, POLICY)
