"""Derivatives of the Q-learning and of the multi-view constraints against central finite
differences and closed forms (float64).

`value_iteration` runs a `lax.while_loop` (until no entry of Q changes by more than `tol`),
so it is differentiated in forward mode (`jax.jacfwd`); reverse mode (`jax.grad`) needs a
fixed number of sweeps, e.g. `bellman_update` in a `lax.scan`, checked here too. Q is
differentiable wherever the greedy action of every state is unique (the max in the Bellman
update has no tie), so the MDP is a random one without ties; there the derivatives also have
a closed form: with the greedy policy fixed, `Q = A (R + discount M Q)`, `M` the transitions
into the greedy actions and `A` the allowed mask, so `dQ/dR = (I - discount A M)^-1 A`.

Steps and tolerances: h = 1e-6 on rewards and discount (unit scale); the stopping tolerance
1e-13 keeps the truncation of the loop below 1e-13 / h = 1e-7 of the differences, so
rtol = 1e-5; the closed forms are met to 1e-9.
"""

import jax
import jax.numpy as jnp
import numpy as np
from finite_differences import assert_derivative, central_jacobian

from xrayjax import active, geometry as g, sim

RTOL = 1e-5
H = 1e-6
TOL = 1e-13
DISCOUNT = 0.8


def random_mdp(seed=0, states=4, actions=3):
    rng = np.random.default_rng(seed)
    transitions = rng.uniform(0.1, 1.0, (states, actions, states))
    transitions /= transitions.sum(axis=-1, keepdims=True)
    rewards = rng.normal(size=(states, actions))
    allowed = np.ones((states, actions), bool)
    allowed[0, 2] = allowed[2, 0] = False
    return transitions, rewards, allowed


def q_of(transitions, rewards, discount, allowed):
    return active.value_iteration(transitions, rewards, discount, allowed=allowed, tol=TOL).q


def closed_form(transitions, rewards, discount, allowed):
    """`(Q, dQ/dR (S, A, S, A), dQ/d discount (S, A))` at the greedy policy of Q."""
    q = np.asarray(q_of(transitions, rewards, discount, allowed))
    s, a = rewards.shape
    greedy = np.argmax(np.where(allowed, q, -np.inf), axis=1)
    M = np.zeros((s, a, s, a))
    M[:, :, np.arange(s), greedy] = transitions
    M = M.reshape(s * a, s * a)
    A = np.diag(allowed.reshape(-1).astype(float))
    inverse = np.linalg.inv(np.eye(s * a) - discount * A @ M)
    dR = (inverse @ A).reshape(s, a, s, a)
    dd = (inverse @ A @ M @ q.reshape(-1)).reshape(s, a)
    return q, dR, dd


def test_mdp_has_unique_greedy_actions():
    transitions, rewards, allowed = random_mdp()
    q = np.sort(np.where(allowed, q_of(transitions, rewards, DISCOUNT, allowed), -np.inf), axis=1)
    assert np.all(q[:, -1] - q[:, -2] > 1e-2)


def test_value_iteration_wrt_rewards_and_discount():
    transitions, rewards, allowed = random_mdp()
    of_rewards = lambda r: q_of(transitions, r, DISCOUNT, allowed)  # noqa: E731
    of_discount = lambda d: q_of(transitions, rewards, d, allowed)  # noqa: E731
    J_R = jax.jit(jax.jacfwd(of_rewards))(rewards)
    J_d = jax.jit(jax.jacfwd(of_discount))(DISCOUNT)
    assert_derivative(J_R, central_jacobian(of_rewards, rewards))
    assert_derivative(J_d, central_jacobian(of_discount, np.asarray(DISCOUNT)))
    _, dR, dd = closed_form(transitions, rewards, DISCOUNT, allowed)
    np.testing.assert_allclose(J_R, dR, atol=1e-9)
    np.testing.assert_allclose(J_d, dd, atol=1e-9)


def test_value_iteration_wrt_transition_logits():
    """Transitions as a softmax of logits (each row stays a distribution)."""
    transitions, rewards, allowed = random_mdp()
    logits = np.log(transitions)

    def of_logits(z):
        return q_of(jax.nn.softmax(z, axis=-1), rewards, DISCOUNT, allowed)

    J = jax.jit(jax.jacfwd(of_logits))(logits)
    assert_derivative(J, central_jacobian(of_logits, logits))


def test_grad_through_fixed_bellman_sweeps():
    """Reverse mode: `jax.grad` through 300 sweeps of `bellman_update` in a `lax.scan`
    (contraction 0.8^300 ~ 1e-29) equals the closed form of the fixed point."""
    transitions, rewards, allowed = random_mdp()
    _, dR, dd = closed_form(transitions, rewards, DISCOUNT, allowed)
    T, M = jnp.asarray(transitions), jnp.asarray(allowed)

    def sweeps(rewards, discount):
        def sweep(q, _):
            return active.bellman_update(q, T, rewards, M, discount), None

        return jax.lax.scan(sweep, jnp.zeros_like(rewards), None, length=300)[0]

    for s, a in ((1, 0), (3, 2)):
        entry = lambda r, d, s=s, a=a: sweeps(r, d)[s, a]  # noqa: E731
        g_R, g_d = jax.jit(jax.grad(entry, argnums=(0, 1)))(
            jnp.asarray(rewards), jnp.asarray(DISCOUNT)
        )
        np.testing.assert_allclose(g_R, dR[s, a], atol=1e-9)
        np.testing.assert_allclose(g_d, dd[s, a], atol=1e-9)


def test_value_iteration_vmapped_jacobian_over_discounts():
    """`jax.vmap(jax.jacfwd(...))` over discounts, as in a discount ablation."""
    transitions, rewards, allowed = random_mdp()
    discounts = np.array([0.5, 0.7, 0.9])
    J = jax.jit(jax.vmap(jax.jacfwd(lambda d: q_of(transitions, rewards, d, allowed))))(discounts)
    for n, d in enumerate(discounts):
        fd = central_jacobian(lambda d: q_of(transitions, rewards, d, allowed), np.asarray(d))
        assert_derivative(J[n], fd)


def test_q_learning_wrt_rewards():
    """Sampled Q-learning with a fixed key: the episodes are fixed, Q is piecewise linear
    in the rewards (the learning rate 0.5 keeps it off the exact fixed point)."""
    transitions, rewards, allowed = random_mdp()
    key = jax.random.key(0)

    def learned(r):
        result = active.q_learning(
            key, transitions, r, DISCOUNT, allowed=allowed, alpha=0.5, episodes=40, steps=8
        )
        return result.q

    J = jax.jit(jax.jacrev(learned))(rewards)
    assert_derivative(J, central_jacobian(learned, rewards))
    assert np.abs(np.asarray(J)).max() > 0.1


# --- the continuous distances behind multiview_consistency -----------------------------------

RIG = sim.Rig(binning=16)
POINTS = np.array([[20.0, -15.0, 30.0], [-40.0, 10.0, 5.0]])  # mm


def detections(gammas, seed=0):
    """Projection matrices and detection centres (pixels, a few off the exact projections)."""
    Ps = jnp.stack([RIG.projection(t) for t in gammas])
    rng = np.random.default_rng(seed)
    xs = np.stack([np.asarray(g.project(P, POINTS)) for P in Ps])
    return Ps, jnp.asarray(xs + rng.uniform(1.0, 3.0, xs.shape) * rng.choice([-1.0, 1.0], xs.shape))


def test_pairwise_epipolar_distances_wrt_centres():
    """The (N, N) table of max(d0 forward, d0 backward) (eq. 5) of two views."""
    Ps, xs = detections(np.deg2rad([0.0, 30.0]))

    def table(xs):
        return active.pairwise_epipolar_distances(Ps[0], Ps[1], xs[0], xs[1])

    assert np.all(np.asarray(table(xs)) > 0.1)
    J = jax.jit(jax.jacrev(table))(xs)
    assert_derivative(J, central_jacobian(table, xs))


def test_triple_trifocal_distances_wrt_centres():
    """The (N, N, N) table of d1 (eq. 6) of three views."""
    Ps, xs = detections(np.deg2rad([0.0, 30.0, 60.0]))

    def table(xs):
        return active.triple_trifocal_distances(Ps[0], Ps[1], Ps[2], xs[0], xs[1], xs[2])

    assert np.all(np.asarray(table(xs)) > 0.1)
    J = jax.jit(jax.jacrev(table))(xs)
    assert_derivative(J, central_jacobian(table, xs))
