"""Derivatives of the geometry against central finite differences (float64).

Every check compares a full Jacobian from `jax.jacfwd` or `jax.grad` / `jax.jacrev` with
central differences at non-degenerate inputs: points off their epipolar lines (the distances
are absolute values), views at distinct stage angles, points inside the images.

Steps and tolerances: a central difference has truncation error O(h^2 f''') and rounding
error O(eps |f| / h); with h = 1e-6 on inputs of unit scale (pixels, mm, radians) both are
below 1e-8 relative, so rtol = 1e-5 leaves a wide margin. The entries of a projection matrix
span six orders of magnitude (pixels times mm), so its step is relative per entry
(1e-7 |P_ab|, floored at 1e-3 of the largest entry of its row). Entries that vanish
analytically come out of the differences as rounding noise, which `atol` (1e-7 of the
largest entry) absorbs.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from finite_differences import assert_derivative, central_jacobian
from scenes_geometry import project_np, random_points, random_views

from xrayjax import geometry as g

RTOL = 1e-5
H = 1e-6

# A stage rig: the source 700 mm from the stage axis, 4000 px focal length, a 2688 x 2208 panel.
K = np.array([[4000.0, 0.5, 1344.0], [0.0, 4010.0, 1104.0], [0.0, 0.0, 1.0]])
TILT = 0.1
T0 = np.array([3.0, -4.0, 700.0])
GAMMAS = (0.0, 0.35, 0.8)  # stage angles of three views, radians
X0 = np.array([20.0, -15.0, 30.0])  # a point of the object, mm


def stage_projection(gamma):
    """P of the view at stage angle `gamma` (object Z axis = stage axis)."""
    R = g.rotation_x(-jnp.pi / 2 + TILT) @ g.rotation_z(gamma)
    return g.projection_matrix(K, R, jnp.asarray(T0))


def relative_steps(P, rel=1e-7):
    P = np.abs(np.asarray(P))
    return rel * np.maximum(P, 1e-3 * P.max(axis=-1, keepdims=True))


@pytest.fixture
def views():
    """Three random views of one rig (well separated stage angles) and a point."""
    Ps, rng = random_views(3, 3)
    X = random_points(rng, 1)[0]
    return [np.asarray(P) for P in Ps], X


def test_project_wrt_point_and_matrix(views):
    (P, *_), X = views
    fd_X = central_jacobian(lambda X: g.project(P, X), X)
    assert_derivative(jax.jit(jax.jacfwd(g.project, argnums=1))(P, X), fd_X)
    assert_derivative(jax.jit(jax.jacrev(g.project, argnums=1))(P, X), fd_X)
    fd_P = central_jacobian(lambda P: g.project(P, X), P, relative_steps(P))
    assert_derivative(jax.jit(jax.jacfwd(g.project, argnums=0))(P, X), fd_P)
    assert_derivative(jax.jit(jax.jacrev(g.project, argnums=0))(P, X), fd_P)


def test_projection_matrix_wrt_rotation_angles_and_translation():
    def P_of(theta):
        R = g.rotation_matrix(theta[0], theta[1], theta[2])
        return g.projection_matrix(K, R, theta[3:])

    theta = np.array([-1.4, 0.2, 0.3, 3.0, -4.0, 700.0])  # (wx, wy, wz) rad, t mm
    assert_derivative(jax.jit(jax.jacfwd(P_of))(theta), central_jacobian(P_of, theta))
    # and the pixel of a 3D point through it
    pixel = lambda theta: g.project(P_of(theta), X0)  # noqa: E731
    assert_derivative(jax.jit(jax.jacrev(pixel))(theta), central_jacobian(pixel, theta))


def test_epipolar_distances_through_fundamental_wrt_projections_and_points(views):
    """Eq. 5 and its symmetric and Sampson variants of `fundamental_from_projections(P_i, P_j)`."""
    (P_i, P_j, _), X = views
    x_i = project_np(P_i, X[None])[0]
    x_j = project_np(P_j, X[None])[0] + np.array([3.0, -2.0])  # off the epipolar line

    def d(P_i, P_j, x_i, x_j):
        F = g.fundamental_from_projections(P_i, P_j)
        return jnp.stack(
            [
                g.epipolar_distance(F, x_i, x_j),
                g.symmetric_epipolar_distance(F, x_i, x_j),
                g.sampson_distance(F, x_i, x_j),
            ]
        )

    args = [jnp.asarray(a) for a in (P_i, P_j, x_i, x_j)]
    assert np.all(np.asarray(d(*args)) > 0.5)
    jacobians = jax.jit(jax.jacrev(d, argnums=(0, 1, 2, 3)))(*args)
    steps = [relative_steps(P_i), relative_steps(P_j), H, H]
    for argnum, (J, h) in enumerate(zip(jacobians, steps, strict=True)):

        def f(value, argnum=argnum):
            return d(*args[:argnum], value, *args[argnum + 1 :])

        assert_derivative(J, central_jacobian(f, args[argnum], h))


def test_epipolar_and_trifocal_distances_wrt_the_stage_angles():
    """d0 (eq. 5) and d1 (eq. 6) of fixed detections as the stage angle of each view moves."""
    xs = [np.asarray(g.project(stage_projection(t), X0)) for t in GAMMAS]
    x_k = xs[2] + np.array([2.0, 1.5])  # off the transferred point and the epipolar lines

    def distances(gammas):
        Ps = [stage_projection(t) for t in gammas]
        T = g.trifocal_from_projections(*Ps)
        d1 = g.trifocal_distance(T, xs[0], xs[1], x_k)
        d0 = [
            g.epipolar_distance(g.fundamental_from_projections(Ps[a], Ps[2]), xs[a], x_k)
            for a in (0, 1)
        ]
        return jnp.stack([d1, *d0])

    gammas = np.asarray(GAMMAS)
    assert np.all(np.asarray(distances(gammas)) > 0.5)
    J = jax.jit(jax.jacrev(distances))(gammas)  # (3 distances, 3 stage angles), reverse mode
    assert_derivative(J, central_jacobian(distances, gammas))


def test_transfer_point_and_distance_tensor_wrt_points_and_angle():
    Ps = [stage_projection(t) for t in GAMMAS]
    T = g.trifocal_from_projections(*Ps)
    X1 = np.array([-40.0, 10.0, 5.0])
    x_i = np.stack([g.project(Ps[0], X0), g.project(Ps[0], X1)])
    x_j = np.stack([g.project(Ps[1], X0), g.project(Ps[1], X1)]) + np.array([0.5, -0.3])
    x_k = np.stack([g.project(Ps[2], X0), g.project(Ps[2], X1)]) + np.array([[2.0, 1.0]])
    J_i, J_j = jax.jit(jax.jacfwd(g.transfer_point, argnums=(1, 2)))(T, x_i[0], x_j[0])
    assert_derivative(J_i, central_jacobian(lambda x: g.transfer_point(T, x, x_j[0]), x_i[0]))
    assert_derivative(J_j, central_jacobian(lambda x: g.transfer_point(T, x_i[0], x), x_j[0]))

    def table(gamma):
        T = g.trifocal_from_projections(Ps[0], stage_projection(gamma), Ps[2])
        return g.trifocal_distance_tensor(T, x_i, x_j, x_k)  # (2, 2, 2)

    gamma = np.asarray(GAMMAS[1])
    assert np.all(np.asarray(table(gamma)) > 0.5)
    assert_derivative(jax.jit(jax.jacfwd(table))(gamma), central_jacobian(table, gamma))


def test_triangulate_wrt_image_points(views):
    Ps, X = views
    Ps = np.stack(Ps)
    rng = np.random.default_rng(7)
    xs = np.stack([project_np(P, X[None])[0] for P in Ps]) + rng.normal(size=(3, 2))
    J_P, J_x = jax.jit(jax.jacfwd(g.triangulate, argnums=(0, 1)))(Ps, xs)
    fd = central_jacobian(lambda xs: g.triangulate(Ps, xs), xs)
    assert_derivative(J_x, fd)
    assert_derivative(jax.jit(jax.jacrev(g.triangulate, argnums=1))(Ps, xs), fd)
    # and w.r.t. the projection matrices
    assert_derivative(J_P, central_jacobian(lambda P: g.triangulate(P, xs), Ps, relative_steps(Ps)))


def test_triangulate_of_projections_has_identity_jacobian(views):
    """X -> its pixels in three views -> triangulated X is the identity, so is its Jacobian."""
    Ps, X = views
    Ps = jnp.asarray(np.stack(Ps))
    round_trip = lambda X: g.triangulate(Ps, jax.vmap(g.project, (0, None))(Ps, X))  # noqa: E731
    np.testing.assert_allclose(jax.jit(jax.jacfwd(round_trip))(X), np.eye(3), atol=1e-8)
    np.testing.assert_allclose(jax.jit(jax.jacrev(round_trip))(X), np.eye(3), atol=1e-8)


def test_camera_center_and_decomposition_wrt_projection():
    P = np.asarray(g.projection_matrix(K, g.rotation_matrix(-1.4, 0.2, 0.3), jnp.asarray(T0)))
    steps = relative_steps(P)
    assert_derivative(
        jax.jit(jax.jacfwd(g.camera_center))(P), central_jacobian(g.camera_center, P, steps)
    )
    for part in range(3):  # K, R, t

        def f(P, part=part):
            return g.decompose_projection(P)[part]

        assert_derivative(jax.jit(jax.jacfwd(f))(P), central_jacobian(f, P, steps))


# A model of the size of GDXray's C0001 (768 x 572 pixels, strong screen curvature).
HYPERBOLIC = dict(alpha=4.72, u0=280.0, v0=380.0, f=880.0, a=330.0, b=330.0, kx=1.2, ky=1.2)


def test_hyperbolic_model_wrt_point_and_parameters():
    Hp = np.eye(4)
    Hp[:3, :3] = np.asarray(g.rotation_matrix(0.03, 0.0, 0.4))
    Hp[:3, 3] = [1.3, 88.0, 510.0]
    X = np.array([10.0, -20.0, 15.0])
    model = g.HyperbolicModel(**HYPERBOLIC)
    fd = central_jacobian(lambda X: g.project_hyperbolic(model, Hp, X), X)
    assert_derivative(jax.jit(jax.jacfwd(g.project_hyperbolic, argnums=2))(model, Hp, X), fd)
    # the eight model parameters, as one pytree (the model) and as a vector
    values = np.array(list(HYPERBOLIC.values()))
    of_params = lambda v: g.project_hyperbolic(g.HyperbolicModel(*v), Hp, X)  # noqa: E731
    fd = central_jacobian(of_params, values, relative_steps(values))
    grads = jax.jit(jax.jacrev(g.project_hyperbolic))(model, Hp, X)
    by_field = np.stack([np.asarray(getattr(grads, k)) for k in HYPERBOLIC], axis=-1)
    assert_derivative(by_field, fd)
    w = np.asarray(g.project_hyperbolic(model, Hp, X))
    undistort = lambda w: g.undistort_hyperbolic(model, w)  # noqa: E731
    assert_derivative(jax.jit(jax.jacfwd(undistort))(w), central_jacobian(undistort, w))
    linear = lambda v: g.linear_projection(g.HyperbolicModel(*v), Hp)  # noqa: E731
    assert_derivative(
        jax.jit(jax.jacfwd(linear))(values), central_jacobian(linear, values, values * 1e-7)
    )


def test_jit_and_vmap_of_grad_match_finite_differences(views):
    """`jax.jit(jax.grad(...))` and `jax.vmap(jax.grad(...))` of eq. 5 over many detections."""
    (P_i, P_j, _), _ = views
    rng = np.random.default_rng(5)
    Xs = random_points(rng, 16)
    x_i = project_np(P_i, Xs)
    x_j = project_np(P_j, Xs) + rng.uniform(2.0, 6.0, size=(16, 2)) * rng.choice([-1, 1], (16, 2))
    F = g.fundamental_from_projections(P_i, P_j)
    grad = jax.grad(g.epipolar_distance, argnums=(1, 2))
    batched = jax.jit(jax.vmap(grad, in_axes=(None, 0, 0)))(F, x_i, x_j)
    jitted = jax.jit(grad)
    for n in range(x_i.shape[0]):
        fd_i = central_jacobian(lambda x, n=n: g.epipolar_distance(F, x, x_j[n]), x_i[n])
        fd_j = central_jacobian(lambda x, n=n: g.epipolar_distance(F, x_i[n], x), x_j[n])
        assert_derivative(batched[0][n], fd_i)
        assert_derivative(batched[1][n], fd_j)
        single = jitted(F, x_i[n], x_j[n])
        np.testing.assert_allclose(single[0], batched[0][n], rtol=1e-12)
        np.testing.assert_allclose(single[1], batched[1][n], rtol=1e-12)
