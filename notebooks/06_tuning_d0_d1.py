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
# # Tuning d0, d1 and the score threshold
#
# The paper eliminates false alarms with two multi-view constraints: a detection in view i
# and one in view j belong to the same object only if the second lies near the epipolar
# line of the first (d0, eq. 5); with a third view k, the point transferred from (i, j) by
# the trifocal tensor must lie near the detection in k (d1, eq. 6). The paper gives no
# values for the two tolerances, nor for the detector's score threshold. This notebook
# measures d0 and d1 on the twin's rotation stage (how they grow with localisation noise and
# with the rotation between views), then chooses the tolerances and the threshold: Pr / Re /
# F1 over whole grids of them, computed in one vmapped call from cached detections, on twin
# sequences and on GDXray's calibrated castings sequence C0001 with injected false alarms.
#
# Set `XRAYJAX_SMALL=1` for a quick run; the C0001 part needs `XRAYJAX_GDXRAY`.

# %%
import hashlib
import json
import os

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

from xrayjax import active, detection, evaluation, geometry as xg, pipelines, sim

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


# One compiled function each, batched over points.
d0_fn = jax.jit(jax.vmap(xg.epipolar_distance, (None, 0, 0)))
d1_fn = jax.jit(jax.vmap(xg.trifocal_distance, (None, 0, 0, 0)))
lines_fn = jax.jit(jax.vmap(xg.epipolar_line, (None, 0)))
fundamental = jax.jit(xg.fundamental_from_projections)
trifocal = jax.jit(xg.trifocal_from_projections)

# %% [markdown]
# ## Epipolar lines of a rotation stage
# The source turns about the stage's vertical axis, so the baseline between two views is
# horizontal: the epipolar lines are nearly horizontal, and d0 measures mostly the vertical
# mismatch of two detections. A horizontal localisation error is invisible to d0; the
# third view (d1) catches it.

# %%
X = rng.uniform(-80, 80, size=(6, 3))
P1, P2 = camera(0.0), camera(20.0)
F = fundamental(P1, P2)
x1, x2 = project(P1, X), project(P2, X)
fig, ax = plt.subplots(figsize=(5, 4))
for (a, b, c), q in zip(np.asarray(lines_fn(F, x1)), x2, strict=True):
    xs = np.array([0, W])
    ax.plot(xs, -(a * xs + c) / b, lw=0.8)
    ax.plot(*q, "o")
ax.set_xlim(0, W)
ax.set_ylim(H, 0)
ax.set_title("epipolar lines in view 2 (20 deg) of six points of view 1")
print("d0 of the true pairs (px):", np.asarray(d0_fn(F, x1, x2)).round(6))

# %% [markdown]
# ## d0 and d1 against localisation noise
# Detections are centres of boxes, not projections of one point; model their error as
# Gaussian noise of standard deviation sigma and compare with random false alarms.

# %%
n = 200 if SMALL else 1000
sigmas = (0.5, 2.0, 5.0, 10.0)
Ps = np.stack([camera(g) for g in (0.0, 20.0, 40.0)])
T = trifocal(*Ps)
F01 = fundamental(Ps[0], Ps[1])
X = rng.uniform(-80, 80, size=(n, 3))
clean = [project(P, X) for P in Ps]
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
# For each tolerance eps: the share of true correspondences kept and of random false
# alarms accepted, for d0 alone and d1 alone (sigma = 5 px). d1 rejects far more false
# alarms at the same recall, because it also constrains the direction along the epipolar
# line.

# %%
sigma, d0t, d0f, d1t, d1f = rows[2]
print("eps (px) | d0: true kept, false accepted | d1: true kept, false accepted")
for e in (2, 5, 10, 15, 20, 30, 50):
    print(
        f"{e:8d} | {np.mean(d0t < e):5.2f}, {np.mean(d0f < e):5.2f}"
        f"                | {np.mean(d1t < e):5.2f}, {np.mean(d1f < e):5.2f}"
    )

# %% [markdown]
# ## The rotation between views
# How d1 of true points (2 px noise) and of random false alarms changes as the step between
# the three views grows: the transfer stays well conditioned even for small steps.

# %%
for step in (5.0, 10.0, 20.0, 40.0) if SMALL else (2.0, 5.0, 10.0, 20.0, 40.0, 60.0):
    Ps = np.stack([camera(g) for g in (0.0, step, 2 * step)])
    T = trifocal(*Ps)
    noisy = [project(P, X) + rng.normal(scale=2.0, size=(n, 2)) for P in Ps]
    false = rng.uniform([0, 0], [W, H], size=(n, 2))
    d1t = np.asarray(d1_fn(T, noisy[0], noisy[1], noisy[2]))
    d1f = np.asarray(d1_fn(T, noisy[0], noisy[1], false))
    print(
        f"step {step:4.0f} deg: d1 median true {np.median(d1t):6.2f} px, false {np.median(d1f):6.1f} px"
    )

# %% [markdown]
# ## Three-view inspections over a grid of (threshold, d0, d1), in one vmapped call
# The constraints act on the detections that survive the score threshold, so the three
# settings are chosen together. A three-view inspection here is a window of three
# consecutive recorded views (i, j, k): a candidate of view k is kept when it has partners
# (a, b) in views i and j, above the threshold, that are pairwise within d0 of each other's
# epipolar lines and transfer to within d1 of it (the rule of `active.multiview_consistency`
# for three views); the inspection's detection is the strongest kept candidate of view k.
#
# The distance tables of every window are computed once (`active.pairwise_epipolar_distances`,
# `active.triple_trifocal_distances`, vmapped over the windows); a grid point only compares
# them with its tolerances, so the whole grid is one jitted call of a few comparisons,
# vmapped over the tolerances.

# %%
N = 16  # candidates per view (padded); the twin records at most 5, C0001 has up to 12 + 3


@jax.jit
@jax.vmap
def _tables(P3, m3):
    pairs = ((0, 1), (1, 2), (0, 2))
    d0 = jnp.stack(
        [active.pairwise_epipolar_distances(P3[a], P3[b], m3[a], m3[b]) for a, b in pairs]
    )
    d1 = active.triple_trifocal_distances(P3[0], P3[1], P3[2], m3[0], m3[1], m3[2])
    return d0, d1


def window_tables(P3, m3, chunk=16):
    """d0 of the pairs (i, j), (j, k), (i, k) `(W, 3, N, N)` and d1 of the triple
    `(W, N, N, N)` of every window; in chunks of a fixed size, compiled once."""
    n = len(P3)
    pad = -n % chunk
    P3 = np.concatenate([P3, np.repeat(P3[:1], pad, axis=0)])
    m3 = np.concatenate([m3, np.zeros((pad, *m3.shape[1:]))])
    parts = [_tables(P3[a : a + chunk], m3[a : a + chunk]) for a in range(0, n + pad, chunk)]
    return tuple(np.concatenate(x)[:n] for x in zip(*parts, strict=True))


def kept_in_last_view(d0, d1, valid, eps0, eps1):
    """(W, N): the candidates of view k with partners in views i and j (windows W)."""
    ok01 = (d0[:, 0] < eps0) & valid[:, 0, :, None] & valid[:, 1, None, :]
    ok12 = (d0[:, 1] < eps0) & valid[:, 1, :, None] & valid[:, 2, None, :]
    ok02 = (d0[:, 2] < eps0) & valid[:, 0, :, None] & valid[:, 2, None, :]
    ok = (d1 < eps1) & ok01[:, :, :, None] & ok12[:, None, :, :] & ok02[:, :, None, :]
    return jnp.any(ok, axis=(1, 2))


def windows_of(n_views, wrap):
    last = n_views if wrap else n_views - 2
    return np.array([[i % n_views, (i + 1) % n_views, (i + 2) % n_views] for i in range(last)])


# %% [markdown]
# ### Twin sequences
# Handgun bags of the development split of the paper's protocol (the bags its recipe,
# `recipes/twin-paper-protocol.toml`, was chosen on; never its test bags), recorded with the
# twin's detector, every candidate kept down to score 0; the detections of the threat-free
# bag are all false alarms. Small run: a bag with the threat and the threat-free bag, 12
# views 30 degrees apart with the quick detector (the sequences of notebook 05's small run,
# read from the xrayjax cache when it has run); otherwise two bags with the threat and the
# threat-free one, 180 views, in windows of views 10 degrees apart. Each candidate has three
# centres of mass (`pipelines.CENTERS`: the box centre, the mean of its keypoints, the
# attenuation-weighted centroid): the grid runs over them too.

# %%
KIND = "handgun"
CACHE = pipelines.twin_cache_dir() / "notebooks"
MODEL_KEY = pipelines.twin_model_key(KIND, quick=SMALL)
n_views, step = (12, 30.0) if SMALL else (180, 2.0)
# The development split's bags: 21001, 21002 with the threat, 27001 without.
bags = [(21001, KIND), (27001, None)] if SMALL else [(21001, KIND), (21002, KIND), (27001, None)]
grid = {"alphas": [180.0], "betas": [0.0]} if SMALL else {}
system = {}


def record(seed, threat):
    """Record a bag as notebook 05 does (its detector from the cache, or trained here)."""
    if not system:
        path = CACHE / f"{KIND}{'-quick' if SMALL else ''}-{MODEL_KEY}.npz"
        if path.is_file():
            system["model"] = detection.load(path)
        else:
            system["model"] = pipelines.twin_detector(KIND, quick=SMALL)
            path.parent.mkdir(parents=True, exist_ok=True)
            detection.save(path, system["model"])
        system["references"] = pipelines.paper_reference_poses(
            KIND, rig, system["model"], float("inf"), **grid
        )
    config = pipelines.twin_recipe(KIND, quick=SMALL).detect
    return pipelines.twin_bag_sequence(
        system["model"], system["references"], seed, threat, config, rig, n_views, step
    )


def recorded(seed, threat):
    text = json.dumps([MODEL_KEY, seed, threat, n_views, step, grid], sort_keys=True)
    path = CACHE / f"sequence-{hashlib.sha1(text.encode()).hexdigest()[:16]}.npz"
    if path.is_file():
        return pipelines.RecordedSequence.load(path)
    seq = record(seed, threat)
    seq.save(path)
    return seq


sequences = [recorded(seed, threat) for seed, threat in bags]
spacing = max(1, round(10.0 / step))  # views per window step (about 10 degrees or more)
windows = [
    (seq, [(i + k * spacing) % len(seq) for k in range(3)])
    for seq in sequences
    for i in range(0, len(seq), spacing)
]
P_w = np.stack([seq.P[idx] for seq, idx in windows])
s_w = np.full((len(windows), 3, N), -np.inf)  # scores, -inf: padding
m_w = {c: np.zeros((len(windows), 3, N, 2)) for c in pipelines.CENTERS}
ov3 = np.zeros((len(windows), 3, N))  # a_o of each candidate with its view's ground truth
threat_w = np.array([seq.truth is not None for seq, _ in windows])
for w, (seq, idx) in enumerate(windows):
    for v, i in enumerate(idx):
        view = seq.views[i]
        k = view.scores.size
        s_w[w, v, :k] = view.scores
        for c in pipelines.CENTERS:
            m_w[c][w, v, :k] = view.centers[c]
        if k and seq.truth is not None:
            ov3[w, v, :k] = np.asarray(evaluation.iou_matrix(view.boxes, seq.truth[i][None]))[:, 0]
overlap = ov3[:, 2]  # view k's candidates, which the inspection scores
tables = {c: window_tables(P_w, m_w[c]) for c in pipelines.CENTERS}
print(f"{len(windows)} windows ({threat_w.sum()} with the threat); candidates' scores:")
print(np.round(np.quantile(s_w[np.isfinite(s_w)], [0.1, 0.5, 0.9]), 2), "(10th, 50th, 90th pct)")

# d1 of every triple of candidates: all three on the threat (a_o > 0.3), or holding a false
# alarm (a candidate with a_o < 0.1, or any candidate of a threat-free bag).
present = np.isfinite(s_w)
triple = present[:, 0, :, None, None] & present[:, 1, None, :, None] & present[:, 2, None, None, :]
on = ov3 > 0.3
off = ov3 < 0.1
all_on = on[:, 0, :, None, None] & on[:, 1, None, :, None] & on[:, 2, None, None, :]
any_off = off[:, 0, :, None, None] | off[:, 1, None, :, None] | off[:, 2, None, None, :]
separation = {}
print("d1 (px) of the candidate triples, 10th / 50th / 90th percentile:")
for c in pipelines.CENTERS:
    d1 = np.asarray(tables[c][1])
    true_d1, false_d1 = d1[triple & all_on], d1[triple & any_off]
    separation[c] = (np.median(true_d1), np.median(false_d1))
    print(
        f"  {c:11s} on the threat {np.round(np.percentile(true_d1, [10, 50, 90]), 1)} "
        f"(n = {true_d1.size}), with a false alarm "
        f"{np.round(np.percentile(false_d1, [10, 50, 90]), 1) if false_d1.size else '-'} (n = {false_d1.size})"
    )


@jax.jit
def twin_grid(thresholds, eps0s, eps1s, d0, d1, scores, overlap, threat):
    """Pr, Re, F1 (a_o > 0.3; detections in threat-free windows count as FP) with G and
    without G (the strongest candidate of view k above the threshold), on the grid."""

    def prf(has, correct):
        tp = jnp.sum(has & correct & threat)
        fp = jnp.sum(has) - tp
        pr = tp / jnp.maximum(tp + fp, 1)
        re = tp / jnp.sum(threat)
        return jnp.stack([pr, re, 2 * pr * re / jnp.maximum(pr + re, 1e-12)])

    def one(t, e0, e1):
        valid = scores >= t
        kept = kept_in_last_view(d0, d1, valid, e0, e1)
        first = jnp.argmax(kept, axis=1)  # candidates are strongest first
        hit = jnp.take_along_axis(overlap, first[:, None], 1)[:, 0] > 0.3
        return prf(jnp.any(kept, axis=1), hit), prf(valid[:, 2, 0], overlap[:, 0] > 0.3)

    tolerances = jax.vmap(jax.vmap(one, (None, None, 0)), (None, 0, None))
    # vmap over the tolerances; the thresholds one after the other (lax.map) bounds memory.
    return jax.lax.map(lambda t: tolerances(t, eps0s, eps1s), thresholds)


thresholds = np.round(np.linspace(0.0, 3.0, 7 if SMALL else 13), 2)
eps0s = np.array([5.0, 10.0, 20.0, 40.0, 80.0, 160.0, 320.0])
eps1s = 2 * eps0s
results = {}
for c in pipelines.CENTERS:
    with_g, plain = (
        np.asarray(a)
        for a in twin_grid(thresholds, eps0s, eps1s, *tables[c], s_w, overlap, threat_w)
    )  # (T, E0, E1, 3): Pr, Re, F1
    results[c] = with_g
t_plain = int(np.argmax(plain[:, 0, 0, 2]))
print(
    f"without G, best threshold {thresholds[t_plain]:g}: Pr / Re / F1 {np.round(plain[t_plain, 0, 0], 3)}"
)
for c, with_g in results.items():
    best = np.unravel_index(np.argmax(with_g[..., 2]), with_g.shape[:3])  # ties: the smallest
    print(
        f"with G, {c:11s}: best threshold {thresholds[best[0]]:g}, d0 < {eps0s[best[1]]:g}, "
        f"d1 < {eps1s[best[2]]:g} px: Pr / Re / F1 {np.round(with_g[best], 3)}; "
        f"{int(np.sum(with_g[..., 2] >= with_g[best][2] - 0.02))} of {with_g[..., 2].size} "
        "grid points within 0.02 of it"
    )
center = max(results, key=lambda c: results[c][..., 2].max())
with_g = results[center]
best = np.unravel_index(np.argmax(with_g[..., 2]), with_g.shape[:3])
t_best, e0_best, e1_best = thresholds[best[0]], eps0s[best[1]], eps1s[best[2]]
d0_w, d1_w = tables[center]

# %% [markdown]
# The check of the vmapped rule against a plain loop over all candidate triples, at the
# best setting, for every window:

# %%
for w in range(len(P_w)):
    valid = s_w[w] >= t_best
    d0, d1 = np.asarray(d0_w[w]), np.asarray(d1_w[w])
    loop = np.zeros(N, bool)
    for a in np.flatnonzero(valid[0]):
        for b in np.flatnonzero(valid[1]):
            for c in np.flatnonzero(valid[2]):
                loop[c] |= bool(
                    d0[0, a, b] < e0_best
                    and d0[1, b, c] < e0_best
                    and d0[2, a, c] < e0_best
                    and d1[a, b, c] < e1_best
                )
    vmapped = kept_in_last_view(d0_w[w : w + 1], d1_w[w : w + 1], valid[None], e0_best, e1_best)
    assert np.array_equal(loop, np.asarray(vmapped)[0]), w
print("the vmapped rule equals the loop over all triples in every window")

# %%
fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
im = axes[0].imshow(with_g[best[0], :, :, 2], vmin=0, vmax=1, cmap="viridis")
axes[0].set_xticks(range(len(eps1s)), [f"{e:g}" for e in eps1s], fontsize=7)
axes[0].set_yticks(range(len(eps0s)), [f"{e:g}" for e in eps0s])
axes[0].set_xlabel("d1 tolerance (px)")
axes[0].set_ylabel("d0 tolerance (px)")
axes[0].set_title(f"F1 with G ({center} centres), threshold {t_best:g}", fontsize=9)
fig.colorbar(im, ax=axes[0])
for k, name in enumerate(("Pr", "Re", "F1")):
    axes[1].plot(thresholds, with_g[:, best[1], best[2], k], f"C{k}-", label=f"{name} with G")
    axes[1].plot(thresholds, plain[:, 0, 0, k], f"C{k}:", label=f"{name} without")
axes[1].set_xlabel("score threshold")
axes[1].set_title(f"d0 < {e0_best:g}, d1 < {e1_best:g} px", fontsize=9)
axes[1].legend(fontsize=7, ncol=2)
for c, r in results.items():
    axes[2].plot(eps0s, r[best[0]].diagonal()[2], "o-", label=c)  # d1 tolerance = 2 d0's
axes[2].set_xscale("log")
axes[2].set_xlabel("d0 tolerance (px), d1 tolerance twice it")
axes[2].set_ylabel("F1 with G")
axes[2].legend(fontsize=8)
fig.suptitle("twin handgun: three-view inspections over the grid", fontsize=10)
fig.tight_layout()

# %% [markdown]
# How to choose: the tolerances must sit just above the d0 and d1 of the true triples (the
# 90th percentiles above, for the centre of mass used; the grid keeps the centre with the
# best F1): the F1 map is flat above them and falls off sharply below. The threshold
# then trades missed threats against false alarms; with G it can be lower than without,
# since a false alarm must also find partners in two more views. On the twin's handgun the
# detection boxes stray far from the gun's centre of mass (the paper's own finding for
# handguns), so the tolerances must be wide, tens to hundreds of pixels. With so few windows
# in the small run the best point is one of a few near-ties (the count above): read the
# maps for the band of good settings, not one point. The paper's experiment chooses its
# settings the same way, with its full loop on this development split, in
# `recipes/twin-paper-protocol.toml`.
#
# ### GDXray C0001 with injected false alarms
# The castings sequence C0001 is calibrated (`GDXray.castings_rig`) and its defects are
# marked in every view: the true correspondences. Inject random false alarms into every
# view, undistort all centres (the image intensifier's model), and ask which candidates of
# the last view of each window the constraints keep; Pr and Re count them (true: a marked
# defect; false: an injected point).

# %%
root = os.environ.get("XRAYJAX_GDXRAY")
c0001 = None
if root is None or not os.path.isdir(os.path.join(root, "Castings", "C0001")):
    print("skipped: GDXray's C0001 is not available (set XRAYJAX_GDXRAY to a GDXray root)")
else:
    from xrayjax.data import GDXray

    db = GDXray(root)
    hyper, Hp = db.castings_rig("C0001")
    boxes = db.ground_truth("C0001")
    rows_c, cols_c = db.load_image("C0001", 1).shape
    P_all = np.stack([np.asarray(xg.linear_projection(hyper, h)) for h in Hp])
    n_false = 8
    gen = np.random.default_rng(1)
    cand, is_true = {}, {}
    for k in range(1, len(P_all) + 1):
        true_c = np.asarray(xg.box_center(boxes.get(k, np.zeros((0, 4))))).reshape(-1, 2)
        false_c = gen.uniform([0, 0], [cols_c, rows_c], size=(n_false, 2))
        both = np.concatenate([true_c, false_c])[:N]
        cand[k] = np.asarray(xg.undistort_hyperbolic(hyper, both)).reshape(-1, 2)
        is_true[k] = np.arange(len(cand[k])) < len(true_c)
    ks = [k for k in range(1, len(P_all) - 1) if is_true[k].any() and is_true[k + 2].any()]
    Pc = np.stack([P_all[[k - 1, k, k + 1]] for k in ks])
    mc = np.zeros((len(ks), 3, N, 2))
    vc = np.zeros((len(ks), 3, N), bool)
    tc = np.zeros((len(ks), N), bool)
    for w, k in enumerate(ks):
        for v in range(3):
            c = cand[k + v]
            mc[w, v, : len(c)], vc[w, v, : len(c)] = c, True
        tc[w, : len(cand[k + 2])] = is_true[k + 2]
    d0_c, d1_c = window_tables(Pc, mc)

    @jax.jit
    def c0001_grid(eps0s, eps1s, d0, d1, valid, true):
        def one(e0, e1):
            kept = kept_in_last_view(d0, d1, valid, e0, e1)
            tp = jnp.sum(kept & true)
            pr = tp / jnp.maximum(jnp.sum(kept), 1)
            re = tp / jnp.sum(true)
            return jnp.stack([pr, re, 2 * pr * re / jnp.maximum(pr + re, 1e-12)])

        return jax.vmap(jax.vmap(one, (None, 0)), (0, None))(eps0s, eps1s)

    e0c = np.array([0.5, 1.0, 2.0, 3.0, 5.0, 10.0, 20.0])
    e1c = np.array([1.0, 2.0, 3.0, 5.0, 10.0, 20.0, 40.0])
    c0001 = np.asarray(c0001_grid(e0c, e1c, d0_c, d1_c, vc, tc))
    i, j = np.unravel_index(np.argmax(c0001[..., 2]), c0001.shape[:2])
    print(
        f"C0001, {len(ks)} windows, {int(tc.sum())} defects and {n_false} injected false alarms "
        f"per view: best d0 < {e0c[i]:g} px, d1 < {e1c[j]:g} px, Pr / Re / F1 {np.round(c0001[i, j], 3)}"
    )
    loose = c0001[-1, -1]
    print(
        f"loosest tolerances: Pr / Re / F1 {np.round(loose, 3)}; no constraint: Pr {tc.sum() / vc[:, 2].sum():.3f}"
    )
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), layout="constrained")
    for ax, k, name in zip(axes, range(3), ("Pr", "Re", "F1"), strict=True):
        im = ax.imshow(c0001[..., k], vmin=0, vmax=1, cmap="viridis")
        ax.set_xticks(range(len(e1c)), [f"{e:g}" for e in e1c])
        ax.set_yticks(range(len(e0c)), [f"{e:g}" for e in e0c])
        ax.set_xlabel("d1 tolerance (px)")
        ax.set_title(f"C0001: {name}", fontsize=9)
    axes[0].set_ylabel("d0 tolerance (px)")
    fig.colorbar(im, ax=list(axes))

# %% [markdown]
# On C0001 the calibration is precise and the defects are small, so tolerances of a few
# pixels keep most true correspondences and reject nearly every injected point; recall is
# bounded by defects not marked in all three views of a window. The checks: on the twin,
# triples on the threat transfer closer (d1) than triples with a false alarm, for the
# chosen centre; on C0001 the constraints raise precision above that of keeping every
# candidate, at an F1 above 0.8.

# %%
true_d1, false_d1 = separation[center]
assert true_d1 < false_d1, separation  # the twin: true triples transfer closer
if c0001 is not None:
    assert c0001[i, j, 0] > tc.sum() / vc[:, 2].sum()  # Pr above that of keeping everything
    assert c0001[i, j, 2] > 0.8
print(
    "d1 separates true triples from false alarms; C0001:",
    "skipped" if c0001 is None else np.round(c0001[i, j], 3),
)
