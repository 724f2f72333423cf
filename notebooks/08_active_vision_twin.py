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
# # The next best view by Q-learning, on the digital twin
#
# The paper's inspection moves between pose states (good pose GP, intermediate D1/D2,
# near edge-on DE1/DE2, not detected ND) by rotating the bag; the Q matrix says which
# rotation to take from each state. Here the transition model comes from stage scans of a
# twin threat, Q from value iteration (and from sampled Q-learning, which reaches the same
# matrix), and the loop runs on twin renders with an oracle detector (the threat's true box
# plus random false alarms), so the policy and the multi-view validation can be studied
# apart from the detector. The states here are those of the visibility of the threat
# (`detection.pose_state`), the actions the seven rotations of `active.ACTIONS_DEG` and the
# loop `active.inspect`, our earlier variant of the paper's: notebook 04 has the paper's
# own diagram (Table 1) and notebook 05 its loop (`active.paper_inspect`) with the twin's
# detector. `XRAYJAX_SMALL=1` shrinks the work.

# %%
import os

import jax
import matplotlib.pyplot as plt
import numpy as np

from xrayjax import active, evaluation, plot, sim
from xrayjax.detection import pose_state

jax.config.update("jax_enable_x64", True)
SMALL = os.environ.get("XRAYJAX_SMALL") == "1"
rig = sim.Rig()
threat = sim.make_scene([], threat=sim.procedural_threat("handgun"), threat_name="handgun")

# %% [markdown]
# ## States along stage scans of the threat alone
# The visibility (projected area relative to face-on) and the side of face-on give the
# state at every stage angle (`pose_state`); scans at a few tilts make the transition model.

# %%
step = 10.0
gammas = np.arange(0.0, 360.0, step)
tilts = (0.0,) if SMALL else (-20.0, -10.0, 0.0, 10.0, 20.0)
scans, vis0 = [], None
for tilt in tilts:
    vis = np.array(
        [float(sim.visibility(threat, rig, np.deg2rad(g), np.deg2rad(tilt))) for g in gammas]
    )
    vis0 = vis if tilt == 0.0 else vis0
    scans.append(
        [
            active.STATES.index(pose_state(np.deg2rad(g), v))
            for g, v in zip(gammas, vis, strict=True)
        ]
    )
scans = np.asarray(scans)
fig, ax = plt.subplots(figsize=(7, 2.6))
ax.plot(gammas, vis0, label="visibility (tilt 0)")
ax.plot(gammas, np.abs(np.cos(np.deg2rad(gammas))), "--", label="|cos gamma| (a thin plate)")
ax.set_xlabel("stage angle (deg)")
ax.legend(fontsize=8)
print("states at tilt 0:", " ".join(active.STATES[s] for s in scans[tilts.index(0.0)]))

# %% [markdown]
# ## Transition model, rewards and the Q matrix
# P[s, a, s'] counts where each rotation leads; R = 100 P(GP) - 1 per rotation; GP ends
# the inspection; discount 0.8.

# %%
counts = active.transition_counts(
    scans, step, active.ACTIONS_DEG, len(active.STATES), unknown_state=5
)
diagram = active.state_diagram(counts)
vi = diagram.learn()
print(f"value iteration: {int(vi.iterations)} sweeps, converged {bool(vi.converged)}")
print(diagram.table(vi.q))
print("next best view:", diagram.policy(vi.q))
plot.plot_q_matrix(
    np.where(np.asarray(diagram.terminal)[:, None], 0.0, vi.q), diagram.states, diagram.actions_deg
)

# %% [markdown]
# Sampled Q-learning (random starts and actions, learning rate 1/n for the n-th update of a
# pair) approaches the same matrix; the rows of the terminal state stay 0 (episodes end
# there). Ties in Q* (two rotations equally good) make the greedy action itself unstable,
# so the check is whether the learned greedy action is optimal under Q*.

# %%
episodes = (2000,) if SMALL else (1000, 5000, 20000)
live = ~np.asarray(diagram.terminal)
q_star = np.asarray(vi.q)
for n in episodes:
    ql = active.q_learning(
        jax.random.key(0),
        diagram.transitions,
        diagram.rewards,
        diagram.discount,
        allowed=diagram.allowed,
        terminal=diagram.terminal,
        alpha=1.0,
        decay=1.0,
        episodes=n,
        steps=6,
    )
    err = np.max(np.abs(np.asarray(ql.q) - q_star)[live])
    greedy = np.asarray(active.greedy_policy(ql.q, diagram.allowed))
    best = np.where(np.asarray(diagram.allowed), q_star, -np.inf).max(axis=1)
    optimal = bool(np.all(q_star[np.arange(len(greedy)), greedy][live] >= best[live] - 1e-9))
    print(
        f"{n:6d} episodes: max |Q - Q*| = {err:.3f} (max Q* {q_star.max():.1f}), greedy optimal: {optimal}"
    )


# %% [markdown]
# ## Inspections of a twin bag with an oracle detector
# The oracle returns the threat's true box where its visibility exceeds 0.3, and two random
# false alarms in every view; the pose state is the true one. Q-active reaches a good pose;
# validation removes the false alarms that have no partner in the other views.

# %%
bag = sim.make_bag(jax.random.key(2101), threat="handgun", textures="procedural")
H, W = rig.image_shape
rng = np.random.default_rng(1)
images, face = [], None
coarse = gammas[::2] if SMALL else gammas  # small: 20 degree steps
scan = np.array([float(sim.visibility(bag, rig, np.deg2rad(g))) for g in coarse])
face = float(coarse[np.argmax(scan)])  # the stage angle where the threat faces the source


def view(gamma_deg):
    g = np.deg2rad(gamma_deg)
    image = np.asarray(sim.render(bag, rig, g, jax.random.key(int(gamma_deg) % 360), quantize=True))
    images.append(image)
    return gamma_deg, np.asarray(rig.projection(g))


def detector(gamma_deg):
    g = np.deg2rad(gamma_deg)
    boxes, scores = [], []
    if float(sim.visibility(bag, rig, g)) > 0.3:
        boxes.append(np.asarray(sim.threat_box(bag, rig, g), float))
        scores.append(2.0)
    for _ in range(2):
        c = rng.uniform([40, 40], [W - 40, H - 40])
        boxes.append(np.r_[c - 30, c + 30])
        scores.append(1.0)
    return np.asarray(boxes), np.asarray(scores), gamma_deg


def pose(gamma_deg):
    g = np.deg2rad(gamma_deg)
    return pose_state(g - np.deg2rad(face), float(sim.visibility(bag, rig, g))), 0.0


start = (face + 70.0) % 360.0
config = active.InspectionConfig(relative=0.1)
result = active.inspect(view, detector, pose, diagram, vi.q, start, config)
print(result.summary())
truths = [
    np.asarray(sim.threat_box(bag, rig, np.deg2rad(s.gamma_deg)), float) for s in result.steps
]
fig = plot.plot_inspection(result, images, truths, title="Q-active, oracle detector")

# %% [markdown]
# The check: the inspection ends on the threat, and every detection it keeps in its last
# view is the threat (a_o > 0.5 with the ground truth): validation dropped the false alarms.

# %%
assert result.threat, "the inspection found nothing"
last = np.asarray(sim.threat_box(bag, rig, np.deg2rad(result.steps[result.final_view].gamma_deg)))
a_o = np.asarray(evaluation.iou_matrix(result.final_boxes, last[None]))[:, 0]
assert np.all(a_o > 0.5), a_o
print(f"{len(a_o)} final detection(s), a_o {np.round(a_o, 2)}")
