"""The paper's formulation as data: its state graph against Table 1, Table 1 recomputed
exactly (value iteration and eq. 2 with alpha = 1), Table 2 and the worked route from the
policy with our tie rule, the discount ablation against closed forms, discount 1, and the
ablation figure."""

import collections
import logging

import matplotlib

matplotlib.use("Agg")

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np
import pytest
from jaxtyping import TypeCheckError

from xrayjax import active, plot

STATES = ("DE1", "D1", "DE2", "D2", "ND", "GP")
# The stage angle of each group (D1 = 120 ... D2 = 240) and our angle of ND (120: Table 2's
# ND -> GP rotation, +60, as a difference of angles).
GAMMA = {"D1": 120.0, "DE1": 150.0, "GP": 180.0, "DE2": 210.0, "D2": 240.0, "ND": 120.0}
# Table 1's non-zero entries by row, and the absorbing GP -> GP.
EDGES = {
    "DE1": ("D1", "DE2", "D2"),
    "D1": ("DE1", "DE2", "D2", "GP"),
    "DE2": ("DE1", "D1", "D2"),
    "D2": ("DE1", "D1", "DE2", "GP"),
    "ND": ("DE1", "D1", "DE2", "D2", "ND", "GP"),
    "GP": ("GP",),
}
DISCOUNTS = (0.0, 0.1, 0.25, 0.5, 0.8, 0.9, 0.99, 1.0)


def moves_to_gp() -> dict[str, int]:
    """Breadth-first distances to GP (fewest moves) on the edge list."""
    into = collections.defaultdict(list)
    for s, targets in EDGES.items():
        for t in targets:
            into[t].append(s)
    dist, queue = {"GP": 0}, collections.deque(["GP"])
    while queue:
        t = queue.popleft()
        for s in into[t]:
            if s not in dist:
                dist[s] = dist[t] + 1
                queue.append(s)
    return dist


def closed_form_q(eta: float) -> np.ndarray:
    """Q(s, s') = 100 eta^k for an edge whose shortest path to GP needs k further moves
    (100 into GP); 0 for GP's self-loop (GP is terminal) and where there is no edge."""
    dist, q = moves_to_gp(), np.zeros((6, 6))
    for s, targets in EDGES.items():
        if s == "GP":
            continue
        for t in targets:
            q[STATES.index(s), STATES.index(t)] = 100.0 * eta ** dist[t]
    return q


def closed_form_next_state(eta: float) -> list[str]:
    """The greedy move: highest closed-form Q, ties by smallest |rotation| then state order."""
    q = closed_form_q(eta)
    out = []
    for s in STATES:
        if s == "GP":
            out.append("GP")
            continue
        i = STATES.index(s)
        best = max(q[i, STATES.index(t)] for t in EDGES[s])
        ties = [t for t in EDGES[s] if q[i, STATES.index(t)] == best]
        out.append(min(ties, key=lambda t: (abs(GAMMA[t] - GAMMA[s]), STATES.index(t))))
    return out


def test_edges_are_table1_nonzeros():
    assert active.PAPER_STATES == STATES
    table = active.PAPER_TABLE1
    assert table.shape == (6, 6) and not table.flags.writeable
    nonzero = {(STATES[i], STATES[j]) for i, j in zip(*np.nonzero(table), strict=True)}
    assert set(active.PAPER_EDGES) == nonzero | {("GP", "GP")}
    assert len(active.PAPER_EDGES) == len(set(active.PAPER_EDGES))
    assert set(active.PAPER_EDGES) == {(s, t) for s, ts in EDGES.items() for t in ts}


@pytest.mark.parametrize("goal_reward", [100.0, 2.5])
def test_reward_matrix(goal_reward):
    r = np.asarray(active.paper_reward_matrix(goal_reward))
    expected = -np.ones((6, 6))
    for s, targets in EDGES.items():
        for t in targets:
            expected[STATES.index(s), STATES.index(t)] = goal_reward if t == "GP" != s else 0.0
    np.testing.assert_array_equal(r, expected)
    transitions, rewards, allowed, terminal = active.paper_mdp(goal_reward)
    np.testing.assert_array_equal(np.asarray(allowed), expected != -1)
    np.testing.assert_array_equal(np.asarray(terminal), [s == "GP" for s in STATES])
    with pytest.raises(ValueError, match="goal_reward"):
        active.paper_reward_matrix(-1.0)


def test_paper_q_equals_table1_exactly():
    q = np.asarray(active.paper_q())
    assert np.array_equal(q, active.PAPER_TABLE1)
    np.testing.assert_allclose(q, closed_form_q(0.8), rtol=0, atol=1e-10)


def test_eq2_sampled_q_learning_alpha_1_equals_table1():
    transitions, rewards, allowed, terminal = active.paper_mdp()
    result = active.q_learning(
        jax.random.key(0),
        transitions,
        rewards,
        0.8,
        allowed=allowed,
        terminal=terminal,
        alpha=1.0,
        episodes=400,
        steps=20,
    )
    assert float(result.residual) == 0.0
    assert np.array_equal(np.asarray(active.normalized_q(result.q)), active.PAPER_TABLE1)


@jax.jit
def synchronous_eq2(q, transitions, rewards, allowed, terminal, alpha):
    """Eq. 2 applied to every edge at once: Q <- (1 - alpha) Q + alpha (R + eta max Q')."""
    target = active.bellman_update(q, transitions, rewards, allowed, 0.8, terminal)
    return (1 - alpha) * q + alpha * target


@pytest.mark.parametrize(("alpha", "sweeps", "exact"), [(1.0, 6, True), (0.5, 200, False)])
def test_eq2_synchronous_converges_to_table1(alpha, sweeps, exact):
    transitions, rewards, allowed, terminal = active.paper_mdp()
    q = jnp.zeros((6, 6))
    for _ in range(sweeps):
        q = synchronous_eq2(q, transitions, rewards, allowed, terminal, alpha)
    q = np.asarray(q)
    if exact:
        # With alpha = 1 (eq. 3) the values settle after the longest shortest path + 1 sweeps.
        assert np.array_equal(q, active.PAPER_TABLE1)
    else:
        np.testing.assert_allclose(q, active.PAPER_TABLE1, rtol=0, atol=1e-8)


def test_policy_is_table2_and_the_worked_route():
    q = active.paper_q()
    policy = active.paper_policy(q)
    assert {s: nxt for s, (nxt, _) in policy.items()} == {
        "DE1": "D1",
        "D1": "GP",
        "DE2": "D2",
        "D2": "GP",
        "ND": "GP",
    }
    assert {s: rot for s, (_, rot) in policy.items()} == active.PAPER_TABLE2
    assert active.PAPER_TABLE2 == {"DE1": -30, "D1": 60, "DE2": 30, "D2": -60, "ND": 60}
    states, rotations = active.paper_route(q, "DE1")
    assert states == ("DE1", "D1", "GP") and rotations == (-30.0, 60.0)
    # The rotations move the stage from DE1's angle through D1's to GP's.
    assert GAMMA["DE1"] + rotations[0] == GAMMA["D1"]
    assert GAMMA["DE1"] + sum(rotations) == GAMMA["GP"]


def test_ties_are_broken_by_the_smallest_rotation():
    q = active.paper_q()
    ranked = active.paper_rotations_ranked(q)
    # DE1: D1 (-30) and D2 (+90) tie at 80; DE2: D2 (+30) and D1 (-90) tie at 80.
    assert ranked["DE1"] == [(-30.0, "D1"), (90.0, "D2"), (60.0, "DE2")]
    assert ranked["DE2"] == [(30.0, "D2"), (-90.0, "D1"), (-60.0, "DE1")]
    assert ranked["ND"][0] == (60.0, "GP")
    table = active.PAPER_TABLE1
    for s, moves in ranked.items():
        i = STATES.index(s)
        assert sorted(t for _, t in moves) == sorted(EDGES[s])
        values = [table[i, STATES.index(t)] for _, t in moves]
        assert values == sorted(values, reverse=True)
        assert all(rot == GAMMA[t] - GAMMA[s] for rot, t in moves)
        assert moves[0] == (active.paper_policy(q)[s][1], active.paper_policy(q)[s][0])
    # Swapping the tied entries' values by rounding noise keeps the order (within `tol`).
    noisy = np.asarray(q).copy()
    noisy[0, 3] += 1e-12
    assert active.paper_policy(noisy)["DE1"] == ("D1", -30.0)
    noisy[0, 3] += 1.0
    assert active.paper_policy(noisy)["DE1"] == ("D2", 90.0)


def test_rotation_and_errors():
    assert active.paper_rotation("ND", "GP") == active.PAPER_TABLE2["ND"]
    assert active.paper_rotation("DE1", "D1") == -30.0
    with pytest.raises(ValueError, match="next_state"):
        active.paper_rotation("DE1", "XX")
    # Shape errors are raised by the function or, in the tests, first by the run-time
    # jaxtyping check; both name the argument.
    with pytest.raises((ValueError, TypeCheckError), match="q"):
        active.paper_policy(np.zeros((5, 5)))
    with pytest.raises(ValueError, match="start"):
        active.paper_route(active.paper_q(), "XX")


def test_discount_ablation_closed_forms():
    q, next_state = active.discount_ablation(jnp.asarray(DISCOUNTS))
    assert q.shape == (len(DISCOUNTS), 6, 6) and next_state.shape == (len(DISCOUNTS), 6)
    for k, eta in enumerate(DISCOUNTS):
        np.testing.assert_allclose(np.asarray(q[k]), closed_form_q(eta), rtol=0, atol=1e-10)
        assert [STATES[int(j)] for j in next_state[k]] == closed_form_next_state(eta)
        # The vmapped batch equals the single computation and its policy.
        assert np.array_equal(np.asarray(q[k]), np.asarray(active.paper_q(eta)))
        policy = active.paper_policy(q[k])
        assert [policy[s][0] for s in STATES[:5]] == [STATES[int(j)] for j in next_state[k, :5]]
    at_08 = DISCOUNTS.index(0.8)
    assert np.array_equal(np.asarray(q[at_08]), active.PAPER_TABLE1)
    # eta = 0: only the moves into GP have value.
    into_gp = np.zeros((6, 6))
    into_gp[[1, 3, 4], 5] = 100.0
    np.testing.assert_array_equal(np.asarray(q[0]), into_gp)


def test_discount_one_policy_cycles():
    # At eta = 1 every edge is worth 100: the smallest rotation sends D1 back to DE1.
    q = active.paper_q(1.0)
    assert active.paper_policy(q)["D1"] == ("DE1", 30.0)
    with pytest.raises(ValueError, match="cycles"):
        active.paper_route(q, "DE1")


def test_discount_ablation_no_retrace_and_errors(caplog):
    active.discount_ablation(jnp.asarray([0.2, 0.4, 0.6]))
    others, longer = jnp.asarray([0.3, 0.5, 0.7]), jnp.asarray([0.3, 0.5, 0.7, 0.9])
    caplog.set_level(logging.WARNING, logger="jax")
    with jax.log_compiles():
        active.discount_ablation(others)  # new discounts: no compilation
        assert not [r for r in caplog.records if "Compiling" in r.getMessage()]
        active.discount_ablation(longer)
        assert [r for r in caplog.records if "Compiling" in r.getMessage()]  # a new shape
    for bad in ([1.2], [-0.1], []):
        with pytest.raises(ValueError, match="discounts"):
            active.discount_ablation(jnp.asarray(bad, jnp.zeros(()).dtype))


def test_discount_one_needs_a_terminal_state():
    transitions, rewards, allowed, terminal = active.paper_mdp()
    res = active.value_iteration(transitions, rewards, 1.0, allowed=allowed, terminal=terminal)
    assert bool(res.converged)
    np.testing.assert_allclose(np.asarray(res.q), closed_form_q(1.0), rtol=0, atol=1e-10)
    ql = active.q_learning(
        jax.random.key(3), transitions, rewards, 1.0, allowed=allowed, terminal=terminal
    )
    np.testing.assert_array_equal(np.asarray(ql.q), np.asarray(res.q))
    for no_terminal in (None, jnp.zeros(6, bool)):
        with pytest.raises(ValueError, match="discount: 1 needs a terminal state"):
            active.value_iteration(transitions, rewards, 1.0, allowed=allowed, terminal=no_terminal)
        with pytest.raises(ValueError, match="discount: 1 needs a terminal state"):
            active.q_learning(
                jax.random.key(0), transitions, rewards, 1.0, allowed=allowed, terminal=no_terminal
            )
    with pytest.raises(ValueError, match="discount: expected"):
        active.value_iteration(transitions, rewards, 1.5, allowed=allowed, terminal=terminal)


def test_ablation_figure():
    discounts = jnp.linspace(0.0, 1.0, 5)
    q, next_state = active.discount_ablation(discounts)
    fig = plot.discount_ablation_figure(discounts, q, next_state)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[:6] == [f"Q({s}, s')" for s in STATES[:5]] + ["next best view"]
    assert len(fig.axes[0].get_lines()) == len(EDGES["DE1"])
    labels = [t.get_text() for t in fig.axes[5].texts]
    assert labels[:5] == [STATES[int(j)] for j in next_state[:, 0]]
    with pytest.raises(ValueError, match="q"):
        plot.discount_ablation_figure(discounts, q[:, :5], next_state)
    plt.close(fig)


def test_under_jit_and_vmap():
    # Table 1 and the ablation from jitted functions (the MDP built inside the trace), and
    # paper_q vmapped over eta, against the closed form.
    assert np.array_equal(np.asarray(jax.jit(active.paper_q)()), active.PAPER_TABLE1)
    assert np.array_equal(np.asarray(jax.jit(lambda: active.paper_q(0.8))()), active.PAPER_TABLE1)
    discounts = np.asarray(DISCOUNTS)
    q, next_state = jax.jit(lambda: active.discount_ablation(discounts))()
    batched = jax.vmap(active.paper_q)(jnp.asarray(discounts))
    for k, eta in enumerate(DISCOUNTS):
        np.testing.assert_allclose(np.asarray(q[k]), closed_form_q(eta), rtol=0, atol=1e-10)
        np.testing.assert_allclose(np.asarray(batched[k]), closed_form_q(eta), rtol=0, atol=1e-10)
        assert [STATES[int(j)] for j in next_state[k]] == closed_form_next_state(eta)
    # Closed-over tolerances are concrete: the eager errors.
    with pytest.raises(ValueError, match="discounts: expected values in"):
        jax.jit(lambda: active.discount_ablation(np.asarray([0.5, 1.2])))()
    with pytest.raises(ValueError, match="discount: expected"):
        jax.jit(lambda: active.paper_q(1.5))()
