# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Q-learning of the next best view: Table 1, the discount, the rewards
#
# The paper picks the next view by Q-learning over its pose states (sec. 3.2): DE1, D1, DE2,
# D2 (detections in poses that are not good), ND (no detection) and GP (the good pose, where
# the inspection ends). An action is a move s -> s' along an edge of the state diagram
# (Fig. 4), the reward is R = 100 for a move into GP and 0 otherwise, and Q is the fixed
# point of eq. 3, Q(s, s') = R + eta max Q(s', s''), eta = 0.8. This notebook recomputes
# Table 1 by value iteration and by eq. 2 from sampled episodes, turns the discount eta over
# [0, 1] in one vmapped call, tries other rewards, and learns the transitions from stage
# scans of the digital twin's handgun, beside the paper's diagram.
#
# Everything here is a few small JAX calls; `XRAYJAX_SMALL=1` makes the grids coarser and
# the samples fewer.

# %%
import os

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

from xrayjax import active, pipelines, plot, sim

jax.config.update("jax_enable_x64", True)
SMALL = os.environ.get("XRAYJAX_SMALL") == "1"
STATES = active.PAPER_STATES
GP, ND = STATES.index("GP"), STATES.index("ND")


def table(q, fmt="{:5.0f}"):
    """Q(s, s') with the paper's row and column order."""
    lines = ["s \\ s'  " + " ".join(f"{s:>5}" for s in STATES)]
    for s, row in zip(STATES, np.asarray(q), strict=True):
        lines.append(f"{s:>6}  " + " ".join(fmt.format(v) for v in row))
    return "\n".join(lines)


# %% [markdown]
# ## The paper's state graph
# Table 1 fixes the graph: with rewards only on entering GP, every move from a state that can
# reach GP has a non-zero Q, so the moves with a non-zero entry are exactly the edges
# (`active.PAPER_EDGES`), plus GP -> GP (GP is terminal). The reward matrix writes an edge's
# reward and -1 where there is no edge; `active.graph_mdp` turns it into an MDP whose actions
# are the next states. Each edge is a stage rotation (`active.paper_rotation`: D1 = 120,
# DE1 = 150, GP = 180, DE2 = 210, D2 = 240 degrees; ND placed at 120).

# %%
reward_matrix = np.asarray(active.paper_reward_matrix())
print("reward matrix R[s, s'] (-1: no edge)")
print(table(reward_matrix))

angle = dict(active.PAPER_GAMMA_DEG)
fig, ax = plt.subplots(figsize=(6.2, 3.4))
where = {s: (angle[s], 1.0) for s in angle} | {"ND": (120.0, -0.2)}
for s, t in active.PAPER_EDGES:
    if s == t:
        continue
    (x0, y0), (x1, y1) = where[s], where[t]
    bend = 0.25 if x1 > x0 else -0.25
    ax.annotate(
        "",
        (x1, y1),
        (x0, y0),
        arrowprops=dict(
            arrowstyle="->",
            color="tab:red" if t == "GP" else "0.5",
            connectionstyle=f"arc3,rad={bend}",
            shrinkA=12,
            shrinkB=12,
        ),
    )
for s, (x, y) in where.items():
    ax.text(x, y, s, ha="center", va="center", fontsize=10, bbox=dict(boxstyle="circle", fc="w"))
ax.set_xlim(100, 260)
ax.set_ylim(-0.8, 1.8)
ax.set_yticks([])
ax.set_xlabel("gamma of the state's group (deg)")
ax.set_title("the paper's state diagram (red: moves into GP, reward 100)")
fig.tight_layout()

# %% [markdown]
# ## Table 1 by value iteration (eq. 3) and by sampled Q-learning (eq. 2)
# Value iteration sweeps eq. 3 from Q = 0 until no entry moves; `normalized_q` prints Q in
# percent of its largest entry, as the paper does. Eq. 2 with learning rate alpha = 1 is
# eq. 3 applied along sampled episodes (uniform starts and moves): with deterministic moves
# it reaches the same fixed point once every edge has been updated after its successors.

# %%
transitions, rewards, allowed, terminal = active.paper_mdp()
vi = active.value_iteration(transitions, rewards, 0.8, allowed=allowed, terminal=terminal)
q_vi = np.asarray(active.normalized_q(vi.q))
print(f"value iteration: {int(vi.iterations)} sweeps, converged {bool(vi.converged)}")
print(table(q_vi))
print("equal to the paper's Table 1:", np.array_equal(q_vi, active.PAPER_TABLE1))

sampled = active.q_learning(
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
q_eq2 = np.asarray(active.normalized_q(sampled.q))
print(
    "eq. 2 (alpha = 1, 400 episodes) equal to Table 1:", np.array_equal(q_eq2, active.PAPER_TABLE1)
)

# %% [markdown]
# How many episodes does eq. 2 need? One `jax.vmap` over random keys runs many learners at
# once; an exact Table 1 needs every edge updated after the edges that follow it. With a
# learning rate alpha < 1 the update only approaches the fixed point (error falling
# geometrically), so it is never exactly Table 1.

# %%
n_keys = 32 if SMALL else 256
keys = jax.random.split(jax.random.key(1), n_keys)


def learner(key, episodes, alpha):
    result = active.q_learning(
        key,
        transitions,
        rewards,
        0.8,
        allowed=allowed,
        terminal=terminal,
        alpha=alpha,
        episodes=episodes,
        steps=20,
    )
    return active.normalized_q(result.q)


# Compiled once per number of episodes (a static length); alpha is traced.
for episodes in (400,) if SMALL else (25, 100, 400):
    for alpha in (1.0, 0.5):
        qs = np.asarray(jax.vmap(learner, in_axes=(0, None, None))(keys, episodes, alpha))
        exact = np.mean([np.array_equal(q, active.PAPER_TABLE1) for q in qs])
        error = np.abs(qs - active.PAPER_TABLE1).max(axis=(1, 2))
        print(
            f"{episodes:4d} episodes, alpha {alpha}: exact Table 1 in {exact:5.1%} of "
            f"{n_keys} runs, median largest error {np.median(error):6.3f}"
        )

# %% [markdown]
# ## The discount eta
# `active.discount_ablation` runs value iteration for many eta in one vmapped call and returns
# Q and the next best view of each state (ties broken by the smallest rotation, our rule). On
# this graph Q has a closed form: 100 for a move into GP and 100 eta^k for a move whose
# shortest continuation to GP takes k more moves (DE1 -> D1: k = 1; D1 -> DE1: k = 2).

# %%
etas = np.linspace(0.0, 1.0, 21 if SMALL else 101)
q_eta, next_eta = (np.asarray(a) for a in active.discount_ablation(etas))
DE1, D1 = STATES.index("DE1"), STATES.index("D1")
closed = np.allclose(q_eta[:, DE1, D1], 100 * etas) and np.allclose(
    q_eta[:, D1, DE1], 100 * etas**2
)
print("Q(DE1, D1) = 100 eta and Q(D1, DE1) = 100 eta^2 for every eta:", closed)
table2 = [STATES.index(active.paper_policy(active.PAPER_TABLE1)[s][0]) for s in STATES[:5]]
agrees = np.all(next_eta[:, :5] == np.asarray(table2), axis=1)
print(f"next best views equal Table 2 for eta in [0, {etas[agrees].max():.2f}]; at eta = 1:")
print({s: STATES[int(n)] for s, n in zip(STATES[:5], next_eta[-1, :5], strict=True)})

fig = plot.discount_ablation_figure(etas, q_eta, next_eta, title="Table 1 against the discount eta")

# %% [markdown]
# At eta = 1 every move is worth 100 and the smallest rotation sends D1 back to DE1: it is the
# discount that makes the shortest route to GP the best. Value iteration is differentiable in
# eta (forward mode: it runs a `while_loop`); the derivative of the raw Q(DE1, D1) = 100 eta is
# 100 at every eta:

# %%
dq = jax.jacfwd(
    lambda eta: (
        active.value_iteration(transitions, rewards, eta, allowed=allowed, terminal=terminal).q
    )
)(0.8)
print("dQ/d eta at eta = 0.8 (raw Q):")
print(table(dq, "{:5.0f}"))

# %% [markdown]
# ## Other rewards
# (a) The scale of the goal reward does not matter: Q is linear in the rewards and Table 1 is
# printed in percent. (b) A cost per move (another view to take) can replace the discount:
# with eta = 1 and a cost c > 0 on every move not into GP, the shortest route wins again.
# One vmapped call of value iteration over the cost (the rewards are traced).

# %%
t1, r1, a1, term1 = active.paper_mdp(goal_reward=1.0)
q_unit = active.value_iteration(t1, r1, 0.8, allowed=a1, terminal=term1).q
same = np.allclose(np.asarray(active.normalized_q(q_unit)), active.PAPER_TABLE1, rtol=0, atol=1e-12)
print("goal reward 1 instead of 100, the same Table 1 (up to rounding):", same)

edges = reward_matrix != -1.0
into_gp = edges & (np.arange(6) == GP)[None, :]
into_gp[GP, GP] = False  # GP -> GP: the terminal's own edge, reward 0
costs = np.linspace(0.0, 50.0, 11 if SMALL else 51)


@jax.jit
def q_with_cost(costs, transitions, allowed, terminal):
    def one(cost):
        r = jnp.where(jnp.asarray(into_gp), 100.0, -cost)
        r = r.at[GP, GP].set(0.0)
        return active.value_iteration(transitions, r, 1.0, allowed=allowed, terminal=terminal).q

    return jax.vmap(one)(costs)


q_cost = np.asarray(q_with_cost(costs, transitions, allowed, terminal))
for c, q in zip(costs[:: max(1, len(costs) // 5)], q_cost[:: max(1, len(costs) // 5)], strict=True):
    try:
        route = " -> ".join(active.paper_route(q, "DE1")[0])
    except ValueError:
        route = "cycles, never reaches GP"
    policy = {s: n for s, (n, _) in active.paper_policy(q).items()}
    print(f"eta 1, cost {c:4.1f}: route from DE1 {route}; policy {policy}")

# %% [markdown]
# ## A diagram learned on the twin, beside the paper's
# The paper's diagram is drawn by hand. On the digital twin the transitions can be measured:
# turn the handgun (alone) on the stage in 10 degree steps, starting from each of the paper's
# reference orientations (alpha, beta) of its pose database, and record the true state of
# every view (`pipelines.paper_view_state`: the group of the gamma of the view's pose). The
# counts of where each rotation leads give P[s, a, s'] (`active.transition_counts`; from ND,
# "no pose known", a rotation leads anywhere); with the paper's rewards (100 on entering GP,
# no cost per move, eta = 0.8) value iteration gives Q over (state, rotation).

# %%
rig = sim.Rig()
alone = sim.make_scene([], threat=sim.procedural_threat("handgun"), threat_name="handgun")
step = 10.0
rotations = (-30.0, 30.0, -60.0, 60.0, -90.0, 90.0, -120.0, 120.0)  # ties: the smaller first
alphas = (150.0, 180.0) if SMALL else pipelines.PAPER_ALPHAS_DEG
betas = pipelines.PAPER_BETAS_DEG
scans = []
for alpha in alphas:
    for beta in betas:
        scene = sim.paper_pose_scene(alone, rig, alpha, beta, 180.0)
        scans.append(
            [
                STATES.index(pipelines.paper_view_state(scene, rig, np.deg2rad(g)))
                for g in np.arange(0.0, 360.0, step)
            ]
        )
scans = np.asarray(scans)
counts = active.transition_counts(scans, step, rotations, len(STATES), unknown_state=ND)
twin = active.state_diagram(counts, STATES, rotations, step_cost=0.0, discount=0.8)
q_twin = np.asarray(active.normalized_q(twin.learn().q))
print(f"{len(scans)} scans of {scans.shape[1]} views; twin-learned next best views:")
print(twin.policy(q_twin))

# The paper's Table 1 in the same layout: the entry of the move s -> s' under its rotation.
q_paper = np.full((len(STATES), len(rotations)), np.nan)
for s, t in active.PAPER_EDGES:
    r = active.paper_rotation(s, t)
    if r in rotations:
        q_paper[STATES.index(s), rotations.index(r)] = active.PAPER_TABLE1[
            STATES.index(s), STATES.index(t)
        ]
print("the paper's next best views (Table 2):", active.PAPER_TABLE2)

order = np.argsort(rotations)  # columns shown in increasing rotation
shown = np.where(np.asarray(twin.allowed) & ~np.asarray(twin.terminal)[:, None], q_twin, np.nan)
fig, axes = plt.subplots(1, 2, figsize=(11, 3.4))
for ax, q, name in zip(
    axes, (q_paper, shown), ("the paper's Table 1", "learned on the twin"), strict=True
):
    q = q[:, order]
    ax.imshow(q, cmap="viridis", vmin=0, vmax=100)
    ax.set_xticks(range(len(rotations)), [f"{rotations[j]:+g}" for j in order])
    ax.set_yticks(range(len(STATES)), STATES)
    ax.set_xlabel("rotation (deg)")
    ax.set_title(f"Q(s, rotation), {name}", fontsize=9)
    for i in range(len(STATES)):
        for j in range(len(rotations)):
            if np.isfinite(q[i, j]):
                ax.text(j, i, f"{q[i, j]:.0f}", ha="center", va="center", color="w", fontsize=7)
fig.tight_layout()
same = [s for s in STATES[:5] if twin.policy(q_twin)[s] == active.PAPER_TABLE2[s]]
print("states whose twin-learned rotation is Table 2's:", same)

# %% [markdown]
# On the twin a state covers 30 to 50 degrees of the stage and each scan starts at another
# phase, so a rotation leads to several next states (D1 +60 reaches GP in about 70% of the
# views). D1 and D2 take Table 2's rotations. DE1 and DE2 go straight to GP (+30 / -30: their
# groups lie 30 degrees from face-on), a move the paper's diagram does not have (Table 1 has
# no DE1 -> GP or DE2 -> GP edge: it routes them through D1 and D2). From ND nothing is known
# of the pose and every rotation is worth the same; the tie goes to the smallest.
#
# The check of this notebook: Table 1 recomputed equals the printed one, by value iteration
# and by eq. 2; the discount's closed form holds and below eta = 1 the policy is Table 2's.

# %%
assert np.array_equal(q_vi, active.PAPER_TABLE1)
assert np.array_equal(q_eq2, active.PAPER_TABLE1)
assert np.array_equal(np.asarray(active.paper_q()), active.PAPER_TABLE1)
assert closed and agrees[:-1].all()
print("Table 1 recomputed equals the paper's.")
