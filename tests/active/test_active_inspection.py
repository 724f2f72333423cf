"""The inspection loop on a synthetic world (twin-rig cameras, a plate whose pose state is
known at every stage angle, a detector that also fires on clutter)."""

import numpy as np
import pytest

from xrayjax import active, sim
from xrayjax.detection import pose_state

RIG = sim.Rig()
X0 = np.array([20.0, -10.0, 15.0])


def project(P, X):
    x = P @ np.r_[X, 1.0]
    return x[:2] / x[2]


def world(false_alarms: bool = True, detect_from: float = 0.3, seed: int = 0):
    """(view, detector, pose) callables and the views taken. The plate faces the source at
    gamma = 0 (visibility |cos gamma|); it is detected where its visibility exceeds
    `detect_from`; a false alarm appears at a random place in every view."""
    rng = np.random.default_rng(seed)
    taken = []

    def view(gamma_deg):
        taken.append(gamma_deg)
        return gamma_deg, np.asarray(RIG.projection(np.deg2rad(gamma_deg)))

    def detector(gamma_deg):
        P = np.asarray(RIG.projection(np.deg2rad(gamma_deg)))
        boxes, scores = [], []
        vis = abs(np.cos(np.deg2rad(gamma_deg)))
        if vis > detect_from:
            c = project(P, X0)
            boxes.append([c[0] - 30, c[1] - 20, c[0] + 30, c[1] + 20])
            scores.append(2.0)
        if false_alarms:
            c = rng.uniform([60, 60], [480, 600])
            boxes.append([c[0] - 25, c[1] - 25, c[0] + 25, c[1] + 25])
            scores.append(1.5)
        return np.asarray(boxes).reshape(-1, 4), np.asarray(scores), gamma_deg

    def pose(gamma_deg):
        g = np.deg2rad(gamma_deg)
        return pose_state(g, abs(np.cos(g))), 0.1

    return view, detector, pose, taken


@pytest.fixture(scope="module")
def diagram_and_q():
    gammas = np.deg2rad(np.arange(0.0, 360.0, 10.0))
    scans = np.asarray([[active.STATES.index(pose_state(g, abs(np.cos(g)))) for g in gammas]])
    counts = active.transition_counts(
        scans, 10.0, active.ACTIONS_DEG, len(active.STATES), unknown_state=5
    )
    diagram = active.state_diagram(counts)
    return diagram, np.asarray(diagram.learn().q)


@pytest.mark.parametrize("start", [40.0, 70.0, 130.0, 200.0, 300.0])
def test_q_strategy_reaches_a_good_pose_and_drops_false_alarms(diagram_and_q, start):
    diagram, q = diagram_and_q
    view, detector, pose, taken = world(seed=int(start))
    result = active.inspect(view, detector, pose, diagram, q, start, active.InspectionConfig())
    states = [s.state for s in result.steps]
    assert states[-1] == "GP" and len(result.steps) <= 4
    assert len(set(np.round(np.mod(taken, 360), 6))) == len(taken), "a view was taken twice"
    for step, kept in zip(result.steps, result.kept, strict=True):
        if step.boxes.shape[0]:
            truth = step.scores == 2.0
            # The plate is kept wherever it is in two or more views; no false alarm is.
            np.testing.assert_array_equal(kept, truth)
    assert result.threat and result.final_boxes.shape == (1, 4)
    c = project(result.steps[result.final_view].P, X0)
    np.testing.assert_allclose(result.final_boxes[0, :2] + [30, 20], c, atol=1e-9)
    # Each step's rotation is the greedy action of its state, unless that returns to a view
    # already taken or the state is the goal (then the smallest rotation confirms).
    for a, b in zip(result.steps[:-1], result.steps[1:], strict=True):
        assert b.gamma_deg == pytest.approx(a.gamma_deg + a.action_deg)


def test_single_view_and_no_validation(diagram_and_q):
    diagram, q = diagram_and_q
    view, detector, pose, _ = world(seed=3)
    single = active.inspect(
        view, detector, pose, diagram, q, 10.0, active.InspectionConfig(strategy="single")
    )
    assert len(single.steps) == 1 and single.steps[0].action_deg is None
    assert single.final_boxes.shape[0] == 2, "one view: nothing to validate against"
    view, detector, pose, _ = world(seed=3)
    loose = active.inspect(
        view, detector, pose, diagram, q, 60.0, active.InspectionConfig(validate=False)
    )
    assert loose.consistency is None and all(k.all() for k in loose.kept)


def test_random_strategy_and_max_views(diagram_and_q):
    diagram, q = diagram_and_q
    view, detector, pose, taken = world(false_alarms=False, detect_from=2.0)  # never detects
    config = active.InspectionConfig(strategy="random", max_views=4, nd_move="policy")
    result = active.inspect(view, detector, pose, diagram, q, 0.0, config, np.random.default_rng(1))
    assert len(result.steps) == 4 and not result.threat
    assert all(s.state == "ND" for s in result.steps)
    assert np.isin(np.diff(taken), diagram.actions_deg).all()
    assert "no threat found" in result.summary()


@pytest.mark.parametrize("strategy", ["q", "random"])
def test_no_detection_moves_to_a_new_unseen_position(diagram_and_q, strategy):
    """The paper's D move (Fig. 2): after a view with no detection the stage goes to a
    position of the grid never taken, drawn uniformly (not the constant action of ND)."""
    diagram, q = diagram_and_q
    config = active.InspectionConfig(strategy=strategy, max_views=36, new_step_deg=10.0)
    draws = []
    for seed in range(40):
        view, detector, pose, taken = world(false_alarms=False, detect_from=2.0)
        result = active.inspect(
            view, detector, pose, diagram, q, 5.0, config, np.random.default_rng(seed)
        )
        angles = np.round(np.mod(taken, 360.0), 6)
        # Every position of the grid 5, 15, ..., 355 once, then the loop stops.
        assert len(result.steps) == 36 and result.steps[-1].action_deg is None
        np.testing.assert_allclose(np.sort(angles), 5.0 + 10.0 * np.arange(36), atol=1e-6)
        for a, b in zip(result.steps[:-1], result.steps[1:], strict=True):
            assert -180.0 <= a.action_deg < 180.0
            assert np.mod(b.gamma_deg - a.gamma_deg - a.action_deg + 1e-9, 360.0) < 1e-6
        draws.append(angles[1])
    # The first move is uniform over the 35 unseen positions: many are reached, none favoured.
    values, counts = np.unique(draws, return_counts=True)
    assert len(values) >= 20 and counts.max() <= 5
    # With the Q matrix the constant ND action would repeat the same rotation.
    policy = dict(config.__dict__, nd_move="policy", max_views=3)
    view, detector, pose, taken = world(false_alarms=False, detect_from=2.0)
    active.inspect(view, detector, pose, diagram, q, 5.0, active.InspectionConfig(**policy))
    if strategy == "q":
        assert len(set(np.diff(taken))) == 1


def test_errors(diagram_and_q):
    diagram, q = diagram_and_q
    view, detector, pose, _ = world()
    with pytest.raises(ValueError, match="strategy"):
        active.InspectionConfig(strategy="greedy")
    with pytest.raises(ValueError, match="max_views"):
        active.InspectionConfig(max_views=0)
    with pytest.raises(ValueError, match="nd_move: expected 'new' or 'policy'"):
        active.InspectionConfig(nd_move="random")
    for bad in (0.0, 7.0, float("nan"), 200.0):
        with pytest.raises(ValueError, match="new_step_deg: expected a divisor of 360"):
            active.InspectionConfig(new_step_deg=bad)
    with pytest.raises(ValueError, match="eps0: expected a finite number >= 0"):
        active.InspectionConfig(eps0=float("inf"))
    with pytest.raises(ValueError, match="relative: expected a finite number >= 0"):
        active.InspectionConfig(relative=-0.1)
    with pytest.raises(ValueError, match="q: expected shape"):
        active.inspect(view, detector, pose, diagram, q[:, :3], 0.0)
    with pytest.raises(ValueError, match="gamma0_deg"):
        active.inspect(view, detector, pose, diagram, q, float("nan"))
