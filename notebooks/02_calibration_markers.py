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
# # Calibration from marker images
#
# The multi-view constraints of the paper (sec. 3.4) need the projection matrix P_i of
# every view; on a real rig they come from a calibration. This notebook calibrates from
# images of a marker target with `xrayjax.calibration`: the twin's ball target (40 steel
# balls of known 3D positions in a PMMA frame) seen on a rig whose true geometry differs
# from the nominal one, through marker detection, matching, the linear estimate (DLT) and
# its refinement with optimistix, with l2 and robust losses when some markers are
# wrong; then the parametric rig fit, where every P_i follows from the stage angle, with
# the covariance of its parameters. Last, the distortion of a real image intensifier:
# GDXray's hole plate `Settings/S0002` fitted by three models, with maps of what each
# leaves.
#
# GDXray is read from `$XRAYJAX_GDXRAY`; without it the plate is skipped (with a
# message). `XRAYJAX_SMALL=1` shrinks the work. GDXray: Mery et al. (2015), J Nondestruct
# Eval 34(4):42; research and education only.

# %%
import math
import os
import pathlib

import jax
import matplotlib.pyplot as plt
import numpy as np

from xrayjax import calibration as xc, geometry as xg, sim

jax.config.update("jax_enable_x64", True)
SMALL = os.environ.get("XRAYJAX_SMALL") == "1"
rng = np.random.default_rng(0)

root = pathlib.Path(os.environ.get("XRAYJAX_GDXRAY", "~/GDXray")).expanduser()
PLATE = root / "Settings" / "S0002" / "plate.png"
if not PLATE.is_file():
    print(
        f"GDXray plate not found at {PLATE} (set XRAYJAX_GDXRAY to a GDXray root): "
        "the distortion section is skipped"
    )
project = jax.jit(jax.vmap(xg.project, (None, 0)))


def rms(a, b):
    """Root mean square distance between two point sets, pixels per point."""
    return float(np.sqrt(np.mean(np.sum((np.asarray(a) - np.asarray(b)) ** 2, axis=-1))))


# %% [markdown]
# ## The ball target on a rig that is not the nominal one
# The true rig has its detector shifted by (1.5, -0.8) mm and the stage 6 mm farther from
# the source than the nominal rig says; the nominal rig (`StageRig`) is what one would
# write down from the drawings. The target is seen at stage angles 60 degrees apart
# (30 in the full run). `ball_target_images` also returns the exact P_i and ball pixels.
# Held-out points filling the target's volume measure every fitted P against the exact one.

# %%
definition = sim.ball_target_definition()
X = np.asarray(definition["positions_mm"])
true_rig = sim.Rig(offset_mm=(1.5, -0.8), source_object_mm=856.0)
gammas = np.deg2rad(np.arange(0.0, 360.0, 60.0 if SMALL else 30.0))
images, P_true, ball_px = sim.ball_target_images(true_rig, gammas, jax.random.key(0))
images, P_true, ball_px = np.asarray(images), np.asarray(P_true), np.asarray(ball_px)

nominal = sim.Rig()
K = np.asarray(nominal.intrinsics())
rig0 = xc.StageRig(
    f=K[0, 0],
    u0=K[0, 2],
    v0=K[1, 2],
    rotation=[math.pi / 2, 0.0, 0.0],  # the twin's source frame: a quarter turn about x
    translation=np.asarray(nominal.pose(0.0)[1]),
)
r, phi = 80 * np.sqrt(rng.uniform(0, 1, 300)), rng.uniform(0, 2 * np.pi, 300)
held_out = np.c_[r * np.cos(phi), r * np.sin(phi), rng.uniform(-110, 110, 300)]
print(f"{len(X)} balls, {len(gammas)} views of {images.shape[2]} x {images.shape[1]} px")
print(
    f"nominal P of view 0 against the exact one: {rms(project(rig0.projection(0.0), held_out), project(P_true[0], held_out)):.1f} px RMS"
)

# %% [markdown]
# ## Detection and matching
# `detect_markers` finds dark round blobs with sub-pixel centres; `match_markers` pairs
# them with the balls through the nominal projection (optimal assignment within a gate),
# re-estimating P by DLT between rounds.

# %%
radius_px = definition["ball_radius_mm"] * K[0, 0] / float(nominal.source_object_mm)
centres, _ = xc.detect_markers(images[0], "dark", max_area=float(np.pi * (1.5 * radius_px) ** 2))
det, idx = xc.match_markers(centres, X, np.asarray(rig0.projection(0.0)), 25.0, iterations=3)
x, Xm = centres[det], X[idx]
print(
    f"view 0: {len(centres)} blobs, {len(det)} matched; localisation error against the exact "
    f"ball pixels {rms(x, ball_px[0][idx]):.3f} px RMS"
)
fig, ax = plt.subplots(figsize=(5, 4))
ax.imshow(images[0], cmap="gray")
ax.plot(*centres.T, "c+", ms=6, label="detected")
ax.plot(*ball_px[0].T, "r.", ms=2, label="exact ball centres")
ax.legend(fontsize=7)
ax.set_title("ball target, view 0")

# %% [markdown]
# ## DLT and the optimistix refinement
# `dlt` gives P from at least 6 non-coplanar correspondences by the normalised linear
# method; `refine_projection` minimises the reprojection error (the gold standard of
# Hartley & Zisserman) with `optimistix.least_squares` (Levenberg-Marquardt) on an
# 11-parameter chart of P.

# %%
P_dlt = np.asarray(xc.dlt(Xm, x))
fit = xc.refine_projection(P_dlt, Xm, x, "l2")
print(f"DLT:     reprojection RMS {xc.reprojection_rms(P_dlt, Xm, x):.4f} px")
print(
    f"refined: reprojection RMS {float(fit.rms):.4f} px in {int(fit.steps)} steps, "
    f"success {bool(fit.success)}"
)
refined_error = rms(project(fit.P, held_out), project(P_true[0], held_out))
print(
    f"held-out points: DLT {rms(project(P_dlt, held_out), project(P_true[0], held_out)):.4f} px, refined {refined_error:.4f} px from the exact P"
)

# %% [markdown]
# ## l2 against robust losses, with outliers
# A share of the matched markers is moved by 6 to 25 px in x and y (a blob on a frame edge,
# a wrong match). l2 spreads the outliers' pull over the whole fit; Huber and Cauchy
# losses (iteratively reweighted, scale 0.5 px) down-weight them. Each fit starts from the
# DLT of the corrupted points; its error is read on the held-out points against the exact P.

# %%
fractions = (0.0, 0.1, 0.2) if SMALL else (0.0, 0.05, 0.1, 0.2, 0.3)
losses = ("l2", "huber", "cauchy")
held_error = {loss: [] for loss in losses}
for frac in fractions:
    n_out = round(frac * len(x))
    bad = rng.choice(len(x), n_out, replace=False)
    corrupted = x.copy()
    corrupted[bad] += rng.uniform(6.0, 25.0, (n_out, 2)) * rng.choice([-1.0, 1.0], (n_out, 2))
    start = xc.dlt(Xm, corrupted)
    for loss in losses:
        f = xc.refine_projection(start, Xm, corrupted, loss, loss_scale=0.5)
        held_error[loss].append(rms(project(f.P, held_out), project(P_true[0], held_out)))
    print(
        f"{n_out:2d} outliers ({frac:.0%}): "
        + ", ".join(f"{loss} {held_error[loss][-1]:.3f} px" for loss in losses)
    )
fig, ax = plt.subplots(figsize=(5, 3))
for loss in losses:
    ax.plot(100 * np.array(fractions), held_error[loss], "o-", label=loss)
ax.set_yscale("log")
ax.set_xlabel("outliers among the markers (%)")
ax.set_ylabel("held-out error against the exact P (px)")
ax.legend()

# %% [markdown]
# ## The parametric rig fit
# `markers_from_images` detects and matches the markers of every view through the nominal
# rig; `calibrate_rig` then fits one `StageRig` (focal length, principal point,
# stage-to-source pose, stage axis, one angle offset per view) to the markers of all
# views jointly, so that every P_i follows from its stage angle. (`calibrate_rig` also
# takes the images themselves, as `xrayjax calibrate` does: it then detects and matches
# the markers and keeps the inliers of a robust fit of each view.) The covariance
# `(J^T J)^-1 sigma^2` at the solution gives each parameter's standard error.

# %%
nominal_Ps = [np.asarray(rig0.projection(g)) for g in gammas]
area = float(np.pi * (1.5 * radius_px) ** 2)
marker_sets, marker_ids = xc.markers_from_images(
    list(images), X, nominal_Ps, max_distance=25.0, iterations=1, max_area=area
)
print("markers matched per view:", [len(i) for i in marker_ids])
rig_fit = xc.calibrate_rig(marker_sets, gammas, X, rig0=rig0, marker_ids=marker_ids)
K_true = np.asarray(true_rig.intrinsics())
t_true = np.asarray(true_rig.pose(0.0)[1])
truth = {"f": K_true[0, 0], "u0": K_true[0, 2], "v0": K_true[1, 2], "t_z": t_true[2]}
fitted = {
    "f": (rig_fit.rig.f, rig_fit.rig_std.f),
    "u0": (rig_fit.rig.u0, rig_fit.rig_std.u0),
    "v0": (rig_fit.rig.v0, rig_fit.rig_std.v0),
    "t_z": (rig_fit.rig.translation[2], rig_fit.rig_std.translation[2]),
}
print(
    f"success {bool(rig_fit.success)}, RMS {float(rig_fit.rms):.3f} px over {len(rig_fit.view)} markers"
)
print("parameter | nominal | fitted +- std | true | (fitted - true) / std")
nominal_values = {"f": K[0, 0], "u0": K[0, 2], "v0": K[1, 2], "t_z": float(nominal.pose(0.0)[1][2])}
z_scores = {}
for name, (value, std) in fitted.items():
    value, std = float(value), float(std)
    z_scores[name] = (value - truth[name]) / std
    print(
        f"{name:4s} | {nominal_values[name]:8.2f} | {value:8.2f} +- {std:.2f} | "
        f"{truth[name]:8.2f} | {z_scores[name]:+.1f}"
    )
rig_error = [
    rms(project(P, held_out), project(Pt, held_out))
    for P, Pt in zip(np.asarray(rig_fit.projections), P_true, strict=True)
]
print(f"held-out error of the rig's P_i against the exact ones: max {max(rig_error):.4f} px")
print("angle offsets (deg):", np.rad2deg(np.asarray(rig_fit.angle_offsets)).round(4))

cov = np.asarray(rig_fit.covariance)
std = np.sqrt(np.diag(cov))
# the free parameters in calibrate_rig's order (square pixels: no aspect or skew)
names = ["f", "u0", "v0", "w1", "w2", "w3", "t1", "t2", "t3", "axis a", "axis b", "c1", "c2"]
names += [f"dgamma{i}" for i in range(1, len(gammas))]
fig, ax = plt.subplots(figsize=(5, 4.5))
im = ax.imshow(cov / np.outer(std, std), cmap="RdBu_r", vmin=-1, vmax=1)
ax.set_xticks(range(len(names)), names, rotation=90, fontsize=7)
ax.set_yticks(range(len(names)), names, fontsize=7)
ax.set_title("correlations of the rig's free parameters", fontsize=9)
fig.colorbar(im)

# %% [markdown]
# The focal length and the source-to-stage distance trade against each other (a larger
# magnification looks like a closer target), and so do the principal point and the
# angles of the stage-to-source pose: the strongest correlations. The fit still lands
# within its standard errors of the truth (the last column of the table).
#
# ## A real image intensifier: GDXray's hole plate S0002
# A plate with a regular grid of holes (1 cm pitch, 14 x 11 used) seen through the
# intensifier: a flat object, so without distortion its holes would lie on a projective
# image of the grid. `fit_plate_distortion` detects the holes, indexes them on the grid and
# fits three models: a homography (no distortion), a homography plus a cubic polynomial,
# and the hyperbolic model of the curved screen (`HyperbolicModel`). The maps show the
# residuals each model leaves at each hole (arrows magnified, each map by its own factor).

# %%
plate_rms = {}
if PLATE.is_file():
    from xrayjax.data import read_image

    plate_image = read_image(PLATE)
    plate = xc.fit_plate_distortion(plate_image, 1.0, (14, 11))
    plate_rms = {
        "projective": float(plate.rms_projective),
        "projective + cubic": float(plate.rms_cubic),
        "hyperbolic": float(plate.rms_hyperbolic),
    }
    print(f"{plate.points.shape[0]} of {plate.n_expected} holes on the grid")
    for name, value in plate_rms.items():
        print(f"{name:19s}: RMS {value:.3f} px")
    residuals = (
        plate.residuals_projective,
        plate.residuals_cubic,
        plate.residuals_hyperbolic,
    )
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, (name, value), res in zip(axes, plate_rms.items(), residuals, strict=True):
        ax.imshow(plate_image, cmap="gray")
        p, r_ = np.asarray(plate.points), np.asarray(res)
        gain = round(15.0 / value)
        ax.quiver(*p.T, *r_.T, color="r", angles="xy", scale_units="xy", scale=1 / gain)
        ax.set_title(f"{name}: {value:.2f} px RMS (arrows x{gain})", fontsize=9)
        ax.axis("off")
    fig.tight_layout()
else:
    print("skipped: GDXray Settings/S0002/plate.png not available")

# %% [markdown]
# The homography leaves the pincushion of the curved screen (several pixels towards the
# corners); the hyperbolic model, the physics of the screen with 11 parameters, removes
# most of it; the cubic polynomial, more flexible, also takes up what the hyperbolic model
# cannot express (its screen distortion is a pure pincushion).
#
# The checks this notebook stands for: the refined P of one view is within 0.1 px of the
# exact one on held-out points, the robust losses stay within 0.5 px under 20% outliers
# where l2 is at least twice as far off, the rig fit recovers the true intrinsics within
# 4 standard errors, and on the real plate each richer model leaves less.

# %%
at_20 = fractions.index(0.2)
assert refined_error < 0.1, refined_error
assert max(held_error["huber"][at_20], held_error["cauchy"][at_20]) < 0.5, held_error
assert held_error["l2"][at_20] > 2 * max(held_error["huber"][at_20], held_error["cauchy"][at_20])
assert bool(rig_fit.success) and all(abs(z) < 4 for z in z_scores.values()), z_scores
if plate_rms:
    assert plate_rms["projective + cubic"] < plate_rms["hyperbolic"] < plate_rms["projective"], (
        plate_rms
    )
print("calibration checks passed")
