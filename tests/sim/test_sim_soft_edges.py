"""Soft edges (`edge_mm` > 0) against closed forms: the softened chord is exact where a ray
passes more than about an edge width inside a silhouette, never above the exact chord, and
exactly 0 on every ray that misses the object (no halo); line integrals of a sphere, a box
and a face-on slab, and the derivative across the soft band."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from finite_differences import assert_derivative, central_jacobian
from pixel_rays import pixel_rays

from xrayjax import sim

EDGE = 0.5  # mm
ENERGY = 60.0
RIG = sim.Rig(binning=32, energy_kev=ENERGY)  # 69 x 84 pixels of 5.12 mm
FINE = sim.Rig(binning=8, energy_kev=ENERGY)  # 276 x 336 pixels of 1.28 mm


def _sphere_distances(rig, gamma, center):
    """Distance (mm) from `center` to every pixel's ray."""
    centre, d = pixel_rays(rig.projection(gamma), rig.image_shape)
    along = (center - centre) @ d.reshape(-1, 3).T
    foot = centre + along.reshape(d.shape[:2])[..., None] * d
    return np.linalg.norm(foot - center, axis=-1)


@pytest.mark.parametrize("edge", [EDGE, 2.0])
def test_rendered_sphere_closed_form(edge):
    # The chord of a sphere is 2 sqrt(R^2 - rho^2) for a ray at distance rho from its centre:
    # soft chords equal it deeper than 2 edge widths, are exactly 0 off the sphere (10 edge
    # widths away in particular), never exceed it, and shrink steadily with rho between.
    center, radius, gamma = np.array([10.0, -15.0, 5.0]), 30.0, 0.4
    scene = sim.make_scene([sim.sphere(center, radius, "steel")])
    soft = np.asarray(sim.line_integrals(scene, FINE, gamma, edge_mm=edge))
    rho = _sphere_distances(FINE, gamma, center)
    mu = float(sim.mu_table(ENERGY)[sim.material_index("steel")])
    exact = mu * 2 * np.sqrt(np.maximum(radius**2 - rho**2, 0.0))
    deep, band = rho < radius - 2 * edge, (rho > radius - edge) & (rho < radius)
    far = rho > radius + 10 * edge
    assert deep.sum() > 50 and band.sum() > 5 and (far & (rho < 2 * radius)).sum() > 50
    np.testing.assert_allclose(soft[deep], exact[deep], rtol=1e-9)
    np.testing.assert_array_equal(soft[rho >= radius], 0.0)
    assert np.all(soft >= 0) and np.all(soft <= exact + 1e-9)
    assert np.all(soft[band] < exact[band])  # softened within an edge width
    order = np.argsort(rho.ravel())
    assert np.all(np.diff(soft.ravel()[order]) <= 1e-9)


def test_rendered_box_closed_form():
    # An axis-aligned box in the object frame (the frame the rays of P live in): the chord of
    # a ray is the overlap of its three slab intervals |x_i| <= h_i. Soft chords equal it
    # where it is at least one edge width, are exactly 0 where it is 0, never exceed it.
    center, half, gamma = np.array([5.0, 10.0, -8.0]), np.array([25.0, 15.0, 35.0]), 0.6
    scene = sim.make_scene([sim.box(center, half, "aluminium")])
    soft = np.asarray(sim.line_integrals(scene, FINE, gamma, edge_mm=EDGE))
    centre, d = pixel_rays(FINE.projection(gamma), FINE.image_shape)
    with np.errstate(divide="ignore"):
        t1 = (center - half - centre) / d
        t2 = (center + half - centre) / d
    lo = np.max(np.minimum(t1, t2), axis=-1)
    hi = np.min(np.maximum(t1, t2), axis=-1)
    mu = float(sim.mu_table(ENERGY)[sim.material_index("aluminium")])
    chord = np.maximum(hi - lo, 0.0)
    full, missed = chord >= EDGE + 1e-6, chord == 0
    assert full.sum() > 100 and missed.sum() > 100
    np.testing.assert_allclose(soft[full], mu * chord[full], rtol=1e-9)
    np.testing.assert_array_equal(soft[missed], 0.0)
    assert np.all(soft >= 0) and np.all(soft <= mu * chord + 1e-9)


def test_soft_edge_derivative_matches_finite_differences():
    # Line integrals of pixels whose rays cross the sphere's soft band, as functions of its
    # centre: autodiff against central differences; pixels off the sphere have gradient 0.
    center, radius, gamma = np.array([10.0, -15.0, 5.0]), 30.0, 0.4
    edge = 2.0
    scene = sim.make_scene([sim.sphere(center, radius, "steel")])
    rho = _sphere_distances(FINE, gamma, center)
    band = np.argwhere((rho > radius - 0.9 * edge) & (rho < radius - 0.1 * edge))[::7]
    off = np.argwhere((rho > radius + 0.2) & (rho < radius + 3 * edge))[::7]
    assert len(band) > 5 and len(off) > 5

    def pixels(c, where):
        posed = eqx.tree_at(lambda sc: sc.groups[0].center, scene, c[None])
        L = sim.line_integrals(posed, FINE, gamma, edge_mm=edge)
        return L[where[:, 0], where[:, 1]]

    f = jax.jit(lambda c: pixels(c, band))
    J = jax.jit(jax.jacfwd(f))(jnp.asarray(center))
    fd = central_jacobian(f, center)
    assert_derivative(J, fd)
    assert np.abs(fd).max() > 0.1  # the band's chords move with the centre: a real test
    off_jacobian = jax.jit(jax.jacfwd(lambda c: pixels(c, off)))(jnp.asarray(center))
    np.testing.assert_array_equal(np.asarray(off_jacobian), 0.0)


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
