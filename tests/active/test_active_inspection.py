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
    config = active.InspectionConfig(strategy="random", max_views=4)
    result = active.inspect(view, detector, pose, diagram, q, 0.0, config, np.random.default_rng(1))
    assert len(result.steps) == 4 and not result.threat
    assert all(s.state == "ND" for s in result.steps)
    assert np.isin(np.diff(taken), diagram.actions_deg).all()
    assert "no threat found" in result.summary()


def test_errors(diagram_and_q):
    diagram, q = diagram_and_q
    view, detector, pose, _ = world()
    with pytest.raises(ValueError, match="strategy"):
        active.InspectionConfig(strategy="greedy")
    with pytest.raises(ValueError, match="max_views"):
        active.InspectionConfig(max_views=0)
    with pytest.raises(ValueError, match="q: expected shape"):
        active.inspect(view, detector, pose, diagram, q[:, :3], 0.0)
    with pytest.raises(ValueError, match="gamma0_deg"):
        active.inspect(view, detector, pose, diagram, q, float("nan"))
