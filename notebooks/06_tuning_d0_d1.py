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
# # Epipolar (d0) and trifocal (d1) distances on the digital twin
#
# The paper eliminates false alarms with two multi-view constraints: a detection in view i
# and one in view j belong to the same object only if the second lies near the epipolar
# line of the first (d0, eq. 5); with a third view k, the point transferred from (i, j) by
# the trifocal tensor must lie near the detection in k (d1, eq. 6). This notebook measures
# both on the twin's rotation stage: how they grow with localisation noise, how they depend
# on the rotation between views, and how many random false alarms they let through.
#
# Set `XRAYJAX_SMALL=1` for a quick run.

# %%
import os

import jax
import matplotlib.pyplot as plt
import numpy as np

from xrayjax import active, geometry as xg, sim

jax.config.update("jax_enable_x64", True)
SMALL = os.environ.get("XRAYJAX_SMALL") == "1"
rng = np.random.default_rng(0)
rig = sim.Rig()
H, W = rig.image_shape
print(f"views of {W} x {H} px")


def camera(gamma_deg):
    return np.asarray(rig.projection(np.deg2rad(gamma_deg)))


def project(P, X):
    x = np.c_[X, np.ones(len(X))] @ P.T
    return x[:, :2] / x[:, 2:]


# %% [markdown]
# ## Epipolar lines of a rotation stage
# The source turns about the stage's vertical axis, so the baseline between two views is
# horizontal: the epipolar lines are nearly horizontal, and d0 measures mostly the vertical
# mismatch of two detections. A horizontal localisation error is invisible to d0; the
# third view (d1) catches it.

# %%
X = rng.uniform(-80, 80, size=(6, 3))
P1, P2 = camera(0.0), camera(20.0)
F = xg.fundamental_from_projections(P1, P2)
x1, x2 = project(P1, X), project(P2, X)
fig, ax = plt.subplots(figsize=(5, 4))
for p, q in zip(x1, x2, strict=True):
    a, b, c = np.asarray(xg.epipolar_line(F, p))
    xs = np.array([0, W])
    ax.plot(xs, -(a * xs + c) / b, lw=0.8)
    ax.plot(*q, "o")
ax.set_xlim(0, W)
ax.set_ylim(H, 0)
ax.set_title("epipolar lines in view 2 (20 deg) of six points of view 1")
print(
    "d0 of the true pairs (px):",
    np.asarray(jax.vmap(xg.epipolar_distance, (None, 0, 0))(F, x1, x2)).round(6),
)

# %% [markdown]
# ## d0 and d1 against localisation noise
# Detections are centres of boxes, not projections of one point; model their error as
# Gaussian noise of standard deviation sigma and compare with random false alarms.

# %%
n = 200 if SMALL else 1000
sigmas = (0.5, 2.0, 5.0, 10.0)
gammas = (0.0, 20.0, 40.0)
Ps = np.stack([camera(g) for g in gammas])
T = xg.trifocal_from_projections(*Ps)
F01 = xg.fundamental_from_projections(Ps[0], Ps[1])
X = rng.uniform(-80, 80, size=(n, 3))
clean = [project(P, X) for P in Ps]
d0_fn = jax.vmap(xg.epipolar_distance, (None, 0, 0))
d1_fn = jax.vmap(xg.trifocal_distance, (None, 0, 0, 0))
rows = []
for sigma in sigmas:
    noisy = [c + rng.normal(scale=sigma, size=c.shape) for c in clean]
    false = rng.uniform([0, 0], [W, H], size=(n, 2))
    d0_true = np.asarray(d0_fn(F01, noisy[0], noisy[1]))
    d0_false = np.asarray(d0_fn(F01, noisy[0], false))
    d1_true = np.asarray(d1_fn(T, noisy[0], noisy[1], noisy[2]))
    d1_false = np.asarray(d1_fn(T, noisy[0], noisy[1], false))
    rows.append((sigma, d0_true, d0_false, d1_true, d1_false))
    print(
        f"sigma {sigma:4.1f} px: d0 median true {np.median(d0_true):6.2f}, false {np.median(d0_false):6.1f};"
        f" d1 median true {np.median(d1_true):6.2f}, false {np.median(d1_false):6.1f}"
    )

# %%
fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
bins = np.logspace(-2, 3, 51)
for sigma, d0t, _, d1t, _ in rows:
    axes[0].hist(d0t, bins=bins, histtype="step", label=f"true, sigma {sigma:g}")
    axes[1].hist(d1t, bins=bins, histtype="step", label=f"true, sigma {sigma:g}")
axes[0].hist(rows[-1][2], bins=bins, color="gray", alpha=0.4, label="false alarm")
axes[1].hist(rows[-1][4], bins=bins, color="gray", alpha=0.4, label="false alarm")
for ax, name in zip(axes, ("d0 (eq. 5)", "d1 (eq. 6)"), strict=True):
    ax.set_xscale("log")
    ax.set_xlabel(f"{name}, px")
    ax.legend(fontsize=7)
fig.tight_layout()

# %% [markdown]
# ## What the tolerances let through
# For each tolerance eps: the share of true correspondences kept and of random false
# alarms accepted, for d0 alone and d1 alone (sigma = 5 px). d1 rejects far more false
# alarms at the same recall, because it also constrains the direction along the epipolar
# line.

# %%
sigma, d0t, d0f, d1t, d1f = rows[2]
eps = np.array([2, 5, 10, 15, 20, 30, 50])
print("eps (px) | d0: true kept, false accepted | d1: true kept, false accepted")
for e in eps:
    print(
        f"{e:8d} | {np.mean(d0t < e):5.2f}, {np.mean(d0f < e):5.2f}"
        f"                | {np.mean(d1t < e):5.2f}, {np.mean(d1f < e):5.2f}"
    )

# %% [markdown]
# ## The rotation between views
# How d1 of true points (2 px noise) and of random false alarms changes as the step between
# the three views grows.

# %%
steps = (5.0, 10.0, 20.0, 40.0) if SMALL else (2.0, 5.0, 10.0, 20.0, 40.0, 60.0)
for step in steps:
    Ps = np.stack([camera(g) for g in (0.0, step, 2 * step)])
    T = xg.trifocal_from_projections(*Ps)
    noisy = [project(P, X) + rng.normal(scale=2.0, size=(n, 2)) for P in Ps]
    false = rng.uniform([0, 0], [W, H], size=(n, 2))
    d1t = np.asarray(d1_fn(T, noisy[0], noisy[1], noisy[2]))
    d1f = np.asarray(d1_fn(T, noisy[0], noisy[1], false))
    print(
        f"step {step:4.0f} deg: d1 median true {np.median(d1t):6.2f} px, false {np.median(d1f):6.1f} px"
    )

# %% [markdown]
# The transfer through the line perpendicular to the epipolar line stays well conditioned
# even for small steps: d1 of true points hardly depends on the step here, and random false
# alarms stay far off. The same consistency test in one call, over all pairs and triples
# of views (a false alarm can still survive when it happens to fit a triple):

# %%
views = (0.0, 20.0, 40.0, 60.0)
Ps = np.stack([camera(g) for g in views])
Xs = rng.uniform(-80, 80, size=(2, 3))
centres = [
    np.r_[
        project(P, Xs) + rng.normal(scale=1.0, size=(2, 2)),
        rng.uniform([0, 0], [W, H], size=(3, 2)),
    ]
    for P in Ps
]
xs, valid = active.pad_detections(centres, n=5)
out = active.multiview_consistency(Ps, xs, valid, eps0=5.0, eps1=8.0)
print("kept (rows: views; first two columns are the real objects):")
print(np.asarray(out.keep).astype(int))
