"""Q-learning of the next best view (the paper's section 3.2 and Table 1).

The inspection is a Markov decision process on the states of the pose diagram: in state s
the action a (a rotation of the stage) leads to state s' with probability P[s, a, s'] and
earns the reward R[s, a]. The learned Q matrix is the fixed point of the Bellman update

    Q(s, a) = R(s, a) + discount * sum_s' P[s, a, s'] max_a' Q(s', a'),

over the allowed actions a' of s'; the next best view from state s is argmax_a Q(s, a).
`value_iteration` computes the fixed point by synchronous sweeps; `q_learning` learns it from
sampled episodes with the tabular rule Q(s, a) <- (1 - alpha) Q(s, a) + alpha (r + discount
max_a' Q(s', a')). With alpha = 1 and deterministic transitions both reach the same Q.
`graph_mdp` writes the common "reward matrix of a state graph" formulation (actions are the
states one can move to, -1 where there is no edge) as such an MDP.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int, PRNGKeyArray


class QResult(eqx.Module):
    """A learned Q matrix.

    - `q`: `(S, A)` action values; entries of actions not allowed in a state are 0.
    - `iterations`: sweeps (value iteration) or episodes (Q-learning) run.
    - `converged`: whether the last sweep changed no entry by more than the tolerance
      (always False for `q_learning`, which runs a fixed number of episodes).
    - `residual`: largest change of an entry in the last sweep / episode.
    """

    q: Float[Array, "s a"]
    iterations: Int[Array, ""]
    converged: Bool[Array, ""]
    residual: Float[Array, ""]


def _known(x) -> np.ndarray | None:
    """`x` as a NumPy array when its value is known, None when it is traced (jit, vmap, grad).
    The checks compute with NumPy: under `jax.jit` a jnp operation on a closed-over concrete
    array gives a tracer, whose `bool` fails."""
    return None if isinstance(x, jax.core.Tracer) else np.asarray(x)


def _check_mdp(transitions, rewards, allowed, discount, terminal) -> Array:
    """Checks the MDP and returns `allowed` (default all). Shapes are always checked; values
    only where they are known (not traced)."""
    shape = jnp.shape(transitions)
    if len(shape) != 3 or shape[0] != shape[2]:
        raise ValueError(f"transitions: expected shape (S, A, S), got {shape}")
    s, a, _ = shape
    if jnp.shape(rewards) != (s, a):
        raise ValueError(
            f"rewards: expected shape {(s, a)} (states, actions), got {jnp.shape(rewards)}"
        )
    if allowed is None:
        allowed = np.ones((s, a), bool)
    if jnp.shape(allowed) != (s, a) or jnp.result_type(allowed) != jnp.bool_:
        raise ValueError(
            f"allowed: expected a boolean array of shape {(s, a)}, "
            f"got {jnp.result_type(allowed)} {jnp.shape(allowed)}"
        )
    p, r, ok = _known(transitions), _known(rewards), _known(allowed)
    if p is not None:
        if not (np.all(np.isfinite(p)) and np.all(p >= 0)):
            raise ValueError("transitions: expected finite probabilities >= 0")
        if ok is not None:
            sums = np.sum(p, axis=-1)
            bad = ok & (np.abs(sums - 1) > 1e-6)
            if np.any(bad):
                si, ai = (int(v[0]) for v in np.nonzero(bad))
                raise ValueError(
                    f"transitions: the row of every allowed (state, action) must sum to 1; "
                    f"state {si}, action {ai} sums to {float(sums[si, ai])}"
                )
    if ok is not None:
        if not np.all(np.any(ok, axis=1)):
            si = int(np.nonzero(~np.any(ok, axis=1))[0][0])
            raise ValueError(f"allowed: state {si} has no allowed action")
        if r is not None and not np.all(np.isfinite(np.where(ok, r, 0))):
            raise ValueError("rewards: expected finite rewards for the allowed actions")
    d = _known(discount)
    if d is None:  # under jit, grad or vmap: no value to check
        return jnp.asarray(allowed)
    # Discount 1 is allowed only with a terminal state: the sum of rewards up to the end of
    # the inspection then has a fixed point (e.g. rewards only on entering the terminal).
    end = _known(terminal)
    has_terminal = end is None or bool(np.any(end))
    discount = float(d)
    if discount == 1 and not has_terminal:
        raise ValueError(
            "discount: 1 needs a terminal state (`terminal` with at least one True entry); "
            "without one expected 0 <= discount < 1"
        )
    if not 0 <= discount <= 1:
        raise ValueError(
            f"discount: expected 0 <= discount < 1 (or 1 with a terminal state), got {discount}"
        )
    return jnp.asarray(allowed)


def _check_terminal(terminal, s_count: int):
    terminal = np.zeros(s_count, bool) if terminal is None else terminal
    if jnp.shape(terminal) != (s_count,) or jnp.result_type(terminal) != jnp.bool_:
        raise ValueError(
            f"terminal: expected a boolean array of shape ({s_count},), "
            f"got {jnp.result_type(terminal)} {jnp.shape(terminal)}"
        )
    return terminal


def _checked_mdp(transitions, rewards, discount, allowed, terminal):
    """The checked MDP as arrays: `(transitions, rewards, allowed, terminal)`, the rewards in
    the dtype of the transitions. The checks read the inputs as given, so under `jax.jit`
    closed-over concrete arrays are still checked (a jnp conversion there would trace them)."""
    shape = jnp.shape(transitions)
    if len(shape) != 3:
        raise ValueError(f"transitions: expected shape (S, A, S), got {shape}")
    terminal = _check_terminal(terminal, shape[0])
    allowed = _check_mdp(transitions, rewards, allowed, discount, terminal)
    transitions = jnp.asarray(transitions)
    rewards = jnp.asarray(rewards, transitions.dtype)
    return transitions, rewards, allowed, jnp.asarray(terminal)


def _masked_max(q: Array, allowed: Array) -> Array:
    return jnp.max(jnp.where(allowed, q, -jnp.inf), axis=-1)


def bellman_update(
    q: Float[Array, "s a"],
    transitions: Float[Array, "s a s"],
    rewards: Float[Array, "s a"],
    allowed: Bool[Array, "s a"],
    discount: float | Float[Array, ""],
    terminal: Bool[Array, " s"] | None = None,
) -> Float[Array, "s a"]:
    """One synchronous Bellman sweep: R + discount * P max_a' Q, where the value of a
    `terminal` state is 0 (the inspection ends there); 0 where an action is not allowed."""
    value = _masked_max(q, allowed)
    if terminal is not None:
        value = jnp.where(terminal, 0.0, value)
    future = transitions @ value
    return jnp.where(allowed, rewards + discount * future, 0.0)


@eqx.filter_jit
def _value_iteration(transitions, rewards, allowed, terminal, discount, tol, max_iterations):
    q0 = jnp.zeros_like(rewards)

    def cond(carry):
        _, k, delta = carry
        return (k < max_iterations) & (delta > tol)

    def body(carry):
        q, k, _ = carry
        new = bellman_update(q, transitions, rewards, allowed, discount, terminal)
        return new, k + 1, jnp.max(jnp.abs(new - q))

    inf = jnp.asarray(jnp.inf, rewards.dtype)
    q, k, delta = jax.lax.while_loop(cond, body, (q0, jnp.asarray(0), inf))
    return QResult(q=q, iterations=k, converged=delta <= tol, residual=delta)


def value_iteration(
    transitions: Float[ArrayLike, "s a s"],
    rewards: Float[ArrayLike, "s a"],
    discount: float | Float[ArrayLike, ""] = 0.8,
    *,
    allowed: Bool[ArrayLike, "s a"] | None = None,
    terminal: Bool[ArrayLike, " s"] | None = None,
    tol: float = 1e-10,
    max_iterations: int = 10_000,
) -> QResult:
    """The Q matrix of an MDP by value iteration (the Bellman fixed point above).

    Sweeps start from Q = 0 and stop when no entry changes by more than `tol` (the update
    is a `discount`-contraction, so the error is then below `tol * discount / (1 - discount)`).
    With `discount` = 1 (allowed only with a `terminal` state) the sweeps are no contraction:
    they reach the fixed point when every state ends in a terminal one and no cycle earns a
    positive reward (e.g. rewards only on entering the terminal state, as the paper's eq. 3),
    and report `converged` False otherwise.

    **Arguments:**

    - `transitions`: `(S, A, S)` probabilities P[s, a, s'] (rows of allowed pairs sum to 1).
    - `rewards`: `(S, A)` reward of taking action a in state s.
    - `discount`: the discount factor, in [0, 1), or 1 with a `terminal` state.
    - `allowed`: `(S, A)` boolean mask of the actions available in each state (default all).
    - `terminal`: `(S,)` states where the inspection ends (their future value is 0;
      default none).
    - `tol`, `max_iterations`: stopping rule.

    **Returns:**

    A `QResult`; `converged` is False when `max_iterations` was reached first.
    """
    transitions, rewards, allowed, terminal = _checked_mdp(
        transitions, rewards, discount, allowed, terminal
    )
    return _value_iteration(
        transitions,
        rewards,
        allowed,
        terminal,
        jnp.asarray(discount, transitions.dtype),
        jnp.asarray(tol, transitions.dtype),
        jnp.asarray(max_iterations),
    )


@eqx.filter_jit
def _q_learning(
    key, transitions, rewards, allowed, terminal, discount, alpha, decay, episodes, steps
):
    s_count, a_count, _ = transitions.shape

    def step(carry, key):
        q, visits, state, done = carry
        k_action, k_next = jax.random.split(key)
        logits = jnp.where(allowed[state], 0.0, -jnp.inf)
        action = jax.random.categorical(k_action, logits)
        p = transitions[state, action]
        nxt = jax.random.choice(k_next, s_count, p=p)
        target = rewards[state, action] + discount * jnp.where(
            terminal[nxt], 0.0, _masked_max(q[nxt], allowed[nxt])
        )
        n = visits[state, action] + 1
        rate = alpha / n.astype(q.dtype) ** decay
        updated = q.at[state, action].set((1 - rate) * q[state, action] + rate * target)
        q_new = jnp.where(done, q, updated)
        visits_new = jnp.where(done, visits, visits.at[state, action].set(n))
        done_new = done | terminal[nxt]
        return (q_new, visits_new, jnp.where(done, state, nxt), done_new), None

    def episode(carry, key):
        q, visits, _ = carry
        k_start, k_steps = jax.random.split(key)
        start = jax.random.randint(k_start, (), 0, s_count)
        (new, visits, _, _), _ = jax.lax.scan(
            step, (q, visits, start, terminal[start]), jax.random.split(k_steps, steps)
        )
        return (new, visits, jnp.max(jnp.abs(new - q))), None

    q0 = jnp.zeros((s_count, a_count), rewards.dtype)
    visits0 = jnp.zeros((s_count, a_count), jnp.int32)
    zero = jnp.zeros((), rewards.dtype)
    (q, _, delta), _ = jax.lax.scan(episode, (q0, visits0, zero), jax.random.split(key, episodes))
    return QResult(
        q=jnp.where(allowed, q, 0.0),
        iterations=jnp.asarray(episodes),
        converged=jnp.asarray(False),
        residual=delta,
    )


def q_learning(
    key: PRNGKeyArray,
    transitions: Float[ArrayLike, "s a s"],
    rewards: Float[ArrayLike, "s a"],
    discount: float | Float[ArrayLike, ""] = 0.8,
    *,
    allowed: Bool[ArrayLike, "s a"] | None = None,
    terminal: Bool[ArrayLike, " s"] | None = None,
    alpha: float = 1.0,
    decay: float = 0.0,
    episodes: int = 1000,
    steps: int = 50,
) -> QResult:
    """Tabular Q-learning from sampled episodes (the classic update, learning rate `alpha`).

    Each episode starts in a uniformly drawn state and takes up to `steps` uniformly drawn
    allowed actions, the next state drawn from P; it ends early on a `terminal` state, whose
    future value is taken as 0 (so the rows of terminal states are never learned: they stay 0).

    **Arguments:**

    - `key`: PRNG key.
    - `transitions`, `rewards`, `discount`, `allowed`: as in `value_iteration`.
    - `terminal`: `(S,)` states that end an episode (default none).
    - `alpha`, `decay`: the learning rate of the n-th update of a pair (s, a) is
      `alpha / n**decay`: constant for `decay` = 0 (exact for deterministic transitions with
      `alpha` = 1); `decay` in (0.5, 1] makes it converge with stochastic transitions.
    - `episodes`, `steps`: episodes run and their longest length.

    **Returns:**

    A `QResult` (`residual`: largest change in the last episode).
    """
    transitions, rewards, allowed, terminal = _checked_mdp(
        transitions, rewards, discount, allowed, terminal
    )
    if not 0 < alpha <= 1:
        raise ValueError(f"alpha: expected 0 < alpha <= 1, got {alpha}")
    if not 0 <= decay <= 1:
        raise ValueError(f"decay: expected 0 <= decay <= 1, got {decay}")
    if episodes < 1 or steps < 1:
        raise ValueError(f"episodes, steps: expected >= 1, got {episodes} and {steps}")
    return _q_learning(
        key,
        transitions,
        rewards,
        allowed,
        terminal,
        jnp.asarray(discount, transitions.dtype),
        jnp.asarray(alpha, transitions.dtype),
        jnp.asarray(decay, transitions.dtype),
        int(episodes),
        int(steps),
    )


def graph_mdp(
    reward_matrix: Float[ArrayLike, "s s"], no_edge: float = -1.0
) -> tuple[Float[Array, "s s s"], Float[Array, "s s"], Bool[Array, "s s"]]:
    """The MDP of a state graph given by its reward matrix.

    In this formulation an action is the state one moves to: R[s, s'] is the reward of the
    move s -> s', and `no_edge` marks pairs without an edge. The transitions are
    deterministic, P[s, a, s'] = 1 if s' = a.

    **Arguments:**

    - `reward_matrix`: `(S, S)` rewards, `no_edge` where there is no edge.
    - `no_edge`: the marker of a missing edge.

    **Returns:**

    `(transitions (S, S, S), rewards (S, S), allowed (S, S))` for `value_iteration`.
    """
    r = jnp.asarray(reward_matrix)
    if r.ndim != 2 or r.shape[0] != r.shape[1]:
        raise ValueError(f"reward_matrix: expected a square (S, S) matrix, got shape {r.shape}")
    s = r.shape[0]
    allowed = r != no_edge
    transitions = jnp.broadcast_to(jnp.eye(s, dtype=r.dtype)[None], (s, s, s))
    return transitions, jnp.where(allowed, r, 0.0), allowed


def normalized_q(q: Float[ArrayLike, "s a"]) -> Float[Array, "s a"]:
    """Q in percent of its largest entry (the layout of the paper's Table 1)."""
    q = jnp.asarray(q)
    top = jnp.max(jnp.abs(q))
    return jnp.where(top > 0, 100 * q / jnp.where(top > 0, top, 1), q)


def greedy_policy(
    q: Float[ArrayLike, "s a"], allowed: Bool[ArrayLike, "s a"] | None = None
) -> Int[Array, " s"]:
    """The next best action of each state: argmax_a Q(s, a) over the allowed actions
    (the first one on ties)."""
    q = jnp.asarray(q)
    if allowed is None:
        return jnp.argmax(q, axis=-1)
    return jnp.argmax(jnp.where(jnp.asarray(allowed), q, -jnp.inf), axis=-1)
