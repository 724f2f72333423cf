"""Ground truth of the twin: threat boxes, visibility, and whole rotation sequences."""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray

from ._camera import project, rotation_matrix
from ._objects import Scene, Slabs
from ._render import (
    _check_angle,
    _groups,
    _render_view,
    _window_sizes,
    display,
    line_integrals,
)
from ._rig import Rig

# Line integral above which a pixel belongs to the threat's footprint (about 5% darker).
FOOTPRINT_THRESHOLD = 0.05


def _require_threat(scene):
    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a Scene, got {type(scene).__name__}")
    if scene.threat is None:
        raise ValueError("scene: the scene has no threat (make_bag(..., threat=None)?)")


def _outline_points(scene: Scene, rig: Rig):
    threat = scene.threat
    local = scene.threat_outline
    thickness = threat.thickness[0]
    width = jnp.maximum(thickness, rig.pixel_mm * rig.binning / rig.magnification)
    z = local[:, 2] * (width / thickness)  # a plate thinner than a pixel is widened
    local = jnp.stack([local[:, 0], local[:, 1], z], axis=1)
    R = rotation_matrix(threat.angles[0])
    return local @ R.T + threat.center[0][None, :]


def threat_box(
    scene: Scene, rig: Rig, gamma: Float[ArrayLike, ""], tilt: Float[ArrayLike, ""] = 0.0
) -> Float[Array, "4"]:
    """The box `(x1, y1, x2, y2)` (pixels) of the threat's projected footprint.

    The bounding box of the projections (by `rig.projection(gamma, tilt)`) of the corners of
    the convex hull of the threat's support on both faces of its plate (for a relief, per
    relief level at that level's height), clipped to the image; for an `Assembly` (a threat
    family's member), the exact box of its parts' projections (`Assembly.projected_extent`).
    Every pixel the threat darkens lies inside it (up to the detector blur).

    **Returns:** `(4,)` box in 0-based pixel coordinates.
    """
    _require_threat(scene)
    gamma = _check_angle(gamma, "gamma")
    tilt = _check_angle(tilt, "tilt")
    return _threat_box(scene, rig, gamma, tilt)


@eqx.filter_jit
def _threat_box(scene, rig, gamma, tilt):
    P = rig.projection(gamma, tilt)
    if isinstance(scene.threat, Slabs):
        uv = project(P, _outline_points(scene, rig))
        lo = jnp.min(uv, axis=0)
        hi = jnp.max(uv, axis=0)
    else:  # an Assembly: the exact box of its parts
        lo, hi = scene.threat.projected_extent(P, rig.pixel_mm * rig.binning / rig.magnification)
    rows, cols = rig.image_shape
    x1, x2 = jnp.clip(lo[0], 0, cols - 1), jnp.clip(hi[0], 0, cols - 1)
    y1, y2 = jnp.clip(lo[1], 0, rows - 1), jnp.clip(hi[1], 0, rows - 1)
    return jnp.stack([x1, y1, x2, y2])


def _face_on(scene: Scene, rig: Rig, gamma, tilt) -> Scene:
    """The scene with its threat turned (about its centre) to face the source."""
    threat = scene.threat
    R_view, t = rig.pose(gamma, tilt)
    source = -R_view.T @ t
    c = threat.center[0]
    ray = c - source
    ray = ray / jnp.linalg.norm(ray)
    R = rotation_matrix(threat.angles[0])
    n = R[:, 2]
    n = jnp.where(jnp.dot(n, ray) < 0, -n, n)
    # Rotation about the axis n x ray taking n onto ray (Rodrigues).
    axis = jnp.cross(n, ray)
    s = jnp.linalg.norm(axis)
    cos = jnp.dot(n, ray)
    k = jnp.where(s > 1e-9, axis / jnp.where(s > 1e-9, s, 1.0), jnp.zeros_like(axis))
    Kx = jnp.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]], dtype=c.dtype)
    turn = jnp.eye(3, dtype=c.dtype) + s * Kx + (1 - cos) * (Kx @ Kx)
    R_new = turn @ R
    wy = jnp.arcsin(jnp.clip(R_new[0, 2], -1.0, 1.0))
    wx = jnp.arctan2(-R_new[1, 2], R_new[2, 2])
    wz = jnp.arctan2(-R_new[0, 1], R_new[0, 0])
    angles = jnp.stack([wx, wy, wz])[None, :]
    return eqx.tree_at(lambda sc: sc.threat.angles, scene, angles)


def _own_integrals(scene, rig, gamma, tilt):
    """The checked angles and the threat's own line integrals at them."""
    _require_threat(scene)
    gamma = _check_angle(gamma, "gamma")
    tilt = _check_angle(tilt, "tilt")
    return gamma, tilt, line_integrals(scene, rig, gamma, tilt, only_threat=True)


def visibility(
    scene: Scene, rig: Rig, gamma: Float[ArrayLike, ""], tilt: Float[ArrayLike, ""] = 0.0
) -> Float[Array, ""]:
    """Projected area of the threat relative to its face-on projected area.

    Both areas count the pixels where the threat alone attenuates by more than
    `FOOTPRINT_THRESHOLD` (line integral), the face-on one with the threat turned about its
    centre to face the source. 1 is a good pose, near 0 an edge-on (bad) pose.

    **Returns:** scalar ratio (>= 0; slightly above 1 is possible for thick threats).
    """
    gamma, tilt, own = _own_integrals(scene, rig, gamma, tilt)
    return _visibility(own, scene, rig, gamma, tilt)


def _visibility(own, scene, rig, gamma, tilt):
    """`visibility` from the threat's own line integrals `own` at (gamma, tilt)."""
    ref = line_integrals(_face_on(scene, rig, gamma, tilt), rig, gamma, tilt, only_threat=True)
    area = jnp.sum(own > FOOTPRINT_THRESHOLD)
    ref_area = jnp.sum(ref > FOOTPRINT_THRESHOLD)
    return (area / jnp.maximum(ref_area, 1)).astype(rig.source_object_mm.dtype)


def threat_contrast(
    scene: Scene,
    rig: Rig,
    gamma: Float[ArrayLike, ""],
    tilt: Float[ArrayLike, ""] = 0.0,
    *,
    blur: bool = True,
) -> Float[Array, ""]:
    """How much the threat changes the image: the median, over the threat's footprint (its
    own line integral above `FOOTPRINT_THRESHOLD`), of the gray-level difference between
    the noise-free view without the threat and with it (`display` of the scene's line
    integrals `L` and of `L` less the threat's own, Beer-Lambert).

    A threat lying over dense clutter changes the gray levels little even face-on (the
    clutter transmits little to darken further), which `visibility` (projected area
    alone) does not see.

    **Returns:** scalar, in gray levels (>= 0; 0 for an empty footprint).
    """
    gamma, tilt, own = _own_integrals(scene, rig, gamma, tilt)
    return _contrast(own, scene, rig, gamma, tilt, blur)


def _contrast(own, scene, rig, gamma, tilt, blur):
    """`threat_contrast` from the threat's own line integrals `own` at (gamma, tilt)."""
    total = line_integrals(scene, rig, gamma, tilt)
    change = display(total - own, rig, blur=blur) - display(total, rig, blur=blur)
    inside = own > FOOTPRINT_THRESHOLD
    median = jnp.nanmedian(jnp.where(inside, change, jnp.nan))
    return jnp.where(jnp.any(inside), median, 0.0).astype(total.dtype)


def threat_exposure(
    scene: Scene,
    rig: Rig,
    gamma: Float[ArrayLike, ""],
    tilt: Float[ArrayLike, ""] = 0.0,
    *,
    blur: bool = True,
) -> tuple[Float[Array, ""], Float[Array, ""]]:
    """`(visibility, threat_contrast)` of one view, the threat's own line integrals computed
    once for both (three line-integral passes instead of four).

    **Returns:** the two scalars, as `visibility(scene, rig, gamma, tilt)` and
    `threat_contrast(scene, rig, gamma, tilt, blur=blur)` give them.
    """
    gamma, tilt, own = _own_integrals(scene, rig, gamma, tilt)
    return (
        _visibility(own, scene, rig, gamma, tilt),
        _contrast(own, scene, rig, gamma, tilt, blur),
    )


def sequence(
    scene: Scene,
    rig: Rig,
    gammas: Float[ArrayLike, " views"],
    key: PRNGKeyArray | None = None,
    *,
    tilt: Float[ArrayLike, ""] = 0.0,
    blur: bool = True,
    edge_mm: float = 0.0,
    quantize: bool = True,
    progress: bool = False,
) -> tuple[Array, Float[Array, "views 4"] | None, Float[Array, "views 3 4"]]:
    """Render a rotation sequence: images, threat boxes and projection matrices.

    The paper's protocol (180 views in 2 degree steps) is
    `sequence(scene, rig, jnp.deg2rad(2.0 * jnp.arange(180.0)), key)`. Each view is one call of
    the same compiled renderer as `render` (with its own noise key), so a sequence costs one
    compilation; use `jax.vmap` over `render` to batch views inside your own jitted code.

    **Arguments:**

    - `scene`, `rig`: what and how.
    - `gammas`: `(views,)` stage angles in radians.
    - `key`: noise key (split per view); None for noiseless images.
    - `tilt`, `blur`, `edge_mm`: as for `render`.
    - `quantize`: return `uint8` images (else float gray levels).
    - `progress`: show a progress bar (tqdm).

    **Returns:** `(images (views, rows, cols), boxes (views, 4) or None without a threat,
    P (views, 3, 4))`.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a Scene, got {type(scene).__name__}")
    dtype = rig.source_object_mm.dtype
    gammas = jnp.asarray(gammas)
    if gammas.ndim != 1 or gammas.shape[0] < 1:
        raise ValueError(f"gammas: expected a non-empty 1D array of angles, got {gammas.shape}")
    if not bool(jnp.all(jnp.isfinite(gammas))):
        raise ValueError("gammas: expected finite angles")
    gammas = gammas.astype(dtype)
    tilt = _check_angle(tilt, "tilt").astype(dtype)
    keys = None if key is None else jax.random.split(key, gammas.shape[0])
    groups = _groups(scene)
    windows = _window_sizes(groups, rig)
    views = range(gammas.shape[0])
    if progress:
        from tqdm import tqdm

        views = tqdm(views, desc="rendering", unit="view")
    images, boxes, Ps = [], [], []
    for i in views:
        k = None if keys is None else keys[i]
        images.append(
            _render_view(groups, rig, gammas[i], tilt, k, windows, float(edge_mm), blur, quantize)
        )
        if scene.threat is not None:
            boxes.append(_threat_box(scene, rig, gammas[i], tilt))
        Ps.append(_projection(rig, gammas[i], tilt))
    return (
        jnp.stack(images),
        jnp.stack(boxes) if boxes else None,
        jnp.stack(Ps),
    )


@eqx.filter_jit
def _projection(rig, gamma, tilt):
    return rig.projection(gamma, tilt)
