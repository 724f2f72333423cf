"""Derivatives of the calibration against central finite differences (float64).

The residual functions that optimistix's Levenberg-Marquardt minimises are checked
Jacobian for Jacobian: the 11-parameter chart of one projection matrix (`refine_projection`)
and the parametric rig (`calibrate_rig`), whose Jacobian is written by hand (a `custom_jvp`
through the V projection matrices). One Gauss-Newton step with that Jacobian must then
shrink the residual of a perturbed start by orders of magnitude (noise-free data: the step
converges quadratically), which is what the solver relies on.

Steps and tolerances: parameters of unit scale (radians, mm) get h = 1e-6, large ones
(focal length, principal point, pixels) a relative step 1e-6 |value|; the central
difference's truncation (O(h^2)) and rounding (O(eps |r| / h)) errors are then below 1e-8
of the derivatives, so rtol = 1e-5, with `atol` = 1e-7 of the largest entry for entries that
vanish analytically (rounding noise in the differences).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from finite_differences import assert_derivative, central_jacobian
from jax.flatten_util import ravel_pytree

from xrayjax import geometry as g
from xrayjax.calibration import (
    RigProblem,
    StageRig,
    calibrate_rig,
    pointwise_rig_residuals,
    projection_chart,
    projection_residuals,
    refine_projection,
    rig_jacobian,
    rig_problem,
    rig_residuals,
    rig_solver,
    rotation_from_vector,
)

RTOL = 1e-5


def steps_for(x):
    """h = 1e-6 for values of unit scale, 1e-6 |x| for larger ones."""
    return 1e-6 * np.maximum(np.abs(np.asarray(x)), 1.0)


# --- one projection matrix: the chart of refine_projection -------------------------------


def pinhole_scene(n=12, seed=0):
    """A pinhole P, n markers in a 80 mm cube, their exact pixels and a perturbed start."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-40.0, 40.0, (n, 3))
    K = np.array([[1500.0, 0.0, 320.0], [0.0, 1500.0, 240.0], [0.0, 0.0, 1.0]])
    R = g.rotation_matrix(0.3, -0.2, 0.5)
    P = np.asarray(g.projection_matrix(K, R, jnp.array([3.0, -2.0, 800.0])))
    x = np.asarray(g.project(P, X))
    P0 = P + rng.normal(size=(3, 4)) * 1e-3 * np.abs(P)
    return P, P0, X, x


def test_projection_chart_residual_jacobian():
    _, P0, X, x = pinhole_scene()
    sqrt_w = np.random.default_rng(1).uniform(0.5, 1.0, X.shape[0])  # a reweighting round
    chart = projection_chart(P0, X, x, sqrt_w)
    residuals = jax.jit(lambda d: projection_residuals(d, chart))
    d = 0.01 * np.random.default_rng(2).normal(size=11)  # away from the chart's origin
    fd = central_jacobian(residuals, d, 1e-6)
    assert_derivative(jax.jit(jax.jacfwd(residuals))(d), fd)
    assert_derivative(jax.jit(jax.jacrev(residuals))(d), fd)


def test_gauss_newton_step_on_the_chart_reduces_the_residual():
    P, P0, X, x = pinhole_scene()
    chart = projection_chart(P0, X, x)
    residuals = jax.jit(lambda d: projection_residuals(d, chart).reshape(-1))
    d0 = jnp.zeros(11)
    np.testing.assert_allclose(chart.projection(d0), P0 / np.linalg.norm(P0), rtol=1e-12)
    r0 = np.asarray(residuals(d0))
    J = np.asarray(jax.jit(jax.jacfwd(residuals))(d0))
    step = np.linalg.lstsq(J, -r0, rcond=None)[0]
    r1 = np.asarray(residuals(d0 + step))
    assert np.linalg.norm(r0) > 1.0  # pixels
    assert np.linalg.norm(r1) < 1e-2 * np.linalg.norm(r0)


def test_refine_projection_wrt_the_pixels():
    """The fitted P as a function of the measured pixels (implicit differentiation through
    optimistix's least squares), and independent of the start."""
    _, P0, X, x = pinhole_scene(n=8)
    x = x + np.random.default_rng(3).normal(0.0, 0.3, x.shape)  # a residual to fit
    fitted = lambda x: refine_projection(P0, X, x).P  # noqa: E731
    J = jax.jit(jax.jacfwd(fitted))(x)
    # the fit's tolerance (1e-10) enters the differences as 1e-10 / h: a larger step here
    assert_derivative(J, central_jacobian(fitted, x, 1e-4), rtol=1e-4)
    J_start = jax.jit(jax.jacfwd(lambda P: refine_projection(P, X, x).P))(P0)
    assert np.abs(np.asarray(J_start)).max() < 1e-9 * np.abs(np.asarray(J)).max()


# --- the parametric rig of calibrate_rig ----------------------------------------------------

# A tilted detector (aspect, skew), a tilted and offset stage axis: every field in play.
RIG = StageRig(
    f=6000.0,
    u0=330.0,
    v0=280.0,
    rotation=[np.pi / 2 + 0.02, 0.01, -0.03],
    translation=[1.5, -2.0, 850.0],
    axis_angles=[0.02, -0.03],
    axis_offset=[1.0, -0.5],
    aspect=1.01,
    skew=0.3,
)
GAMMAS = np.deg2rad([0.0, 25.0, 50.0])


def full_rig_problem(n=8, seed=0):
    """The rig fit's problem with every parameter free (identity transform, zero start: q is
    the full vector of rig fields and angle offsets), exact pixels of a perturbed rig, one
    padding entry (weight 0), and the true q."""
    rng = np.random.default_rng(seed)
    V = GAMMAS.shape[0]
    target = rng.uniform(-40.0, 40.0, (n, 3))
    offsets = np.r_[0.0, rng.normal(0.0, 0.003, V - 1)]
    q_true = np.r_[ravel_pytree(RIG)[0], offsets[1:]]  # the fields in RigProblem's order
    Ps = np.asarray(jax.vmap(RIG.projection)(GAMMAS + offsets))
    x = np.stack([np.asarray(g.project(P, target)) for P in Ps])
    w = np.ones((V, n))
    w[1, -1], x[1, -1] = 0.0, 0.0  # a marker view 1 does not see
    p = q_true.shape[0]
    problem = RigProblem(
        X=jnp.asarray(np.broadcast_to(target, (V, n, 3))),
        x=jnp.asarray(x),
        w=jnp.asarray(w),
        gammas=jnp.asarray(GAMMAS),
        start=jnp.zeros(p),
        transform=jnp.eye(p),
    )
    return problem, q_true


def test_rig_residual_jacobian_matches_finite_differences_and_autodiff():
    problem, q_true = full_rig_problem()
    q = q_true * (1 + 1e-3 * np.random.default_rng(4).normal(size=q_true.shape))
    assert np.abs(np.asarray(rig_residuals(jnp.asarray(q_true), problem))).max() < 1e-9
    residuals = jax.jit(lambda q: rig_residuals(q, problem))
    fd = central_jacobian(residuals, q, steps_for(q))
    J = jax.jit(jax.jacfwd(residuals))(q)  # the hand-written chain rule (custom_jvp)
    assert_derivative(J, fd)
    assert np.all(np.asarray(J)[1, -1] == 0)  # padding has no derivative
    pointwise = jax.jit(jax.jacfwd(lambda q: pointwise_rig_residuals(q, problem)))(q)
    np.testing.assert_allclose(J, pointwise, rtol=1e-9, atol=1e-9 * np.abs(fd).max())


def test_gauss_newton_step_on_the_rig_reduces_the_residual():
    problem, q_true = full_rig_problem()
    rng = np.random.default_rng(5)
    q0 = q_true + steps_for(q_true) * 1e3 * rng.normal(size=q_true.shape)
    residuals = jax.jit(lambda q: rig_residuals(q, problem).reshape(-1))
    r0 = np.asarray(residuals(q0))
    J = np.asarray(jax.jit(jax.jacfwd(residuals))(q0))
    step = np.linalg.lstsq(J, -r0, rcond=None)[0]
    r1 = np.asarray(residuals(q0 + step))
    assert np.linalg.norm(r0) > 1.0  # pixels
    assert np.linalg.norm(r1) < 1e-2 * np.linalg.norm(r0)


def test_rig_problem_is_the_fit_of_calibrate_rig():
    """`rig_problem`'s whitened problem, solved by optimistix with `rig_solver`, gives
    `calibrate_rig`'s fit; its Jacobian is orthonormal at the start."""
    rng = np.random.default_rng(6)
    target = rng.uniform(-40.0, 40.0, (10, 3))
    gammas = np.deg2rad([0.0, 20.0, 40.0, 60.0])
    xs = [np.asarray(g.project(RIG.projection(t), target)) for t in gammas]
    xs = [x + rng.normal(0.0, 0.1, x.shape) for x in xs]
    problem, q0 = rig_problem(xs, gammas, target, intrinsics="general")
    J = np.asarray(rig_jacobian(q0, problem))
    assert J.shape == (4 * 10 * 2, q0.shape[0])
    np.testing.assert_allclose(J.T @ J, np.eye(q0.shape[0]), atol=1e-6)
    sol = optx.least_squares(
        rig_residuals, rig_solver(1e-4, 1e-4), q0, problem, max_steps=256, throw=False
    )
    assert sol.result == optx.RESULTS.successful
    fit = calibrate_rig(xs, gammas, target, intrinsics="general")
    np.testing.assert_allclose(
        problem.projections(sol.value), fit.projections, rtol=1e-9, atol=1e-9
    )
    np.testing.assert_allclose(problem.rig(sol.value).f, fit.rig.f, rtol=1e-9)
    np.testing.assert_allclose(problem.angle_offsets(sol.value), fit.angle_offsets, atol=1e-12)


def test_stage_rig_projection_wrt_stage_angle_and_fields():
    gamma = np.asarray(0.4)
    assert_derivative(
        jax.jit(jax.jacfwd(RIG.projection))(gamma), central_jacobian(RIG.projection, gamma, 1e-6)
    )
    # w.r.t. every field: the rig as a pytree against differences on its parameter vector
    v, of_vector_fields = ravel_pytree(RIG)
    of_vector = lambda v: of_vector_fields(v).projection(gamma)  # noqa: E731
    fd = central_jacobian(of_vector, v, steps_for(v))
    tree = jax.jit(jax.jacrev(lambda rig: rig.projection(gamma)))(RIG)
    columns = [np.asarray(leaf).reshape(3, 4, -1) for leaf in jax.tree.leaves(tree)]
    assert_derivative(np.concatenate(columns, axis=-1), fd)
    assert isinstance(tree, StageRig) and eqx.is_array(tree.f)


def test_rotation_from_vector_wrt_the_vector():
    for w, h in (([0.3, -0.5, 1.1], 1e-6), ([1e-7, -2e-7, 3e-7], 1e-9)):  # and the small branch
        w = jnp.asarray(w)
        fd = central_jacobian(rotation_from_vector, w, h)
        assert_derivative(jax.jit(jax.jacfwd(rotation_from_vector))(w), fd)
    # at 0 the derivative is the generator: dR/dw_k = [e_k]_x
    J = np.asarray(jax.jacfwd(rotation_from_vector)(jnp.zeros(3)))
    np.testing.assert_allclose(J[..., 2], [[0, -1, 0], [1, 0, 0], [0, 0, 0]], atol=1e-15)
