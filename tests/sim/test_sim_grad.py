"""Derivatives of the twin's renderer against central finite differences (float64).

The renderer samples: one ray per pixel, each adding exact chords through the primitives.
A summary of the image (its centre of mass and total line integral, the gray levels summed
over a window) is a smooth function of the stage angle and the object poses as long as no
pixel ray crosses a silhouette, and both autodiff and the differences see that same sampled
function. A step h = 1e-6 (radians, mm) moves the objects' points by less than 1e-4 mm, far
less than the distance of any pixel ray to a silhouette at these poses, so the comparison is
exact up to the differences' truncation error; chords next to a silhouette curve strongly (a
square root) and make that error the largest, below 1e-7 relative with exact chords
(`edge_mm=0`), so rtol = 1e-5 holds with a wide margin for hard and softened edges alike.
`atol` (1e-7 of the largest entry) takes the rounding noise of derivatives that vanish (a
sphere's orientation).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from finite_differences import assert_derivative, central_jacobian

from xrayjax import sim

RIG = sim.Rig(binning=32)  # 69 x 84 pixels of 5.12 mm
GAMMA = 0.3
H = 1e-6
RTOL = 1e-5


def scene():
    """A small sphere and a tilted box (two windowed groups of one member each)."""
    return sim.make_scene(
        [
            sim.sphere((30.0, 10.0, 20.0), 12.0, "aluminium"),
            sim.box((-40.0, 20.0, -30.0), (15.0, 10.0, 20.0), "pmma", (0.2, 0.3, 0.1)),
        ]
    )


def summary(L):
    """Centre of mass (column, row) of the line integrals and their sum."""
    rows, cols = L.shape
    u = jnp.arange(cols, dtype=L.dtype)[None, :]
    v = jnp.arange(rows, dtype=L.dtype)[:, None]
    mass = jnp.sum(L)
    return jnp.stack([jnp.sum(L * u) / mass, jnp.sum(L * v) / mass, mass])


def test_scene_is_two_single_member_groups():
    assert [group.center.shape[0] for group in scene().groups] == [1, 1]


@pytest.mark.parametrize("edge_mm", [0.0, 0.5])
def test_line_integrals_wrt_stage_angle(edge_mm):
    sc = scene()
    f = jax.jit(lambda gamma: summary(sim.line_integrals(sc, RIG, gamma, edge_mm=edge_mm)))
    gamma = np.asarray(GAMMA)
    J = jax.jit(jax.jacrev(f))(gamma)  # reverse mode: the three rows by jax.grad
    fd = central_jacobian(f, gamma)
    assert_derivative(J, fd)
    assert abs(float(fd[0])) > 1.0  # the centre of mass moves: a real test


def test_line_integrals_wrt_object_pose():
    """The centres (mm) and angles (rad) of both primitives."""
    sc = scene()

    def f(pose):
        posed = eqx.tree_at(
            lambda s: [leaf for gr in s.groups for leaf in (gr.center, gr.angles)],
            sc,
            [pose[i, k : k + 1] for i in range(2) for k in range(2)],
        )
        return summary(sim.line_integrals(posed, RIG, GAMMA))

    pose = np.stack([np.concatenate([gr.center, gr.angles]) for gr in sc.groups])  # (2, 2, 3)
    f = jax.jit(f)
    J = jax.jit(jax.jacfwd(f))(pose)
    fd = central_jacobian(f, pose)
    assert_derivative(J, fd)
    assert np.abs(fd[:, 1, 1]).max() > 1e-3  # the box's orientation matters


def test_render_wrt_stage_angle():
    """Gray levels (blur, scatter, tone curve) summed over a window around the objects."""
    sc = scene()
    window = (slice(15, 55), slice(20, 65))
    f = jax.jit(lambda gamma: jnp.sum(sim.render(sc, RIG, gamma, edge_mm=0.5)[window]))
    gamma = np.asarray(GAMMA)
    grad = jax.jit(jax.grad(f))(gamma)
    fd = central_jacobian(f, gamma)
    assert_derivative(grad, fd)
    assert abs(float(fd)) > 1.0


def test_threat_box_wrt_stage_angle_and_threat_pose():
    """The box edges are extremes of projected outline points: differentiable wherever one
    point attains each extreme and the box is not clipped by the image border."""
    threat = sim.procedural_threat(
        "razor_blade", center=(10.0, -5.0, 15.0), angles=(-1.2, 0.3, 0.2)
    )
    sc = sim.make_scene([sim.sphere((30.0, 10.0, 20.0), 12.0, "aluminium")], threat=threat)
    rows, cols = RIG.image_shape
    box = np.asarray(sim.threat_box(sc, RIG, GAMMA))
    assert 0 < box[0] < box[2] < cols - 1 and 0 < box[1] < box[3] < rows - 1
    of_gamma = lambda gamma: sim.threat_box(sc, RIG, gamma)  # noqa: E731
    gamma = np.asarray(GAMMA)
    assert_derivative(jax.jit(jax.jacfwd(of_gamma))(gamma), central_jacobian(of_gamma, gamma))

    def of_pose(pose):
        posed = eqx.tree_at(
            lambda s: (s.threat.center, s.threat.angles), sc, (pose[None, :3], pose[None, 3:])
        )
        return sim.threat_box(posed, RIG, GAMMA)

    pose = np.concatenate([sc.threat.center[0], sc.threat.angles[0]])
    assert_derivative(jax.jit(jax.jacrev(of_pose))(pose), central_jacobian(of_pose, pose))
