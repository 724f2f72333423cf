"""The state diagram of the inspection: pose states, rotation actions, the transition model
learned from stage scans, rewards, and the learned Q matrix with its action table."""

from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from xrayjax.detection import POSE_STATES

from ._qlearning import QResult, greedy_policy, normalized_q, value_iteration

STATES = POSE_STATES
"""The states of the pose diagram (`xrayjax.detection.POSE_STATES`): near edge-on
(DE1, DE2), intermediate (D1, D2), good pose (GP) and not detected (ND)."""

ACTIONS_DEG = (-60.0, -30.0, -10.0, 10.0, 30.0, 60.0, 90.0)
"""Default actions: stage rotations in degrees."""


class StateDiagram(eqx.Module):
    """An inspection MDP: states, rotation actions, transitions and rewards.

    - `states`: S state names (static); `actions_deg`: A stage rotations in degrees (static).
    - `transitions`: `(S, A, S)` P[s, a, s'].
    - `rewards`: `(S, A)` R[s, a].
    - `allowed`: `(S, A)` actions available in each state.
    - `terminal`: `(S,)` states that end the inspection (the goal).
    - `discount`: the discount factor (static).
    """

    states: tuple[str, ...] = eqx.field(static=True)
    actions_deg: tuple[float, ...] = eqx.field(static=True)
    transitions: Float[Array, "s a s"]
    rewards: Float[Array, "s a"]
    allowed: Bool[Array, "s a"]
    terminal: Bool[Array, " s"]
    discount: float = eqx.field(static=True, default=0.8)

    def index(self, state: str) -> int:
        """The index of a state name."""
        if state not in self.states:
            raise ValueError(f"state: expected one of {self.states}, got {state!r}")
        return self.states.index(state)

    def learn(self, **kwargs) -> QResult:
        """The Q matrix of this diagram by `value_iteration` (kwargs: tol, max_iterations)."""
        return value_iteration(
            self.transitions,
            self.rewards,
            self.discount,
            allowed=self.allowed,
            terminal=self.terminal,
            **kwargs,
        )

    def policy(self, q: Float[ArrayLike, "s a"]) -> dict[str, float]:
        """The action table: the next rotation (degrees) of every non-terminal state."""
        best = np.asarray(greedy_policy(q, self.allowed))
        term = np.asarray(self.terminal)
        return {s: self.actions_deg[int(best[i])] for i, s in enumerate(self.states) if not term[i]}

    def table(self, q: Float[ArrayLike, "s a"], normalize: bool = True) -> str:
        """Q as a Markdown table (rows: states, columns: actions), in percent of its largest
        entry when `normalize` (the layout of the paper's Table 1); terminal rows read "goal",
        actions not allowed "-"."""
        q = jnp.where(self.terminal[:, None], 0.0, jnp.asarray(q))
        values = np.asarray(normalized_q(q) if normalize else q)
        head = "| state | " + " | ".join(f"{a:+g} deg" for a in self.actions_deg) + " |"
        lines = [head, "|---" * (len(self.actions_deg) + 1) + "|"]
        allowed = np.asarray(self.allowed)
        terminal = np.asarray(self.terminal)
        for i, s in enumerate(self.states):
            if terminal[i]:
                lines.append(f"| {s} | " + " | ".join(["goal"] * len(self.actions_deg)) + " |")
                continue
            cells = [
                (f"{values[i, j]:.1f}" if allowed[i, j] else "-")
                for j in range(len(self.actions_deg))
            ]
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        return "\n".join(lines)


def transition_counts(
    scans: Int[ArrayLike, "b g"],
    step_deg: float,
    actions_deg: Sequence[float],
    n_states: int,
    unknown_state: int | None = None,
) -> Int[Array, "s a s"]:
    """Counts of state transitions under each rotation, from full stage scans.

    Scan b holds the state index of the target at stage angles `g * step_deg`, g = 0..G-1,
    covering 360 degrees. Rotating by action a from angle g reaches angle g + a / step_deg
    (modulo G); every (b, g) adds one count to N[s(g), a, s(g + a)]. The `unknown_state`
    (ND: no pose known) gets the counts of every start angle: after a rotation from an
    unknown pose the next state is distributed as over the whole scan.

    **Arguments:**

    - `scans`: `(B, G)` state indices in [0, n_states) of B scans.
    - `step_deg`: the scan step; G * step_deg must be 360 and each action a multiple of it.
    - `actions_deg`: the A rotations, degrees.
    - `n_states`: S.
    - `unknown_state`: index of the ND state, or None.

    **Returns:**

    `(S, A, S)` integer counts.
    """
    scans = np.asarray(scans)
    if scans.ndim != 2 or scans.shape[1] < 2:
        raise ValueError(f"scans: expected shape (B, G) with G >= 2, got {scans.shape}")
    if not np.issubdtype(scans.dtype, np.integer):
        raise ValueError(f"scans: expected integer state indices, got dtype {scans.dtype}")
    if scans.min() < 0 or scans.max() >= n_states:
        raise ValueError(
            f"scans: expected state indices in [0, {n_states}), got {scans.min()}..{scans.max()}"
        )
    g = scans.shape[1]
    if not np.isclose(g * step_deg, 360.0):
        raise ValueError(f"step_deg: expected G * step_deg = 360 (G = {g}), got {g * step_deg}")
    counts = np.zeros((n_states, len(actions_deg), n_states), np.int64)
    for j, a in enumerate(actions_deg):
        shift = a / step_deg
        if not np.isclose(shift, round(shift)):
            raise ValueError(f"actions_deg: {a} is not a multiple of step_deg = {step_deg}")
        after = np.roll(scans, -int(round(shift)), axis=1)
        np.add.at(counts, (scans.ravel(), j, after.ravel()), 1)
        if unknown_state is not None:
            np.add.at(counts, (unknown_state, j), np.bincount(after.ravel(), minlength=n_states))
    return jnp.asarray(counts)


def state_diagram(
    counts: Int[ArrayLike, "s a s"],
    states: Sequence[str] = STATES,
    actions_deg: Sequence[float] = ACTIONS_DEG,
    goal: str = "GP",
    goal_reward: float = 100.0,
    step_cost: float = 1.0,
    discount: float = 0.8,
) -> StateDiagram:
    """The inspection MDP from transition counts (maximum-likelihood P) and a goal reward.

    P[s, a] = N[s, a] / sum N[s, a]; a pair never observed is not allowed, and every state
    needs at least one observed pair. Each rotation
    costs `step_cost` (another view) and reaching the goal pays `goal_reward`:
    R[s, a] = goal_reward * P[s, a, goal] - step_cost. The goal is terminal.

    **Returns:** a `StateDiagram`; its `learn()` gives the Q matrix.
    """
    counts = np.asarray(counts)
    states, actions_deg = tuple(states), tuple(float(a) for a in actions_deg)
    if counts.shape != (len(states), len(actions_deg), len(states)):
        raise ValueError(
            f"counts: expected shape {(len(states), len(actions_deg), len(states))} "
            f"(states, actions, states), got {counts.shape}"
        )
    if goal not in states:
        raise ValueError(f"goal: expected one of {states}, got {goal!r}")
    total = counts.sum(-1, keepdims=True)
    terminal = np.array([s == goal for s in states])
    allowed = (total[..., 0] > 0) | terminal[:, None]
    unseen = [s for i, s in enumerate(states) if not allowed[i].any()]
    if unseen:
        raise ValueError(
            f"counts: no transition observed from state(s) {unseen}; scan more poses "
            "(or leave such states out of `states`)"
        )
    p = np.where(total > 0, counts / np.maximum(total, 1), np.eye(len(states))[:, None, :])
    rewards = goal_reward * p[..., states.index(goal)] - step_cost
    dtype = jnp.zeros(()).dtype
    return StateDiagram(
        states=states,
        actions_deg=actions_deg,
        transitions=jnp.asarray(p, dtype),
        rewards=jnp.asarray(np.where(allowed, rewards, 0.0), dtype),
        allowed=jnp.asarray(allowed),
        terminal=jnp.asarray(terminal),
        discount=float(discount),
    )
