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
# # Multi-view geometry on a twin rig and on a real calibrated rig
#
# The paper keeps a detection only if it has partners in the other views that satisfy the
# epipolar constraint (d0, eq. 5) and, with three views, the trifocal constraint (d1,
# eq. 6). Both need the projection matrices P_i of the views. This notebook walks through
# projection, the fundamental matrix F, epipolar lines, trifocal transfer and triangulation
# with `xrayjax.geometry`, first on three views of the digital twin (exact P_i), then on
# GDXray's calibrated castings sequence C0001: an aluminium wheel turned in 5 degree steps
# in front of an image intensifier, with its rig files (`HyperbolicModel.txt`,
# `ManipulatorPosition.txt`) and the boxes of its defects in every view. On the real views
# it measures how well d0 and d1 separate true defect correspondences from random points,
# and what ignoring the intensifier's distortion costs.
#
# GDXray is read from `$XRAYJAX_GDXRAY`; without it the real-rig parts are skipped (with a
# message) and the final check runs on the twin. `XRAYJAX_SMALL=1` shrinks the work.
# GDXray: Mery et al. (2015), J Nondestruct Eval 34(4):42; research and education only.

# %%
import os
import pathlib

import jax
import matplotlib.pyplot as plt
import numpy as np

from xrayjax import geometry as xg, sim
from xrayjax.calibration import assign_points, detect_markers

jax.config.update("jax_enable_x64", True)
SMALL = os.environ.get("XRAYJAX_SMALL") == "1"
rng = np.random.default_rng(0)
EPS0, EPS1 = 3.0, 5.0  # pixel tolerances at which the rates below are read

root = pathlib.Path(os.environ.get("XRAYJAX_GDXRAY", "~/GDXray")).expanduser()
REAL = (root / "Castings" / "C0001" / "ManipulatorPosition.txt").is_file()
if not REAL:
    print(
        f"GDXray Castings/C0001 not found under {root} (set XRAYJAX_GDXRAY to a GDXray root): "
        "the real-rig sections are skipped and the final check runs on the twin"
    )

# Batched, compiled kernels (xrayjax functions take one item; vmap batches them). Every
# batch is padded to a multiple of ROWS rows, so that a kernel compiles once or twice
# whatever the batch sizes.
ROWS = 512


def batched(fn, in_axes, n_static=0):
    """`jit(vmap(fn, in_axes))` over padded rows; the first `n_static` arguments unbatched."""
    kernel = jax.jit(jax.vmap(fn, in_axes))

    def call(*args):
        static, arrays = args[:n_static], [np.asarray(a) for a in args[n_static:]]
        n = len(arrays[0])
        pad = -n % ROWS
        full = [np.concatenate([a, np.repeat(a[:1], pad, axis=0)]) for a in arrays]
        return np.asarray(kernel(*static, *full))[:n]

    return call


project = batched(lambda P, X: xg.project(P, X), (0, 0))
epipolar_lines = batched(xg.epipolar_line, (0, 0))
fundamentals = batched(xg.fundamental_from_projections, (0, 0))
d0_pairs = batched(xg.epipolar_distance, (0, 0, 0))  # one F and one pair per row
trifocals = batched(xg.trifocal_from_projections, (0, 0, 0))
transfer = batched(xg.transfer_point, (0, 0, 0))
d1_triples = batched(xg.trifocal_distance, (0, 0, 0, 0))
triangulate2 = batched(xg.triangulate, (0, 0))  # two views per row
triangulate3 = batched(xg.triangulate, (0, 0))  # three views per row
through_intensifier = batched(xg.project_hyperbolic, (None, 0, 0), n_static=1)
undistort = batched(xg.undistort_hyperbolic, (None, 0), n_static=1)
linear_projections = batched(xg.linear_projection, (None, 0), n_static=1)


def rows_of(a, n):
    """`a` repeated as `n` rows (a broadcast argument of a batched kernel)."""
    return np.broadcast_to(np.asarray(a), (n, *np.shape(a)))


def line_segment(line, width):
    """End points of the line a x + b y + c = 0 across an image `width` pixels wide."""
    a, b, c = np.asarray(line)
    xs = np.array([0.0, width])
    return xs, -(a * xs + c) / b


# %% [markdown]
# ## Twin: a cast tube with voids on the rotation stage
# An aluminium tube (outer radius 60 mm, wall 10 mm) with small spherical voids (radius
# 3 mm) in its front and back walls
# turns on the twin's stage; three views 10 degrees apart. Each view comes with its exact
# P_i (`sim.Rig.projection`). The voids show as bright spots: `detect_markers` finds them,
# and `assign_points` pairs each found spot with the projection of its void (the truth).

# %%
rig = sim.Rig()
H, W = rig.image_shape
n_voids = 16
radius = rng.uniform(53.0, 57.0, n_voids)
# in the walls facing the source and the detector (the side walls are seen edge-on)
phi = rng.uniform(-0.6, 0.6, n_voids) + np.pi / 2 + np.pi * rng.integers(0, 2, n_voids)
voids = np.c_[radius * np.cos(phi), radius * np.sin(phi), rng.uniform(-30.0, 30.0, n_voids)]
tube = [
    sim.cylinder((0.0, 0.0, 0.0), 60.0, 40.0, "aluminium"),
    sim.cylinder((0.0, 0.0, 0.0), 50.0, 40.0, "aluminium", density=-1.0),
]
scene = sim.make_scene(tube + [sim.sphere(tuple(v), 3.0, "aluminium", density=-1.0) for v in voids])
gammas_deg = np.array([0.0, 10.0, 20.0])
images, _, Ps_twin = sim.sequence(scene, rig, np.deg2rad(gammas_deg), jax.random.key(0))
images, Ps_twin = np.asarray(images), np.asarray(Ps_twin)
truth = np.stack([project(rows_of(P, n_voids), voids) for P in Ps_twin])  # (views, voids, 2)

# The found centre of each void in each view; a void counts when found in all three.
found = np.full((3, n_voids, 2), np.nan)
for v in range(3):
    spots, _ = detect_markers(images[v], "bright", min_area=5.0, max_area=200.0)
    det, idx = assign_points(spots, truth[v], 3.0)
    found[v, idx] = spots[det]
seen = np.all(np.isfinite(found[..., 0]), axis=0)
x_twin = found[:, seen]
err = np.linalg.norm(x_twin - truth[:, seen], axis=-1)
print(
    f"{seen.sum()} of {n_voids} voids found in all 3 views (the others overlap in some view); "
    f"localisation error RMS {np.sqrt(np.mean(err**2)):.2f} px"
)

# %% [markdown]
# ## Epipolar lines, trifocal transfer, triangulation
# `F = fundamental_from_projections(P_0, P_1)` maps a point of view 0 to its epipolar line
# in view 1 (`x_1^T F x_0 = 0`); d0 is the distance of the partner to that line. With the
# stage axis vertical the lines are nearly horizontal. The trifocal tensor of the three
# views transfers a pair (x_0, x_1) into view 2; d1 is the distance of the detection
# there to the transferred point. Triangulation from the three views gives the voids' 3D
# positions back.

# %%
n = len(x_twin[0])
F01 = np.asarray(fundamentals(Ps_twin[None, 0], Ps_twin[None, 1])[0])
T012 = np.asarray(trifocals(Ps_twin[None, 0], Ps_twin[None, 1], Ps_twin[None, 2])[0])
D0 = np.asarray(jax.jit(xg.epipolar_distance_matrix)(F01, x_twin[0], x_twin[1]))
x2_hat = transfer(rows_of(T012, n), x_twin[0], x_twin[1])
X_hat = triangulate3(rows_of(Ps_twin, n), x_twin.transpose(1, 0, 2))
off = D0[~np.eye(n, dtype=bool)]
print(f"d0 of the true pairs (diagonal of the table): median {np.median(np.diag(D0)):.2f} px")
print(f"d0 of the wrong pairs (off the diagonal): median {np.median(off):.1f} px")
print(
    f"d1 of the true triples: median {np.median(np.linalg.norm(x2_hat - x_twin[2], axis=1)):.2f} px"
)
X_err = np.linalg.norm(X_hat - voids[seen], axis=1)
print(
    f"triangulated voids: 3D error median {np.median(X_err):.2f} mm, max {X_err.max():.2f} mm (0.55 mm per pixel)"
)

fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
for v, ax in enumerate(axes):
    ax.imshow(images[v], cmap="gray", vmin=0, vmax=255)
    ax.plot(*x_twin[v].T, "c+", ms=7, label="found voids")
    ax.set_title(f"view {v} ({gammas_deg[v]:g} deg)")
    ax.set_xlim(180, 500)
    ax.set_ylim(400, 150)
for line in epipolar_lines(rows_of(F01, n), x_twin[0]):
    axes[1].plot(*line_segment(line, W), "y-", lw=0.6)
axes[1].set_xlabel("yellow: epipolar lines of the voids of view 0")
axes[2].plot(*x2_hat.T, "rx", ms=6, label="transferred from views 0, 1")
axes[2].legend(fontsize=7, loc="lower right")
fig.tight_layout()

# %% [markdown]
# ## d0 and d1 on the twin: true correspondences against random points
# For every void: d0 of its found partner in view 1, and d0 of points drawn uniformly in
# view 1; d1 of its found point in view 2, and of uniform points of view 2.

# %%
n_random = 20 if SMALL else 100
reps = np.repeat(np.arange(n), n_random)
F_rows, T_rows = rows_of(F01, len(reps)), rows_of(T012, len(reps))
uniform = rng.uniform([0, 0], [W, H], size=(len(reps), 2))
twin = {
    "d0 true": np.diag(D0),
    "d0 random": d0_pairs(F_rows, x_twin[0][reps], uniform),
    "d1 true": np.linalg.norm(x2_hat - x_twin[2], axis=1),
    "d1 random": d1_triples(T_rows, x_twin[0][reps], x_twin[1][reps], uniform),
}
for name, d in twin.items():
    eps = EPS0 if name.startswith("d0") else EPS1
    print(
        f"twin {name:9s}: median {np.median(d):7.2f} px, below {eps:g} px: {np.mean(d < eps):.3f}"
    )

# %% [markdown]
# ## The real rig: GDXray C0001
# `GDXray.castings_rig` reads the image-intensifier model and one manipulator pose H_p per
# view. The intensifier bends straight lines (its curved screen): `project_hyperbolic` maps
# a 3D point to the distorted pixel, `undistort_hyperbolic` removes the distortion in closed
# form, and `linear_projection` gives the P_i of the undistorted image, to which the
# epipolar and trifocal geometry applies. The defects' centres are the centres of their
# ground-truth boxes.
#
# Which box of view k+1 is the same defect as a box of view k? The ground truth does not
# say. The notebook links boxes of consecutive views by their image positions alone
# (one-to-one, nearest within 90 px: the wheel turns the defects by about 50 px per view),
# without the rig, and chains the links into tracks; the rig's geometry is then judged on
# these tracks.

# %%
if REAL:
    from xrayjax.data import GDXray

    db = GDXray(root)
    model, Hp = db.castings_rig("C0001")
    boxes = db.ground_truth("C0001")
    keys = sorted(boxes)
    Ps = linear_projections(model, Hp)
    raw = {k: np.asarray(xg.box_center(boxes[k])) for k in keys}
    sizes = [len(raw[k]) for k in keys]
    flat = np.concatenate([raw[k] for k in keys])
    flat_und = undistort(model, flat)
    und = dict(zip(keys, np.split(flat_und, np.cumsum(sizes)[:-1]), strict=True))
    print(f"C0001: {len(keys)} views, {sum(sizes)} defect boxes; images 768 x 572 px")
    print(f"undistortion moves the defect centres by up to {np.abs(flat_und - flat).max():.1f} px")

    # links between consecutive views, from the image positions alone
    nxt = {}
    for k in keys:
        if k + 1 in boxes:
            a, b = assign_points(raw[k + 1], raw[k], 90.0)
            nxt.update({(k, int(i)): (k + 1, int(j)) for i, j in zip(b, a, strict=True)})
    print(f"{len(nxt)} links between consecutive views")
else:
    print("skipped: GDXray C0001 not available")

# %% [markdown]
# ### Epipolar curves over the real views
# The epipolar line of a defect of view k lives in the undistorted image of view k+1; in
# the real (distorted) image it is a curve: the image of the defect's ray through the
# intensifier. The ray of each defect of view k is sampled in 3D and projected into view
# k+1 with `project_hyperbolic` (solid), beside the straight epipolar line one gets by
# ignoring the distortion (dashed: F applied to the distorted pixels); a curve ends where
# its ray goes to infinity (the image of the ray's direction). Red crosses: each
# tracked pair (k, k+1) transferred into view k+2 by the trifocal tensor (an undistorted
# pixel, drawn in the real image as the image of its ray through the intensifier).


# %%
def ray(P, x, depths):
    """Points of the ray of undistorted pixel `x` of the view `P`, `depths` mm from the
    source (ray direction normalised)."""
    direction = np.linalg.solve(P[:, :3], np.r_[x, 1.0])
    direction *= np.sign(direction @ (-np.asarray(xg.camera_center(P))))  # towards the object
    return np.asarray(xg.camera_center(P)) + np.outer(depths, direction / np.linalg.norm(direction))


if REAL:
    k = 8
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, q in zip(axes, (k, k + 1, k + 2), strict=True):
        ax.imshow(db.load_image("C0001", q), cmap="gray")
        for x1, y1, x2, y2 in boxes[q]:
            ax.add_patch(plt.Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, ec="c", lw=0.8))
        ax.set_title(f"C0001_{q:04d}")
        ax.set_xlim(0, 768)
        ax.set_ylim(572, 0)
    F_k = fundamentals(Ps[None, k - 1], Ps[None, k])[0]
    depths = np.geomspace(50.0, 1e6, 400)
    for x in und[k]:
        curve = through_intensifier(model, rows_of(Hp[k], len(depths)), ray(Ps[k - 1], x, depths))
        axes[1].plot(*curve.T, "y-", lw=0.8)
    for line in epipolar_lines(rows_of(F_k, len(raw[k])), raw[k]):
        axes[1].plot(*line_segment(line, 768), "y--", lw=0.6)
    pairs = [(i, nxt[(k, i)][1]) for i in range(len(raw[k])) if (k, i) in nxt]
    T_k = trifocals(Ps[None, k - 1], Ps[None, k], Ps[None, k + 1])[0]
    moved = transfer(
        rows_of(T_k, len(pairs)), und[k][[i for i, _ in pairs]], und[k + 1][[j for _, j in pairs]]
    )
    on_rays = np.stack([ray(Ps[k + 1], x, [500.0])[0] for x in moved])
    axes[2].plot(*through_intensifier(model, rows_of(Hp[k + 1], len(pairs)), on_rays).T, "rx", ms=8)
    fig.tight_layout()

# %% [markdown]
# ### d0 and d1 of the tracked defects against random points
# Pairs of views s = 1, 2 (, 3) positions apart (5 to 15 degrees) along the tracks: d0 of
# the tracked partner, and of a random point of the partner's view (uniform over the
# image, undistorted like the defects). Triples (k, k+s, k+2s): d1 of the tracked defect
# in the third view, and of a random point there; and the defect triangulated from
# views k and k+2s, projected through the intensifier into view k+s, against its box
# centre there (`reprojection`). The same d0 computed on the distorted centres (the rig's
# F, the intensifier ignored) shows what the distortion costs.


# %%
def tracked(k, i, s):
    """The box index of defect (k, i) s views later, following the links; None if lost."""
    node = (k, i)
    for _ in range(s):
        node = nxt.get(node)
        if node is None:
            return None
    return node[1]


real = {}
if REAL:
    for s in (1, 2) if SMALL else (1, 2, 3):
        rows = [
            (k, i, tracked(k, i, s), tracked(k, i, 2 * s))
            for k in keys
            for i in range(len(raw[k]))
            if tracked(k, i, s) is not None
        ]
        vi = np.array([k - 1 for k, *_ in rows])
        xi = np.stack([und[k][i] for k, i, *_ in rows])
        xj = np.stack([und[k + s][j] for k, _, j, _ in rows])
        wi = np.stack([raw[k][i] for k, i, *_ in rows])
        wj = np.stack([raw[k + s][j] for k, _, j, _ in rows])
        F = fundamentals(Ps[vi], Ps[vi + s])
        random = undistort(model, rng.uniform([0, 0], [768, 572], xj.shape))
        real[f"d0 true s={s}"] = d0_pairs(F, xi, xj)
        real[f"d0 random s={s}"] = d0_pairs(F, xi, random)
        real[f"d0 distorted s={s}"] = d0_pairs(F, wi, wj)
        t = np.array([n for n, r in enumerate(rows) if r[3] is not None])
        xk = np.stack([und[rows[n][0] + 2 * s][rows[n][3]] for n in t])
        T = trifocals(Ps[vi[t]], Ps[vi[t] + s], Ps[vi[t] + 2 * s])
        random = undistort(model, rng.uniform([0, 0], [768, 572], xk.shape))
        real[f"d1 true s={s}"] = d1_triples(T, xi[t], xj[t], xk)
        real[f"d1 random s={s}"] = d1_triples(T, xi[t], xj[t], random)
        # triangulated from views k and k + 2s, seen through the intensifier in view k + s
        X = triangulate2(
            np.stack([Ps[vi[t]], Ps[vi[t] + 2 * s]], axis=1), np.stack([xi[t], xk], axis=1)
        )
        back = through_intensifier(model, Hp[vi[t] + s], X)
        real[f"reprojection s={s}"] = np.linalg.norm(back - wj[t], axis=1)
    for name, d in real.items():
        eps = EPS0 if name.startswith("d0") else EPS1
        print(
            f"{name:19s}: {len(d):4d}, median {np.median(d):7.2f} px, below {eps:g} px: {np.mean(d < eps):.3f}"
        )
else:
    print("skipped: GDXray C0001 not available")

# %% [markdown]
# d0 of the true pairs stays near 1 px, and random points rarely come that close to an
# epipolar line; ignoring the intensifier's distortion (up to tens of pixels at the
# image's edges) spreads d0 of the true pairs and, at a tolerance of a few pixels, loses
# many of them, more so the farther apart the views. d1 and the reprojection error of
# triangulated defects (`reprojection`: from views k and k+2s into the distorted view
# k+s) are larger than d0: they measure a distance in the plane, including the position
# along the epipolar line that d0 ignores. Triangulation from two adjacent views alone
# (5 degrees apart) is ill-conditioned along the ray: a 1 px disagreement moves the point
# by centimetres, which is why the transfer above uses the trifocal tensor and the
# triangulation here skips a view.

# %% [markdown]
# ## How well d0 and d1 separate true from random
# The main figure: the distributions of d0 (left) and d1 (right) for true correspondences
# and for random points, on the real rig when GDXray is present (one view apart), else on
# the twin.

# %%
if REAL:
    data, where = (
        {n.split(" s=")[0]: d for n, d in real.items() if n.endswith("s=1")},
        "GDXray C0001 (5 deg apart)",
    )
else:
    data, where = twin, "twin (10 deg apart)"
fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
bins = np.logspace(-2, 3, 51)
for ax, kind, eps in zip(axes, ("d0", "d1"), (EPS0, EPS1), strict=True):
    ax.hist(data[f"{kind} true"], bins=bins, histtype="step", lw=1.5, label="true correspondences")
    ax.hist(data[f"{kind} random"], bins=bins, color="gray", alpha=0.5, label="random points")
    if f"{kind} distorted" in data:
        ax.hist(
            data[f"{kind} distorted"],
            bins=bins,
            histtype="step",
            ls="--",
            label="distortion ignored",
        )
    ax.axvline(eps, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel(f"{kind} (eq. {5 if kind == 'd0' else 6}), px")
    ax.legend(fontsize=7)
axes[0].set_title(where, fontsize=9)
fig.tight_layout()
rates = {
    name: float(np.mean(d < (EPS0 if name.startswith("d0") else EPS1))) for name, d in data.items()
}
print(where, {n: round(r, 3) for n, r in rates.items()})

# %% [markdown]
# The check this notebook stands for: the true correspondences fall below the d0 and d1
# tolerances far more often than random points (on the real rig when it is present), and
# on the real rig removing the intensifier's distortion brings more true pairs below d0.

# %%
assert rates["d0 true"] > 0.8 and rates["d0 random"] < 0.1, rates
assert rates["d1 true"] > 0.8 and rates["d1 random"] < 0.1, rates
if REAL:
    assert rates["d0 true"] > rates["d0 distorted"], rates
print("true correspondences are below d0 and d1 far more often than random points:", where)
