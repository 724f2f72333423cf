"""The paper's formulation of the next-best-view problem: its pose states, the stage angle
of each state's group (D1 = 120, DE1 = 150, GP = 180, DE2 = 210, D2 = 240 degrees, our
derivation from Tables 1 and 2), the state of any orientation about the stage axis, and its
state graph as data: the edges, the reward matrix, Table 1 (eq. 3 with eta = 0.8) and
Table 2 (the next best views), and the discount ablation."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ._qlearning import _value_iteration, graph_mdp, normalized_q, value_iteration

PAPER_STATES = ("DE1", "D1", "DE2", "D2", "ND", "GP")
"""The states in the order of the paper's Table 1 (rows and columns)."""

PAPER_GAMMA_DEG = {"D1": 120.0, "DE1": 150.0, "GP": 180.0, "DE2": 210.0, "D2": 240.0}
"""The rotation gamma about the stage axis (degrees) of each state's group of reference poses."""


def fold_gamma(gamma_deg: float) -> float:
    """The rotation about the stage axis folded into the main half-turn [90, 270) degrees:
    a plate seen from its back (gamma + 180) is the mirror image of its front, one of the
    paper's replicas of the main quadrant."""
    gamma_deg = float(gamma_deg)
    if not math.isfinite(gamma_deg):
        raise ValueError(f"gamma_deg: expected a finite angle in degrees, got {gamma_deg}")
    return (gamma_deg - 90.0) % 180.0 + 90.0


def paper_state_of_gamma(gamma_deg: float) -> str:
    """The state of the group whose gamma (`PAPER_GAMMA_DEG`) is nearest to the folded
    rotation `fold_gamma(gamma_deg)`: GP within 15 degrees of face-on (180), DE1 / DE2 at
    135-165 / 195-225, D1 / D2 beyond (towards edge-on at 90 / 270)."""
    g = fold_gamma(gamma_deg)
    return min(PAPER_GAMMA_DEG, key=lambda s: (abs(PAPER_GAMMA_DEG[s] - g), PAPER_GAMMA_DEG[s]))


# --- The paper's state graph, its Q matrix (Table 1) and its next best views (Table 2) ---

_GP = PAPER_STATES.index("GP")

PAPER_TABLE1 = np.array(
    [
        [0, 80, 64, 80, 0, 0],
        [64, 0, 64, 80, 0, 100],
        [64, 80, 0, 80, 0, 0],
        [64, 80, 64, 0, 0, 100],
        [64, 80, 64, 80, 80, 100],
        [0, 0, 0, 0, 0, 0],
    ],
    dtype=np.float64,
)
"""The paper's Table 1 as printed: Q(s, s') in percent of its largest entry, rows s and
columns s' in `PAPER_STATES` order (the reference a computation must equal)."""
PAPER_TABLE1.flags.writeable = False

PAPER_EDGES = (
    ("DE1", "D1"),
    ("DE1", "DE2"),
    ("DE1", "D2"),
    ("D1", "DE1"),
    ("D1", "DE2"),
    ("D1", "D2"),
    ("D1", "GP"),
    ("DE2", "DE1"),
    ("DE2", "D1"),
    ("DE2", "D2"),
    ("D2", "DE1"),
    ("D2", "D1"),
    ("D2", "DE2"),
    ("D2", "GP"),
    ("ND", "DE1"),
    ("ND", "D1"),
    ("ND", "DE2"),
    ("ND", "D2"),
    ("ND", "ND"),
    ("ND", "GP"),
    ("GP", "GP"),
)
"""The moves s -> s' of the paper's state diagram (Fig. 4), as (s, s') names: the non-zero
entries of Table 1, plus GP -> GP (zero reward; GP is terminal). With rewards only on
entering GP every edge from a state that reaches GP has a non-zero Q, so this is the only
edge set Table 1 allows."""

PAPER_TABLE2 = {"DE1": -30.0, "D1": 60.0, "DE2": 30.0, "D2": -60.0, "ND": 60.0}
"""The paper's Table 2: the stage rotation (degrees, about Z) of the next best view of each
non-terminal state."""

_ND_GAMMA_DEG = PAPER_GAMMA_DEG["GP"] - PAPER_TABLE2["ND"]
# ND (no detection, the default pose 0) has no group angle. Our rule: place it where Table 2's
# ND -> GP rotation (+60) is a difference of angles like every other row, at 180 - 60 = 120.


def paper_rotation(state: str, next_state: str) -> float:
    """The stage rotation (degrees) of the move `state` -> `next_state`:
    `PAPER_GAMMA_DEG[next_state] - PAPER_GAMMA_DEG[state]`. ND has no angle in the paper;
    our rule gives it 120 degrees, where Table 2's ND -> GP rotation (+60) is such a
    difference, so ND -> s' is `PAPER_GAMMA_DEG[s'] - 120` and ND -> ND is 0."""
    gamma = PAPER_GAMMA_DEG | {"ND": _ND_GAMMA_DEG}
    for name, s in (("state", state), ("next_state", next_state)):
        if s not in gamma:
            raise ValueError(f"{name}: expected one of {PAPER_STATES}, got {s!r}")
    return gamma[next_state] - gamma[state]


def _edge_mask() -> np.ndarray:
    mask = np.zeros((len(PAPER_STATES),) * 2, bool)
    for s, t in PAPER_EDGES:
        mask[PAPER_STATES.index(s), PAPER_STATES.index(t)] = True
    return mask


def _abs_rotations() -> np.ndarray:
    return np.array([[abs(paper_rotation(s, t)) for t in PAPER_STATES] for s in PAPER_STATES])


def paper_reward_matrix(goal_reward: float = 100.0) -> Float[Array, "6 6"]:
    """The reward matrix of the paper's state graph in the `graph_mdp` convention: R[s, s']
    = `goal_reward` for a move into GP (eq. 3's R = +100), 0 for any other edge of
    `PAPER_EDGES` (GP -> GP included), -1 where there is no edge; `PAPER_STATES` order."""
    goal_reward = float(goal_reward)
    if not (math.isfinite(goal_reward) and goal_reward > 0):
        raise ValueError(f"goal_reward: expected a finite reward > 0, got {goal_reward}")
    mask = _edge_mask()
    r = np.where(mask, 0.0, -1.0)
    r[:, _GP] = np.where(mask[:, _GP], goal_reward, -1.0)
    r[_GP, _GP] = 0.0
    return jnp.asarray(r, jnp.zeros(()).dtype)


def paper_mdp(
    goal_reward: float = 100.0,
) -> tuple[Float[Array, "6 6 6"], Float[Array, "6 6"], Bool[Array, "6 6"], Bool[Array, " 6"]]:
    """The paper's state graph as an MDP: `graph_mdp(paper_reward_matrix(goal_reward))` and
    GP terminal.

    **Returns:** `(transitions (6, 6, 6), rewards (6, 6), allowed (6, 6), terminal (6,))`
    for `value_iteration` and `q_learning`.
    """
    transitions, rewards, allowed = graph_mdp(paper_reward_matrix(goal_reward))
    terminal = jnp.asarray([s == "GP" for s in PAPER_STATES])
    return transitions, rewards, allowed, terminal


def paper_q(discount: float | Float[ArrayLike, ""] = 0.8) -> Float[Array, "6 6"]:
    """The paper's Table 1 recomputed: the fixed point of eq. 3, Q(s, s') = R + discount
    max_s'' Q(s', s''), on `paper_mdp()` by `value_iteration` (GP terminal), in percent of its
    largest entry (`normalized_q`). With `discount` = 0.8 it equals `PAPER_TABLE1` exactly.

    **Arguments:**

    - `discount`: eta, in [0, 1] (1 is allowed: GP is terminal); may be traced (`jax.vmap`).

    **Returns:** `(6, 6)` Q, rows s and columns s' in `PAPER_STATES` order.
    """
    transitions, rewards, allowed, terminal = paper_mdp()
    result = value_iteration(transitions, rewards, discount, allowed=allowed, terminal=terminal)
    q = normalized_q(result.q)
    if isinstance(result.converged, jax.core.Tracer):  # under jit or vmap: a run-time check
        return eqx.error_if(q, ~result.converged, "paper_q: value iteration did not converge")
    if not bool(result.converged):
        raise RuntimeError(f"paper_q: value iteration did not converge (discount {discount})")
    return q


def _ranked(q, tol: float) -> dict[str, list[tuple[float, str]]]:
    q = np.asarray(q, float)
    if q.shape != (len(PAPER_STATES),) * 2:
        raise ValueError(f"q: expected shape {(len(PAPER_STATES),) * 2}, got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError("q: expected finite values")
    mask, tie = _edge_mask(), tol * max(float(np.max(np.abs(q))), 1e-300)
    out = {}
    for i, s in enumerate(PAPER_STATES):
        if s == "GP":
            continue
        # Decreasing Q; a run of entries each within `tie` of the next is one level, ranked
        # inside by the smallest absolute rotation, then by `PAPER_STATES` order.
        moves = sorted((j for j in range(len(PAPER_STATES)) if mask[i, j]), key=lambda j: -q[i, j])
        level = {moves[0]: 0}
        for prev, j in zip(moves, moves[1:], strict=False):
            level[j] = level[prev] + int(q[i, prev] - q[i, j] > tie)
        order = sorted(moves, key=lambda j: (level[j], abs(paper_rotation(s, PAPER_STATES[j])), j))
        out[s] = [(paper_rotation(s, PAPER_STATES[j]), PAPER_STATES[j]) for j in order]
    return out


def paper_rotations_ranked(
    q: Float[ArrayLike, "6 6"], tol: float = 1e-9
) -> dict[str, list[tuple[float, str]]]:
    """The moves of each non-terminal state, best first: `(rotation in degrees, next state)`
    along the edges of `PAPER_EDGES`, in decreasing Q(s, s'). Ties (entries within `tol`
    times the largest |Q|) are broken by our rule, not the paper's: the smallest absolute
    rotation (`paper_rotation`) first, then `PAPER_STATES` order. The inspection takes the
    next entry when the first leads to a stage position already seen.

    **Arguments:**

    - `q`: `(6, 6)` Q, rows s and columns s' in `PAPER_STATES` order (e.g. `paper_q()`).
    - `tol`: relative tolerance of a tie.

    **Returns:** a dict state -> list of `(rotation_deg, next_state)`.
    """
    return _ranked(q, tol)


def paper_policy(q: Float[ArrayLike, "6 6"], tol: float = 1e-9) -> dict[str, tuple[str, float]]:
    """The next best view of each non-terminal state, argmax_s' Q(s, s') over `PAPER_EDGES`
    (Table 1's max column), with ties broken by our rule: the smallest absolute rotation
    (`paper_rotation`; e.g. DE1 -> D1 at -30 degrees before D2 at +90). `paper_policy(
    paper_q())` gives the paper's Table 2.

    **Arguments:** as `paper_rotations_ranked`.

    **Returns:** a dict state -> `(next_state, rotation_deg)`.
    """
    return {s: (moves[0][1], moves[0][0]) for s, moves in _ranked(q, tol).items()}


def paper_route(
    q: Float[ArrayLike, "6 6"], start: str = "DE1", tol: float = 1e-9
) -> tuple[tuple[str, ...], tuple[float, ...]]:
    """The states visited from `start` following `paper_policy(q)` until GP, and the stage
    rotations taken (the paper's worked example: DE1 -(-30)-> D1 -(+60)-> GP).

    **Returns:** `(states, rotations_deg)`, one rotation fewer than states. Raises
    `ValueError` when the policy cycles without reaching GP.
    """
    if start not in PAPER_STATES:
        raise ValueError(f"start: expected one of {PAPER_STATES}, got {start!r}")
    policy = paper_policy(q, tol)
    states, rotations = [start], []
    while states[-1] != "GP":
        nxt, rotation = policy[states[-1]]
        if nxt in states:
            route = " -> ".join([*states, nxt])
            raise ValueError(f"q: the policy cycles without reaching GP ({route})")
        states.append(nxt)
        rotations.append(rotation)
    return tuple(states), tuple(rotations)


@jax.jit
def _ablation(transitions, rewards, allowed, terminal, tie_key, discounts, tol, max_iterations):
    def one(discount):
        result = _value_iteration(
            transitions, rewards, allowed, terminal, discount, tol, max_iterations
        )
        q = normalized_q(result.q)
        top = jnp.max(jnp.where(allowed, q, -jnp.inf), axis=-1, keepdims=True)
        scale = jnp.maximum(jnp.max(jnp.abs(q)), jnp.finfo(q.dtype).tiny)
        best = allowed & (top - q <= 1e-9 * scale)
        next_state = jnp.argmin(jnp.where(best, tie_key, jnp.iinfo(tie_key.dtype).max), axis=-1)
        return q, next_state, result.converged

    return jax.vmap(one)(discounts)


def discount_ablation(
    discounts: Float[ArrayLike, " d"],
) -> tuple[Float[Array, "d 6 6"], Int[Array, "d 6"]]:
    """Table 1 and its policy for D discounts eta at once (one `jax.vmap` of value iteration
    of eq. 3 on `paper_mdp()`, GP terminal).

    **Arguments:**

    - `discounts`: `(D,)` values of eta in [0, 1].

    **Returns:**

    `(q, next_state)`: `(D, 6, 6)` Q in percent of its largest entry (as `paper_q`) and
    `(D, 6)` the index in `PAPER_STATES` of each state's next best view (`paper_policy`'s
    tie rule; GP's is GP, its only edge).
    """
    transitions, rewards, allowed, terminal = paper_mdp()
    if jnp.ndim(discounts) != 1 or jnp.shape(discounts)[0] == 0:
        raise ValueError(
            f"discounts: expected a non-empty 1-D array, got shape {jnp.shape(discounts)}"
        )
    if not isinstance(discounts, jax.core.Tracer):  # NumPy: concrete under jit as well
        known = np.asarray(discounts, float)
        if not np.all((known >= 0) & (known <= 1)):
            raise ValueError(f"discounts: expected values in [0, 1], got {known}")
    discounts = jnp.asarray(discounts, rewards.dtype)
    n = len(PAPER_STATES)
    tie_key = jnp.asarray(
        np.rint(_abs_rotations()).astype(np.int32) * n + np.arange(n, dtype=np.int32)
    )
    q, next_state, converged = _ablation(
        transitions,
        rewards,
        allowed,
        terminal,
        tie_key,
        discounts,
        jnp.asarray(1e-10, rewards.dtype),
        jnp.asarray(10_000),
    )
    if isinstance(converged, jax.core.Tracer):  # under jit or vmap: a run-time check
        message = "discount_ablation: value iteration did not converge"
        return eqx.error_if(q, ~jnp.all(converged), message), next_state
    if not bool(jnp.all(converged)):
        raise RuntimeError("discount_ablation: value iteration did not converge")
    return q, next_state
