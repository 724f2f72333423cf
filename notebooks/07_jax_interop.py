# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # xrayjax inside your own JAX code
#
# xrayjax's geometry, rig and renderer are plain JAX functions and `equinox` modules: they
# compose with `jax.jit`, `jax.grad` and `jax.vmap` in a user's own model. This notebook
# recovers an unknown stage angle three ways, each by gradient descent through xrayjax:
# from marker pixels through the projection `P = K [R | t]`; from correspondences alone
# through the epipolar distance d0 (eq. 5); and from an image through the differentiable
# renderer. Then it batches the first over many rigs of different geometry in one call.
# (What is differentiable, and how it is tested: the README's "What is differentiable".)
#
# `XRAYJAX_SMALL=1` makes the batch and the rendered images smaller.

# %%
import os

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

from xrayjax import geometry as xg, sim

jax.config.update("jax_enable_x64", True)
SMALL = os.environ.get("XRAYJAX_SMALL") == "1"
rig = sim.Rig()
X = jnp.asarray(sim.ball_target_definition()["positions_mm"])  # (40, 3) steel balls, mm
gamma_true = np.deg2rad(23.0)
sigma = 0.5  # px, the markers' localisation noise
key = jax.random.key(0)
x_obs = xg.project(rig.projection(gamma_true), X) + sigma * jax.random.normal(key, (len(X), 2))
print(f"{len(X)} markers seen at a stage angle of {np.rad2deg(gamma_true):g} deg")

# %% [markdown]
# ## 1. The stage angle from marker pixels: grad through the projection
# The user's model is the mean squared reprojection error of the markers as a function of
# the angle; `jax.value_and_grad` differentiates it through `Rig.projection` and
# `geometry.project`. Plain gradient descent, its step the inverse of the curvature at the
# start (`jax.hessian`), all inside one `jax.lax.scan`, jitted.


# %%
def reprojection_loss(gamma, rig, x_obs):
    residual = xg.project(rig.projection(gamma), X) - x_obs
    return jnp.mean(jnp.sum(residual**2, axis=-1))


@jax.jit
def descend(gamma0, rig, x_obs, steps=20):
    lr = 1.0 / jax.hessian(reprojection_loss)(gamma0, rig, x_obs)

    def step(gamma, _):
        loss, grad = jax.value_and_grad(reprojection_loss)(gamma, rig, x_obs)
        return gamma - lr * grad, (gamma, loss)

    gamma, (path, losses) = jax.lax.scan(step, gamma0, None, length=steps)
    return gamma, path, losses


gamma0 = gamma_true + np.deg2rad(8.0)
gamma_markers, path, losses = descend(gamma0, rig, x_obs)

# The tolerance: the Cramer-Rao bound of the angle for Gaussian pixel noise sigma,
# sigma / |d pixels / d gamma| (the Jacobian by jax.jacfwd of the projected markers).
J = jax.jacfwd(lambda g: xg.project(rig.projection(g), X).ravel())(gamma_true)
bound = sigma / float(jnp.linalg.norm(J))  # radians
error_markers = float(gamma_markers - gamma_true)
print(
    f"recovered {np.rad2deg(float(gamma_markers)):.4f} deg (truth {np.rad2deg(gamma_true):g}); "
    f"error {np.rad2deg(error_markers) * 3600:.1f} arcsec, Cramer-Rao bound "
    f"{np.rad2deg(bound) * 3600:.1f} arcsec"
)
fig, ax = plt.subplots(figsize=(4.5, 3))
ax.semilogy(np.asarray(losses), "o-")
ax.set_xlabel("gradient step")
ax.set_ylabel("mean squared reprojection error (px^2)")
ax.axhline(2 * sigma**2, color="0.6", lw=0.8, label="noise level 2 sigma^2")
ax.legend(fontsize=8)
fig.tight_layout()

# %% [markdown]
# ## 2. From correspondences alone: grad through d0 (eq. 5)
# Without the 3D model, two views of the same points still constrain the rotation between
# them: the points of the second view must lie on the epipolar lines of the first,
# `F = fundamental_from_projections(P_1, P_2)`. The residuals are the d0 of the points; a
# Gauss-Newton step divides their gradient by the squared Jacobian (`jax.jacfwd` through F
# and eq. 5). d0 changes slowly with the angle (the stage's epipolar lines are nearly
# horizontal), so the bound is much looser than with the markers' 3D positions.


# %%
def d0_residuals(gamma, x1, x2):
    F = xg.fundamental_from_projections(rig.projection(0.0), rig.projection(gamma))
    return jax.vmap(xg.epipolar_distance, (None, 0, 0))(F, x1, x2)


@jax.jit
def gauss_newton(gamma, x1, x2):
    r = d0_residuals(gamma, x1, x2)
    J = jax.jacfwd(d0_residuals)(gamma, x1, x2)
    return gamma - jnp.dot(J, r) / jnp.dot(J, J), J


x1 = xg.project(rig.projection(0.0), X) + sigma * jax.random.normal(jax.random.key(1), (len(X), 2))
x2 = x_obs
gamma_d0 = gamma0
for _ in range(10):
    gamma_d0, J0 = gauss_newton(gamma_d0, x1, x2)
# Both views' noise moves a point off its epipolar line: about sqrt(2) sigma per point.
bound_d0 = np.sqrt(2) * sigma / float(jnp.linalg.norm(J0))
error_d0 = float(gamma_d0 - gamma_true)
print(
    f"from d0: {np.rad2deg(float(gamma_d0)):.3f} deg, error {np.rad2deg(error_d0):.3f} deg "
    f"(bound about {np.rad2deg(bound_d0):.3f} deg)"
)

# %% [markdown]
# ## 3. From an image: grad through the renderer
# Render a small scene (two steel balls and an aluminium block) at the unknown angle, with
# quantum noise, and fit the angle of a noiseless render of the same scene to it: the loss is the mean squared
# difference of gray levels, its gradient taken through the Beer-Lambert line integrals, the
# detector blur and the display curve (`edge_mm` smooths the silhouettes over 3 mm inside
# them, one to three binned pixels at the object, which makes the loss smooth in the angle).
# A coarse rig (binned pixels) keeps it fast. The fit starts half a grid step from the best
# angle of a coarse profile of the loss; each step is a secant step on the gradient (no
# second derivative of the renderer).

# %%
small_rig = sim.Rig(binning=16 if SMALL else 8)
scene = sim.make_scene(
    [
        sim.sphere((45.0, 10.0, 30.0), 12.0, "steel"),
        sim.sphere((-35.0, -25.0, -20.0), 9.0, "steel"),
        sim.box((0.0, 20.0, 0.0), (30.0, 8.0, 18.0), "aluminium", (0.3, 0.2, 0.1)),
    ]
)
image = sim.render(scene, small_rig, gamma_true, jax.random.key(2), edge_mm=3.0)


@jax.jit
def image_loss(gamma, image):
    model = sim.render(scene, small_rig, gamma, edge_mm=3.0)
    return jnp.mean((model - image) ** 2)


image_grad = jax.jit(jax.value_and_grad(image_loss))
angles = np.deg2rad(np.linspace(13.0, 33.0, 11 if SMALL else 41))
profile = np.array([float(image_grad(a, image)[0]) for a in angles])
best, step = angles[int(np.argmin(profile))], angles[1] - angles[0]
previous, gamma_image = best + 0.6 * step, best + 0.5 * step
g_previous = image_grad(previous, image)[1]
for _ in range(8 if SMALL else 15):
    _, g = image_grad(gamma_image, image)
    if g == g_previous:
        break
    previous, gamma_image = (
        gamma_image,
        gamma_image - g * (gamma_image - previous) / (g - g_previous),
    )
    g_previous = g
error_image = float(gamma_image - gamma_true)
print(
    f"from the image: {np.rad2deg(float(gamma_image)):.3f} deg, error {np.rad2deg(error_image):.4f} deg"
)
fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
axes[0].imshow(np.asarray(image), cmap="gray", vmin=0, vmax=255)
axes[0].set_title(f"target, {small_rig.image_shape[1]} x {small_rig.image_shape[0]} px", fontsize=9)
axes[0].set_axis_off()
axes[1].plot(np.rad2deg(angles), profile, "o-")
axes[1].axvline(np.rad2deg(gamma_true), color="0.6", lw=0.8)
axes[1].set_xlabel("stage angle (deg)")
axes[1].set_ylabel("mean squared gray-level difference")
fig.tight_layout()

# %% [markdown]
# ## 4. Many rigs at once: vmap over an equinox module
# A `sim.Rig` is a pytree: building it under `jax.vmap` from arrays of source-to-object
# distances gives a batch of rigs, and the jitted `descend` of section 1, vmapped over rigs,
# markers and starts, recovers every angle in one call.

# %%
n_rigs = 16 if SMALL else 256
k1, k2, k3 = jax.random.split(jax.random.key(3), 3)
distances = jax.random.uniform(k1, (n_rigs,), minval=600.0, maxval=900.0)
truths = jax.random.uniform(k2, (n_rigs,), minval=-np.pi, maxval=np.pi)
rigs = jax.vmap(lambda d: sim.Rig(source_object_mm=d))(distances)
observed = jax.vmap(lambda r, g: xg.project(r.projection(g), X))(rigs, truths)
observed = observed + sigma * jax.random.normal(k3, observed.shape)
starts = truths + np.deg2rad(5.0)
recovered, _, _ = jax.vmap(descend)(starts, rigs, observed)
errors = np.asarray(recovered - truths)


def cramer_rao(rig, gamma):
    J = jax.jacfwd(lambda g: xg.project(rig.projection(g), X).ravel())(gamma)
    return sigma / jnp.linalg.norm(J)


bounds = np.asarray(jax.vmap(cramer_rao)(rigs, truths))
print(
    f"{n_rigs} rigs: largest error {np.abs(errors / bounds).max():.2f} Cramer-Rao bounds, "
    f"median {np.rad2deg(np.median(np.abs(errors))) * 3600:.1f} arcsec"
)

# %% [markdown]
# The checks: every recovered angle lies within five Cramer-Rao bounds of the truth (the
# markers, d0 and each rig of the batch), and the angle from the image within 0.1 degree.

# %%
assert abs(error_markers) < 5 * bound, (error_markers, bound)
assert abs(error_d0) < 5 * bound_d0, (error_d0, bound_d0)
assert abs(np.rad2deg(error_image)) < 0.1, error_image
assert np.all(np.abs(errors) < 5 * bounds), errors / bounds
print("every recovered angle is within its tolerance of the truth")
