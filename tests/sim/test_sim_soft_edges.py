"""Soft edges (`edge_mm` > 0) against closed forms: the softened chord is exact where a ray
passes more than about an edge width inside a silhouette, never above the exact chord, and
exactly 0 on every ray that misses the object (no halo), in the chord itself and in rendered
line integrals of a sphere and a face-on slab."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from finite_differences import central_jacobian

from xrayjax import sim
from xrayjax.sim._render import _chord, _relu

EDGE = 0.5  # mm
ENERGY = 60.0
RIG = sim.Rig(binning=32, energy_kev=ENERGY)  # 69 x 84 pixels of 5.12 mm


def _sphere_rays(radius, rho, direction):
    """Unit rays along `direction` whose distance to the centre of a sphere is `rho`, their
    origins 3 radii before it; and the exact chords 2 sqrt(R^2 - rho^2)."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    normal = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0])
    normal /= np.linalg.norm(normal)
    p = rho[:, None] * normal[None, :] - 3 * radius * d[None, :]
    exact = 2 * np.sqrt(np.maximum(radius**2 - rho**2, 0.0))
    return [jnp.asarray(p[:, i]) for i in range(3)], [jnp.asarray(d[i]) for i in range(3)], exact


def _primitive_chord(p, d, size, kind, edge):
    return np.asarray(_chord(p, d, jnp.asarray(size, float), jnp.asarray(kind), edge))


def test_ramp_is_exactly_relu_outside_its_band():
    tau = 0.7
    x = jnp.linspace(-3.0, 3.0, 601)
    y = np.asarray(_relu(x, tau, True))
    xs = np.asarray(x)
    np.testing.assert_array_equal(y[xs <= 0], 0.0)
    np.testing.assert_array_equal(y[xs >= tau], xs[xs >= tau])
    assert np.all(y >= 0) and np.all(y <= np.maximum(xs, 0.0)) and np.all(np.diff(y) >= 0)
    # first and second derivatives continuous at both ends of the band (0 and 1, then 0)
    d1 = jax.vmap(jax.grad(lambda v: _relu(v, tau, True)))
    d2 = jax.vmap(jax.grad(jax.grad(lambda v: _relu(v, tau, True))))
    ends = jnp.asarray([-1e-9, 1e-9, tau - 1e-9, tau + 1e-9])
    np.testing.assert_allclose(np.asarray(d1(ends)), [0.0, 0.0, 1.0, 1.0], atol=1e-7)
    np.testing.assert_allclose(np.asarray(d2(ends)), 0.0, atol=1e-6)


@pytest.mark.parametrize("direction", [(0.0, 0.0, 1.0), (0.3, -0.5, 0.8)])
def test_sphere_chord_closed_form(direction):
    radius = 10.0
    rho = np.linspace(0.0, radius + 12 * EDGE, 721)
    p, d, exact = _sphere_rays(radius, rho, direction)
    hard = _primitive_chord(p, d, [radius] * 3, 0, 0.0)
    soft = _primitive_chord(p, d, [radius] * 3, 0, EDGE)
    np.testing.assert_allclose(hard, exact, rtol=1e-12, atol=1e-9)
    deep = rho <= radius - 2 * EDGE
    np.testing.assert_allclose(soft[deep], exact[deep], rtol=1e-12, atol=1e-9)
    # exactly zero off the sphere, beyond 10 edge widths in particular
    assert np.all(soft[rho >= radius] == 0.0) and np.any(rho > radius + 10 * EDGE)
    assert np.all(soft >= 0) and np.all(soft <= exact + 1e-9)
    assert np.all(np.diff(soft) <= 1e-12)  # shrinks steadily towards the silhouette
    band = (rho > radius - EDGE) & (rho < radius)  # within an edge width: softened
    assert np.all(soft[band] < exact[band]) and np.all(soft[band][:-1] > 0)


def test_box_chord_closed_form():
    # Rays in the x-z plane at angle theta to z, through (x0, 0, 0), of a box of half extents
    # (a, b, c): the chord is the overlap of |x0 + t sin| <= a and |t cos| <= c.
    a, b, c = 6.0, 4.0, 3.0
    x0 = np.linspace(-a - 20.0, a + 20.0, 801)
    for theta in (0.0, 0.4, 1.2):
        s, co = np.sin(theta), np.cos(theta)
        if s == 0:
            exact = np.where(np.abs(x0) <= a, 2 * c, 0.0)
        else:
            lo = np.maximum((-a - x0) / s, -c / co)
            hi = np.minimum((a - x0) / s, c / co)
            exact = np.maximum(hi - lo, 0.0)
        p = [jnp.asarray(x0), jnp.zeros_like(jnp.asarray(x0)), jnp.zeros_like(jnp.asarray(x0))]
        d = [jnp.asarray(s), jnp.asarray(0.0), jnp.asarray(co)]
        hard = _primitive_chord(p, d, [a, b, c], 1, 0.0)
        soft = _primitive_chord(p, d, [a, b, c], 1, EDGE)
        inside = np.abs(x0) < a - 1e-9  # rays on a face are neither in nor out
        np.testing.assert_allclose(hard[inside | (exact == 0)], exact[inside | (exact == 0)])
        full = exact >= EDGE
        np.testing.assert_allclose(soft[full], exact[full], rtol=1e-12)
        assert np.all(soft[exact == 0] == 0.0)
        assert np.all(soft >= 0) and np.all(soft <= exact + 1e-9)


def test_soft_chord_derivative_is_continuous():
    # d chord / d rho by autodiff against central differences across the soft band, and
    # exactly 0 off the sphere.
    radius = 10.0

    def chord(rho):
        p, d, _ = _sphere_rays(radius, np.zeros(1), (0.0, 0.0, 1.0))
        p = [rho + p[0], p[1], p[2]]  # the normal of the ray family is along x here
        return _chord(p, d, jnp.full(3, radius), jnp.asarray(0), EDGE)[0]

    grad = jax.jit(jax.grad(chord))
    for rho in (radius - 1.5 * EDGE, radius - 0.5 * EDGE, radius - 0.05 * EDGE):
        fd = central_jacobian(chord, np.asarray(rho))
        assert float(grad(rho)) == pytest.approx(float(fd), rel=1e-5)
        assert float(fd) < 0
    assert float(grad(radius + 0.01)) == 0.0 and float(grad(radius + 10 * EDGE)) == 0.0


def _rays(P, shape):
    """Camera centre and unit ray directions of every pixel, from P alone (NumPy)."""
    P = np.asarray(P)
    M, p4 = P[:, :3], P[:, 3]
    centre = -np.linalg.solve(M, p4)
    rows, cols = shape
    v, u = np.mgrid[0:rows, 0:cols]
    pix = np.stack([u, v, np.ones_like(u)], -1).astype(float)
    d = pix @ np.linalg.inv(M).T
    return centre, d / np.linalg.norm(d, axis=-1, keepdims=True)


def test_rendered_sphere_has_no_halo():
    center, radius, gamma = np.array([10.0, -15.0, 5.0]), 30.0, 0.4
    scene = sim.make_scene([sim.sphere(center, radius, "steel")])
    soft = np.asarray(sim.line_integrals(scene, RIG, gamma, edge_mm=EDGE))
    centre, d = _rays(RIG.projection(gamma), RIG.image_shape)
    along = (center - centre) @ d.reshape(-1, 3).T
    foot = centre + along.reshape(d.shape[:2])[..., None] * d
    rho = np.linalg.norm(foot - center, axis=-1)
    mu = float(sim.mu_table(ENERGY)[sim.material_index("steel")])
    exact = mu * 2 * np.sqrt(np.maximum(radius**2 - rho**2, 0.0))
    deep, far = rho < radius - 2 * EDGE, rho > radius + 10 * EDGE
    assert deep.sum() > 50 and (far & (rho < 2 * radius)).sum() > 50  # rays in its window
    np.testing.assert_allclose(soft[deep], exact[deep], rtol=1e-9)
    np.testing.assert_array_equal(soft[far], 0.0)
    assert np.all(soft >= 0) and np.all(soft <= exact + 1e-9)


def test_rendered_face_on_slab_has_no_halo():
    # Face-on (normal along the beam at gamma = 0) and 2 mm thick: every ray through the
    # plate away from its rim has a chord longer than the edge, so soft equals hard there;
    # away from the plate both are exactly 0.
    texture = np.random.default_rng(0).uniform(0.2, 1.0, (8, 12))
    plate = sim.slab((0.0, 0.0, 0.0), (60.0, 40.0), 2.0, texture, "aluminium", (-np.pi / 2, 0, 0))
    scene = sim.make_scene([plate])
    hard = np.asarray(sim.line_integrals(scene, RIG, 0.0))
    soft = np.asarray(sim.line_integrals(scene, RIG, 0.0, edge_mm=EDGE))
    padded = np.pad(hard > 0, 1)
    shifts = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
    rows, cols = hard.shape
    neighbours = np.stack(
        [padded[1 + dy : 1 + dy + rows, 1 + dx : 1 + dx + cols] for dy, dx in shifts]
    )
    inner, outer = neighbours.all(axis=0), ~neighbours.any(axis=0)
    assert inner.sum() > 100 and outer.sum() > 100
    np.testing.assert_allclose(soft[inner], hard[inner], rtol=1e-12)
    np.testing.assert_array_equal(soft[outer], 0.0)
    assert np.all(soft >= 0)
