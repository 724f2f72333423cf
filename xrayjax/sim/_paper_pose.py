"""The paper's pose angles (alpha, beta, gamma) of the threat on the twin, in our convention.

The paper describes a pose by rotations about X (alpha), Y (beta) and Z (gamma, the stage
axis), face-on at alpha = gamma = 180 degrees, but fixes neither the axes' directions, nor the
order, nor the reference. Our convention (PAPER.md leaves it open):

- The view frame of a threat at a stage angle (and tilt): forward `f` the unit ray from the
  source to the threat's centre, up `u` the image's up direction made orthogonal to `f`, right
  `h = f x u`. On the central ray at tilt 0 it is the rig's object frame at stage angle 0: X
  right (image columns), Y along the beam, Z up (the stage axis).
- The face-on, upright pose is the procedural threat's default pose at stage angle 0: its
  local x axis (texture columns) right, its local y axis (texture rows) down, its plate normal
  (local z) along the beam, so that (alpha, beta, gamma) = (180, 0, 180) renders the twin's
  face-on training view.
- The threat's orientation in the view frame is `Rz(gamma - 180) Rx(alpha - 180) Ry(beta)`
  applied to the face-on pose: first beta, the in-plane rotation about the beam (the plate's
  normal at face-on), then alpha about the horizontal axis perpendicular to the beam, then
  gamma about the vertical, all right-handed about (right, forward, up). So beta > 0 turns
  the threat clockwise in the image, alpha > 180 tips its top towards the source, gamma > 180
  turns its right side away from the source. Turning the stage by +d degrees turns a threat
  on the stage axis by +d about the vertical, so its gamma grows by d (Table 2's rotations add
  to gamma: DE1 = 150 -(-30)-> D1 = 120 -(+60)-> GP = 180); off the axis the ray to the
  threat turns too.
- Ranges: alpha in [90, 270], beta in [-180, 180), gamma in [0, 360). At alpha = 90 or 270 the
  plate's normal is vertical and only beta + gamma (or beta - gamma) is defined.

The projected area of a thin plate relative to face-on is `|cos(alpha - 180) cos(gamma - 180)|`
(the cosine between its normal and the ray).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Real

from ._camera import rotation_matrix, rotation_x, rotation_y, rotation_z
from ._objects import Scene
from ._render import _check_angle
from ._rig import Rig

# The procedural threat's default angles (upright and face-on at stage angle 0).
_FACE_ON_ANGLES = (-jnp.pi / 2, 0.0, 0.0)


def _require_threat(scene, rig):
    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a Scene, got {type(scene).__name__}")
    if scene.threat is None:
        raise ValueError("scene: the scene has no threat (make_bag(..., threat=None)?)")
    if not isinstance(rig, Rig):
        raise TypeError(f"rig: expected a Rig, got {type(rig).__name__}")


def _view_frame(scene: Scene, rig: Rig, gamma, tilt):
    """`(R_view, B)`: the rig's rotation (object to source frame) and the columns (right,
    forward, up) of the threat's view frame, in the source frame."""
    R_view, t = rig.pose(gamma, tilt)
    c = R_view @ scene.threat.center[0] + t
    f = c / jnp.linalg.norm(c)
    up = jnp.asarray([0.0, -1.0, 0.0], f.dtype)  # image rows grow downwards
    u = up - jnp.dot(up, f) * f
    u = u / jnp.linalg.norm(u)
    h = jnp.cross(f, u)
    return R_view, jnp.stack([h, f, u], axis=1)


def _face_on_rotation(dtype):
    return rotation_matrix(jnp.asarray(_FACE_ON_ANGLES, dtype))


def _paper_rotation(alpha, beta, gamma):
    """`Rz(gamma - pi) Rx(alpha - pi) Ry(beta)` (radians)."""
    return rotation_z(gamma - jnp.pi) @ rotation_x(alpha - jnp.pi) @ rotation_y(beta)


def _angles_of(R):
    """`(wx, wy, wz)` with `R = Rx(wx) Ry(wy) Rz(wz)` (the slab angles)."""
    wy = jnp.arcsin(jnp.clip(R[0, 2], -1.0, 1.0))
    wx = jnp.arctan2(-R[1, 2], R[2, 2])
    wz = jnp.arctan2(-R[0, 1], R[0, 0])
    return jnp.stack([wx, wy, wz])


def _degrees(value, name, dtype):
    """A scalar angle in degrees, checked (where concrete) and converted to radians."""
    value = jnp.asarray(value)
    if value.shape != ():
        raise ValueError(f"{name}: expected a scalar angle in degrees, got shape {value.shape}")
    if not isinstance(value, jax.core.Tracer) and not bool(jnp.isfinite(value)):
        raise ValueError(f"{name}: expected a finite angle in degrees, got {value}")
    return jnp.deg2rad(value.astype(dtype))


def paper_pose_scene(
    scene: Scene,
    rig: Rig,
    alpha_deg: Real[ArrayLike, ""],
    beta_deg: Real[ArrayLike, ""],
    gamma_deg: Real[ArrayLike, ""],
    *,
    stage_gamma: Float[ArrayLike, ""] = 0.0,
    tilt: Float[ArrayLike, ""] = 0.0,
) -> Scene:
    """The scene with its threat turned about its centre so that it is seen at the paper's
    pose (alpha, beta, gamma) (our convention, see the module's docstring) at the stage angle
    `stage_gamma` (and `tilt`); the threat's centre and shape and every other object stay.

    Jittable and differentiable in the angles.

    **Arguments:**

    - `scene`: a `Scene` with a threat (e.g. the threat alone, `make_scene([], threat=...)`).
    - `rig`: the rig whose view defines the pose.
    - `alpha_deg`, `beta_deg`, `gamma_deg`: the paper's angles in degrees ((180, 0, 180) is
      face-on to the source, upright).
    - `stage_gamma`, `tilt`: the view (radians, as for `render`), by default stage angle 0.

    **Returns:** the `Scene` with the threat's slab angles replaced.
    """
    _require_threat(scene, rig)
    dtype = rig.source_object_mm.dtype
    alpha = _degrees(alpha_deg, "alpha_deg", dtype)
    beta = _degrees(beta_deg, "beta_deg", dtype)
    gamma = _degrees(gamma_deg, "gamma_deg", dtype)
    stage_gamma = _check_angle(stage_gamma, "stage_gamma")
    tilt = _check_angle(tilt, "tilt")
    return _paper_pose_scene(scene, rig, alpha, beta, gamma, stage_gamma, tilt)


@eqx.filter_jit
def _paper_pose_scene(scene, rig, alpha, beta, gamma, stage_gamma, tilt):
    dtype = rig.source_object_mm.dtype
    R_view, B = _view_frame(scene, rig, stage_gamma, tilt)
    R = R_view.T @ B @ _paper_rotation(alpha, beta, gamma) @ _face_on_rotation(dtype)
    angles = _angles_of(R).astype(scene.threat.angles.dtype)[None, :]
    return eqx.tree_at(lambda sc: sc.threat.angles, scene, angles)


def paper_pose_angles(
    scene: Scene,
    rig: Rig,
    stage_gamma: Float[ArrayLike, ""],
    tilt: Float[ArrayLike, ""] = 0.0,
) -> Float[Array, "3"]:
    """The paper's angles (alpha, beta, gamma) in degrees (our convention, see the module's
    docstring) of the scene's threat seen at stage angle `stage_gamma` (and `tilt`): the
    inverse of `paper_pose_scene`. The pose's state is `xrayjax.active.paper_state_of_gamma`
    of its gamma.

    Jittable and differentiable (away from alpha = 90, 270 degrees, where beta and gamma are
    not separable).

    **Arguments:**

    - `scene`: a `Scene` with a threat.
    - `rig`: the rig.
    - `stage_gamma`, `tilt`: the view, radians (as for `render`).

    **Returns:** `(3,)` (alpha in [90, 270], beta in [-180, 180), gamma in [0, 360)) degrees.
    """
    _require_threat(scene, rig)
    stage_gamma = _check_angle(stage_gamma, "stage_gamma")
    tilt = _check_angle(tilt, "tilt")
    return _paper_pose_angles(scene, rig, stage_gamma, tilt)


@eqx.filter_jit
def _paper_pose_angles(scene, rig, stage_gamma, tilt):
    dtype = rig.source_object_mm.dtype
    R_view, B = _view_frame(scene, rig, stage_gamma, tilt)
    R_threat = rotation_matrix(scene.threat.angles[0].astype(dtype))
    # The rotation from the face-on pose, in the view frame: Rz(c) Rx(a) Ry(b).
    A = B.T @ R_view @ R_threat @ _face_on_rotation(dtype).T
    a = jnp.arcsin(jnp.clip(A[2, 1], -1.0, 1.0))
    b = jnp.arctan2(-A[2, 0], A[2, 2])
    c = jnp.arctan2(-A[0, 1], A[1, 1])
    alpha = jnp.rad2deg(a) + 180.0
    beta = (jnp.rad2deg(b) + 180.0) % 360.0 - 180.0
    gamma = (jnp.rad2deg(c) + 180.0) % 360.0
    return jnp.stack([alpha, beta, gamma])
