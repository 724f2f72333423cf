"""Q-learning: closed forms, the Bellman fixed point against exact policy evaluation,
sampled Q-learning against value iteration, and error paths."""

import itertools
import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxtyping import TypeCheckError

from xrayjax import active

# A state graph with a goal (state 5): edges and the rewards of the moves into the goal.
EDGES = [
    (0, 4),
    (1, 3),
    (1, 5),
    (2, 3),
    (3, 1),
    (3, 2),
    (3, 4),
    (4, 0),
    (4, 3),
    (4, 5),
    (5, 1),
    (5, 4),
    (5, 5),
]


def graph_rewards() -> np.ndarray:
    r = -np.ones((6, 6))
    for a, b in EDGES:
        r[a, b] = 100.0 if b == 5 else 0.0
    return r


def test_graph_closed_form():
    # Fixed point by hand, discount 0.8: the goal's self-loop is 100 / (1 - 0.8) = 500;
    # every move into the goal is 100 + 0.8 * 500 = 500; one step further is 0.8 * 500 = 400,
    # then 320 and 256.
    transitions, rewards, allowed = active.graph_mdp(graph_rewards())
    res = active.value_iteration(transitions, rewards, 0.8, allowed=allowed)
    expected = np.zeros((6, 6))
    expected[5, 5] = expected[1, 5] = expected[4, 5] = 500
    expected[0, 4] = expected[3, 1] = expected[3, 4] = expected[5, 1] = expected[5, 4] = 400
    expected[4, 0] = expected[4, 3] = expected[1, 3] = expected[2, 3] = 320
    expected[3, 2] = 256
    assert bool(res.converged)
    np.testing.assert_allclose(np.asarray(res.q), expected, atol=1e-7)
    normalized = np.asarray(active.normalized_q(res.q))
    assert normalized[3, 2] == pytest.approx(51.2) and normalized[4, 0] == pytest.approx(64)
    policy = np.asarray(active.greedy_policy(res.q, allowed))
    assert policy[2] == 3 and policy[0] == 4 and policy[4] == 5 and policy[1] == 5


def random_mdp(seed: int, s: int = 5, a: int = 3):
    rng = np.random.default_rng(seed)
    p = rng.random((s, a, s)) ** 3
    p /= p.sum(-1, keepdims=True)
    r = rng.normal(size=(s, a))
    return jnp.asarray(p), jnp.asarray(r)


def policy_q(p, r, discount, policy, terminal=None):
    """Q of a deterministic policy by solving the linear Bellman equations (NumPy)."""
    p, r = np.asarray(p), np.asarray(r)
    s = p.shape[0]
    p_pi = p[np.arange(s), policy]  # (S, S)
    keep = np.ones(s) if terminal is None else (~np.asarray(terminal)).astype(float)
    v = np.linalg.solve(np.eye(s) - discount * p_pi * keep[None, :], r[np.arange(s), policy])
    return r + discount * p @ (v * keep)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("with_terminal", [False, True])
def test_value_iteration_is_optimal(seed, with_terminal):
    p, r = random_mdp(seed)
    terminal = jnp.asarray([False, False, True, False, False]) if with_terminal else None
    res = active.value_iteration(p, r, 0.9, terminal=terminal, tol=1e-13)
    q = np.asarray(res.q)
    policy = np.asarray(active.greedy_policy(q))
    # Q* is the Q of its own greedy policy ...
    np.testing.assert_allclose(q, policy_q(p, r, 0.9, policy, terminal), atol=1e-9)
    # ... and no deterministic policy does better anywhere (brute force over all of them).
    for other in itertools.product(range(3), repeat=5):
        assert np.all(policy_q(p, r, 0.9, np.array(other), terminal) <= q + 1e-9)


def test_bellman_residual_and_terminal_rows():
    p, r = random_mdp(7)
    terminal = jnp.asarray([True, False, False, False, False])
    allowed = jnp.ones((5, 3), bool).at[2, 1].set(False)
    res = active.value_iteration(p, r, 0.7, allowed=allowed, terminal=terminal, tol=1e-13)
    update = active.bellman_update(res.q, p, r, allowed, 0.7, terminal)
    np.testing.assert_allclose(np.asarray(update), np.asarray(res.q), atol=1e-11)
    assert float(res.q[2, 1]) == 0.0
    assert int(active.greedy_policy(res.q, allowed)[2]) != 1


def test_q_learning_matches_value_iteration():
    transitions, rewards, allowed = active.graph_mdp(graph_rewards())
    vi = active.value_iteration(transitions, rewards, 0.8, allowed=allowed)
    ql = active.q_learning(
        jax.random.key(0), transitions, rewards, 0.8, allowed=allowed, episodes=1500, steps=30
    )
    np.testing.assert_allclose(np.asarray(ql.q), np.asarray(vi.q), atol=1e-6)


def test_q_learning_stochastic_with_small_rate():
    p, r = random_mdp(3, s=4, a=2)
    terminal = jnp.asarray([False, False, False, True])
    vi = active.value_iteration(p, r, 0.5, terminal=terminal)
    ql = active.q_learning(
        jax.random.key(1), p, r, 0.5, terminal=terminal, alpha=0.05, episodes=3000, steps=8
    )
    # Episodes end on reaching the terminal state, so its row is never learned (stays 0).
    np.testing.assert_array_equal(np.asarray(ql.q[3]), 0.0)
    error = np.max(np.abs(np.asarray(ql.q[:3] - vi.q[:3])))
    assert error < 0.05 * np.max(np.abs(np.asarray(vi.q[:3])))


def test_q_learning_decaying_rate_converges():
    p, r = random_mdp(3, s=4, a=2)
    terminal = jnp.asarray([False, False, False, True])
    vi = active.value_iteration(p, r, 0.5, terminal=terminal)
    errors = [
        np.max(np.abs(np.asarray(q.q[:3] - vi.q[:3])))
        for q in (
            active.q_learning(
                jax.random.key(2), p, r, 0.5, terminal=terminal, decay=1.0, episodes=n, steps=8
            )
            for n in (200, 4000)
        )
    ]
    assert errors[1] < errors[0] and errors[1] < 0.05 * np.max(np.abs(np.asarray(vi.q[:3])))
    with pytest.raises(ValueError, match="decay"):
        active.q_learning(jax.random.key(0), p, r, decay=2.0)


def compilations(caplog):
    return sum("Compiling" in r.getMessage() for r in caplog.records)


def test_no_retrace_for_new_rewards(caplog):
    p, r = random_mdp(0)
    active.value_iteration(p, r, 0.8)
    doubled = 2 * r
    other_p, other_r = random_mdp(1, s=4)
    caplog.set_level(logging.WARNING, logger="jax")
    with jax.log_compiles():
        active.value_iteration(p, doubled, 0.5)  # new rewards and discount: no compilation
        assert compilations(caplog) == 0
        active.value_iteration(other_p, other_r, 0.5)
        assert compilations(caplog) > 0  # the counter sees compilations (a new shape)


def test_max_iterations_reports_not_converged():
    p, r = random_mdp(0)
    res = active.value_iteration(p, r, 0.99, max_iterations=3)
    assert int(res.iterations) == 3 and not bool(res.converged)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"transitions": np.ones((3, 2, 4)) / 4}, "transitions"),
        ({"rewards": np.zeros((3, 3))}, "rewards"),
        ({"transitions": np.ones((3, 2, 3)) / 2}, "must sum to 1"),
        ({"transitions": np.full((3, 2, 3), np.nan)}, "finite probabilities"),
        ({"discount": 1.0}, "discount"),
        ({"allowed": np.zeros((3, 2), bool)}, "has no allowed action"),
        ({"allowed": np.ones((3, 2))}, "allowed"),
        ({"terminal": np.ones(2, bool)}, "terminal"),
    ],
)
def test_errors(kwargs, message):
    args = {
        "transitions": np.ones((3, 2, 3)) / 3,
        "rewards": np.zeros((3, 2)),
        "discount": 0.8,
    } | kwargs

    def call():
        return active.value_iteration(
            args["transitions"],
            args["rewards"],
            args["discount"],
            allowed=args.get("allowed"),
            terminal=args.get("terminal"),
        )

    # Shape and dtype errors are raised by the function or, in the tests, first by the
    # run-time jaxtyping check; both name the argument.
    with pytest.raises((ValueError, TypeCheckError), match=message):
        call()
    # Closed over by a jitted function the arrays are concrete: the same errors.
    with pytest.raises((ValueError, TypeCheckError), match=message):
        jax.jit(call)()
    with pytest.raises((ValueError, TypeCheckError), match=message):
        active.q_learning(
            jax.random.key(0),
            args["transitions"],
            args["rewards"],
            args["discount"],
            allowed=args.get("allowed"),
            terminal=args.get("terminal"),
        )


def test_q_learning_errors():
    p, r = np.ones((3, 2, 3)) / 3, np.zeros((3, 2))
    with pytest.raises(ValueError, match="alpha"):
        active.q_learning(jax.random.key(0), p, r, alpha=0.0)
    with pytest.raises(ValueError, match="episodes, steps"):
        active.q_learning(jax.random.key(0), p, r, episodes=0)
    with pytest.raises((ValueError, TypeCheckError), match="reward_matrix"):
        active.graph_mdp(np.zeros((2, 3)))


def test_under_jit_with_closed_over_arrays():
    # The MDP closed over by a jitted function (concrete NumPy or JAX arrays) is checked and
    # solved as in an eager call; passed as arguments (traced) the value checks are skipped.
    transitions, rewards, allowed = active.graph_mdp(graph_rewards())
    p, r = random_mdp(5)
    terminal = jnp.asarray([False, False, True, False, False])
    cases = [
        (np.asarray(transitions), np.asarray(rewards), 0.8, np.asarray(allowed), None),
        (p, r, 0.9, None, terminal),
        (p, r, 1.0, None, terminal),
    ]
    for t, rw, discount, ok, end in cases:
        eager = active.value_iteration(t, rw, discount, allowed=ok, terminal=end, tol=1e-13)
        jitted = jax.jit(
            lambda t=t, rw=rw, d=discount, ok=ok, end=end: active.value_iteration(
                t, rw, d, allowed=ok, terminal=end, tol=1e-13
            )
        )()
        traced = jax.jit(
            lambda t, rw, d, ok, end: active.value_iteration(
                t, rw, d, allowed=ok, terminal=end, tol=1e-13
            )
        )(t, rw, discount, ok, end)
        for res in (jitted, traced):
            np.testing.assert_array_equal(np.asarray(res.q), np.asarray(eager.q))
            assert int(res.iterations) == int(eager.iterations) and bool(res.converged)
    # The optimum against the independent policy evaluation, from the jitted call.
    res = jax.jit(lambda: active.value_iteration(p, r, 0.9, terminal=terminal, tol=1e-13))()
    policy = np.asarray(active.greedy_policy(res.q))
    np.testing.assert_allclose(np.asarray(res.q), policy_q(p, r, 0.9, policy, terminal), atol=1e-9)
    key = jax.random.key(0)
    eager = active.q_learning(key, transitions, rewards, 0.8, allowed=allowed, episodes=200)
    jitted = jax.jit(
        lambda: active.q_learning(key, transitions, rewards, 0.8, allowed=allowed, episodes=200)
    )()
    np.testing.assert_array_equal(np.asarray(jitted.q), np.asarray(eager.q))
