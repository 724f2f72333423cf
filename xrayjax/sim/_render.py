"""The differentiable X-ray renderer of the twin (Beer-Lambert line integrals, cone beam)."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray, UInt8

from ._camera import rotation_matrix
from ._materials import mu_table
from ._objects import Primitives, Scene, Slabs
from ._rig import TONE_KNOTS, Rig, apply_tone

# Divisions by ray components below this are replaced by it (rays parallel to a face).
_TINY = 1e-12


def _safe_sqrt(x):
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def _relu(x, tau: float | Array, soft: bool):
    """max(x, 0), or with `soft` a ramp smoothed over [0, tau]: exactly 0 for x <= 0 and x for
    x >= tau, tau u^3 (6 - 8 u + 3 u^2) with u = x / tau between (twice continuously
    differentiable, increasing, never above max(x, 0)). A softplus instead would leave
    tau log 2 on every ray that misses (a halo over each object's window)."""
    if soft:
        u = jnp.clip(x / tau, 0.0, 1.0)
        return jnp.where(x >= tau, x, tau * u**3 * (6.0 - 8.0 * u + 3.0 * u * u))
    return jnp.maximum(x, 0.0)


def _safe_inverse(d):
    # The sign of a replaced component does not matter: intervals are symmetric in it.
    return 1.0 / jnp.where(jnp.abs(d) < _TINY, _TINY, d)


def _axis_interval(o, inv_d, half):
    mid = -o * inv_d
    width = half * jnp.abs(inv_d)
    return mid - width, mid + width


def _rays(M, o, a, b):
    """Unit ray directions (local frame) and origins moved to the point nearest the centre.

    Moving the origin from the source (about a metre away) to the ray's closest approach
    to the object's centre keeps float32 chords of small objects accurate.
    """
    a = a[None, :]
    b = b[:, None]
    d = [M[i, 0] * a + M[i, 1] * b + M[i, 2] for i in range(3)]
    inv_norm = lax.rsqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    d = [c * inv_norm for c in d]
    s = -(o[0] * d[0] + o[1] * d[1] + o[2] * d[2])
    p = [o[i] + s * d[i] for i in range(3)]
    return p, d


# Per kind (ellipsoid, box, cylinder): which local axes enter the quadric |p / size|^2 <= 1
# and which are bounded by the planes |p_i| <= size_i. A member's chord is the length of the
# intersection of those intervals along the ray: one code path for every kind.
_QUADRIC_AXES = np.array([[1, 1, 1], [0, 0, 0], [1, 1, 0], [1, 1, 1]], np.int32)
_PLANE_AXES = np.array([[0, 0, 0], [1, 1, 1], [0, 0, 1], [1, 1, 1]], np.int32)
# Semi-axes of the quadric relative to `size` (a rounded box: a box cut by an ellipsoid).
_QUADRIC_SCALE = np.array([1.0, 1.0, 1.0, 1.3])
_BIG = 1e6  # mm; an unbounded interval


def _chord(p, d, size, kind, edge):
    """Chord (mm) of unit rays `p + t d` through a primitive of `kind` and `size`: exact for
    `edge` 0; for `edge` > 0 exact where the ray passes about `edge` inside the silhouette (and
    the chord is at least `edge`), smaller in that band and exactly 0 outside."""
    dtype = size.dtype
    quadric = jnp.asarray(_QUADRIC_AXES, dtype)[kind]
    plane = jnp.asarray(_PLANE_AXES, dtype)[kind]
    semi = size * jnp.asarray(_QUADRIC_SCALE, dtype)[kind]
    scale = quadric / semi
    q = [p[i] * scale[i] for i in range(3)]
    e = [d[i] * scale[i] for i in range(3)]
    A = jnp.maximum(e[0] * e[0] + e[1] * e[1] + e[2] * e[2], _TINY)
    B = q[0] * e[0] + q[1] * e[1] + q[2] * e[2]
    C = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] - 1.0
    # 1 - (distance from the centre to the ray)^2 in the quadric's normalised coordinates
    inside = (B * B - A * C) / A
    smallest = jnp.min(jnp.where(quadric > 0, semi, _BIG))
    inside = _relu(inside, 2.0 * edge / smallest, edge > 0)
    half_width = _safe_sqrt(inside / A)
    mid = -B / A
    has_quadric = jnp.sum(quadric) > 0
    t_in = jnp.where(has_quadric, mid - half_width, -_BIG)
    t_out = jnp.where(has_quadric, mid + half_width, _BIG)
    for i in range(3):
        half = jnp.where(plane[i] > 0, size[i], _BIG)
        lo, hi = _axis_interval(p[i], _safe_inverse(d[i]), half)
        t_in = jnp.maximum(t_in, lo)
        t_out = jnp.minimum(t_out, hi)
    return _relu(t_out - t_in, edge, edge > 0)


def _bilinear(textures, x, y, half, modes=("constant",)):
    """Values of `textures` (each `(rows, cols)`) at local (x, y) mm, bilinear between texels.

    Beyond the outer texel centres a texture padded with `mode` "constant" falls to zero
    over half a texel, one padded with "edge" keeps its border values.
    """
    rows, cols = textures[0].shape
    u = (x + half[0]) / (2.0 * half[0]) * cols + 0.5  # padded texel coordinates
    v = (y + half[1]) / (2.0 * half[1]) * rows + 0.5
    u = jnp.clip(u, 0.0, cols + 0.999)
    v = jnp.clip(v, 0.0, rows + 0.999)
    u0 = jnp.floor(u)
    v0 = jnp.floor(v)
    fu = u - u0
    fv = v - v0
    iu = u0.astype(jnp.int32)
    iv = v0.astype(jnp.int32)
    stride = cols + 2
    base = iv * stride + iu
    out = []
    for texture, mode in zip(textures, modes, strict=True):
        flat = jnp.pad(texture, 1, mode=mode).reshape(-1)
        t00 = flat[base]
        t01 = flat[base + 1]
        t10 = flat[base + stride]
        t11 = flat[base + stride + 1]
        out.append((t00 * (1 - fu) + t01 * fu) * (1 - fv) + (t10 * (1 - fu) + t11 * fu) * fv)
    return out


def _slab_integral(p, d, half, thickness, texture, samples, min_width, edge, relief=None):
    width = jnp.maximum(thickness, min_width)
    lo, hi = [], []
    for i, h in enumerate((half[0], half[1], width / 2)):
        a, b = _axis_interval(p[i], _safe_inverse(d[i]), h)
        lo.append(a)
        hi.append(b)
    t_in = jnp.maximum(jnp.maximum(lo[0], lo[1]), lo[2])
    t_out = jnp.minimum(jnp.minimum(hi[0], hi[1]), hi[2])
    chord = _relu(t_out - t_in, edge, edge > 0)
    t_in = jnp.clip(t_in, -1e6, 1e6)  # finite sample positions for rays that miss
    total = jnp.zeros_like(chord)
    for k in range(samples):
        t = t_in + (k + 0.5) / samples * chord
        x, y = p[0] + t * d[0], p[1] + t * d[1]
        if relief is None:
            (value,) = _bilinear((texture,), x, y, half)
        else:
            # share of the segment's z range inside the local thickness |z| <= relief * w / 2
            value, rel = _bilinear((texture, relief), x, y, half, ("constant", "edge"))
            top = rel * width / 2
            z = p[2] + t * d[2]
            dz = 0.5 * jnp.abs(d[2]) * chord / samples
            overlap = jnp.maximum(jnp.minimum(z + dz, top) - jnp.maximum(z - dz, -top), 0.0)
            spread = dz > 1e-9
            share = jnp.where(
                spread,
                overlap / jnp.where(spread, 2 * dz, 1.0),
                jnp.where(jnp.abs(z) <= top, 1.0, 0.0).astype(z.dtype),
            )
            value = value * share
        total = total + value
    return chord * total * (thickness / width / samples)


def _window_sizes(groups, rig):
    """Static window shapes `(rows, cols)` per group, or None where they cannot be bounded.

    A member of bounding radius r whose centre lies within `reach - r` of the stage centre
    projects into a disc of radius `r * SDD / (SOD - reach)` (times the obliquity of the
    detector's corners) about its centre's projection.
    """
    leaves = (rig.source_detector_mm, rig.source_object_mm, rig.pixel_mm, rig.offset_mm)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return tuple(None for _ in groups)
    sdd = float(rig.source_detector_mm)
    sod = float(rig.source_object_mm)
    pitch = float(rig.pixel_mm) * rig.binning
    rows, cols = rig.image_shape
    corner = math.hypot(rows, cols) * pitch / 2 + float(np.abs(np.asarray(rig.offset_mm)).max())
    obliquity = 1.0 + (corner / sdd) ** 2
    out = []
    for group in groups:
        if not sod > group.reach:
            raise ValueError(
                f"scene: objects reach {group.reach:.1f} mm from the stage centre but the "
                f"source is only {sod:.1f} mm away (rig.source_object_mm)"
            )
        mag = sdd / (sod - group.reach)
        half = math.ceil(group.bound * mag * obliquity / pitch) + 2
        size = 2 * half + 1
        out.append((min(size, rows), min(size, cols)))
    return tuple(out)


def _accumulate(acc, values, start):
    window = lax.dynamic_slice(acc, start, values.shape)
    return lax.dynamic_update_slice(acc, window + values, start)


class _View(eqx.Module):
    """Per-view quantities shared by every object."""

    rotation: Array
    source: Array
    P: Array
    f: Array
    u0: Array
    v0: Array
    mu: Array
    min_width: Array
    shape: tuple[int, int] = eqx.field(static=True)


def _window_start(view: _View, center, win):
    """Top-left pixel of the window around the projection of `center`."""
    rows, cols = view.shape
    h = view.P @ jnp.concatenate([center, jnp.ones((1,), center.dtype)])
    uc, vc = h[0] / h[2], h[1] / h[2]
    r0 = jnp.clip(jnp.round(vc) - (win[0] - 1) // 2, 0, rows - win[0])
    c0 = jnp.clip(jnp.round(uc) - (win[1] - 1) // 2, 0, cols - win[1])
    return lax.stop_gradient(r0).astype(jnp.int32), lax.stop_gradient(c0).astype(jnp.int32)


def _member_rays(view: _View, center, angles, start, win):
    """Rays of the window at `start`, in the member's local frame."""
    dtype = view.P.dtype
    Rp = rotation_matrix(angles.astype(dtype))
    o = Rp.T @ (view.source - center)
    M = Rp.T @ view.rotation.T
    r0, c0 = start
    a = ((c0 + jnp.arange(win[1], dtype=jnp.int32)).astype(dtype) - view.u0) / view.f
    b = ((r0 + jnp.arange(win[0], dtype=jnp.int32)).astype(dtype) - view.v0) / view.f
    return _rays(M, o, a, b)


def _scan_group(acc, view, xs, win, fn):
    """Add every member's window `fn(xs, start)` into `acc`.

    A single member is added directly (reverse-mode through a scan compiles slowly); larger
    groups are scanned and skip zero-density placeholders.
    """

    def skip(xs, start):
        return jnp.zeros(win, acc.dtype)

    def member(acc, xs, may_skip):
        start = _window_start(view, xs["center"], win)
        if may_skip:
            values = lax.cond(xs["density"] != 0, fn, skip, xs, start)
        else:
            values = fn(xs, start)
        return _accumulate(acc, values, start), None

    if xs["center"].shape[0] == 1:
        return member(acc, jax.tree.map(lambda x: x[0], xs), False)[0]
    return lax.scan(lambda acc, xs: member(acc, xs, True), acc, xs)[0]


def _scan_primitives(acc, view, group: Primitives, win, edge):
    def fn(xs, start):
        p, d = _member_rays(view, xs["center"], xs["angles"], start, win)
        chord = _chord(p, d, xs["size"], xs["kind"], edge)
        if group.hollow:
            inner = jnp.maximum(xs["size"] - xs["wall"], 1e-6 * xs["size"])
            chord = chord - _chord(p, d, inner, xs["kind"], edge)
        return (xs["density"] * view.mu[xs["material"]]) * chord

    names = ("kind", "center", "angles", "size", "wall", "material", "density")
    xs = {n: getattr(group, n) for n in names}
    return _scan_group(acc, view, xs, win, fn)


def _scan_slabs(acc, view, group: Slabs, win, edge):
    def fn(xs, start):
        p, d = _member_rays(view, xs["center"], xs["angles"], start, win)
        integral = _slab_integral(
            p,
            d,
            xs["half_size"],
            xs["thickness"],
            xs["texture"],
            group.samples,
            view.min_width,
            edge,
            xs.get("relief"),
        )
        return (xs["density"] * view.mu[xs["material"]]) * integral

    names = ("center", "angles", "half_size", "thickness", "texture", "material", "density")
    if group.relief is not None:
        names += ("relief",)
    xs = {n: getattr(group, n) for n in names}
    return _scan_group(acc, view, xs, win, fn)


@eqx.filter_jit
def _line_integrals(groups, rig, gamma, tilt, windows, edge):
    rotation, translation = rig.pose(gamma, tilt)
    K = rig.intrinsics()
    dtype = K.dtype
    view = _View(
        rotation=rotation,
        source=-rotation.T @ translation,
        P=K @ jnp.concatenate([rotation, translation[:, None]], axis=1),
        f=K[0, 0],
        u0=K[0, 2],
        v0=K[1, 2],
        mu=mu_table(rig.energy_kev).astype(dtype),
        min_width=rig.pixel_mm * rig.binning / rig.magnification,
        shape=rig.image_shape,
    )
    acc = jnp.zeros(rig.image_shape, dtype)
    for group, window in zip(groups, windows, strict=True):
        win = rig.image_shape if window is None else window
        if isinstance(group, Primitives):
            acc = _scan_primitives(acc, view, group, win, edge)
        else:
            acc = _scan_slabs(acc, view, group, win, edge)
    return acc


def _groups(scene: Scene, only_threat: bool = False):
    groups = () if only_threat else tuple(scene.groups)
    if scene.threat is not None:
        threat = scene.threat
        groups = groups + ((threat,) if isinstance(threat, Slabs) else threat.posed())
    return groups


def _check_angle(value, name):
    value = jnp.asarray(value)
    if value.shape != ():
        raise ValueError(f"{name}: expected a scalar angle in radians, got shape {value.shape}")
    return value


def _check_inputs(scene, rig, edge_mm):
    if not isinstance(scene, Scene):
        raise TypeError(f"scene: expected a Scene, got {type(scene).__name__}")
    if not isinstance(rig, Rig):
        raise TypeError(f"rig: expected a Rig, got {type(rig).__name__}")
    if not edge_mm >= 0:
        raise ValueError(f"edge_mm: expected a value >= 0, got {edge_mm}")


def line_integrals(
    scene: Scene,
    rig: Rig,
    gamma: Float[ArrayLike, ""],
    tilt: Float[ArrayLike, ""] = 0.0,
    *,
    edge_mm: float = 0.0,
    only_threat: bool = False,
) -> Float[Array, "rows cols"]:
    """Line integrals `sum_k mu_k * l_k` of every pixel's ray through the scene.

    The ray of pixel (u, v) runs from the source to the detector pixel centre, through the
    point the projection `rig.projection(gamma, tilt)` maps onto (u, v). Each primitive adds
    `mu * chord` (exact chord of the ellipsoid, box or cylinder), each slab `mu * chord *
    mean texture along the chord`. Each object is evaluated in a window around its projection
    (the whole image when the rig is traced). Differentiable with respect to object poses and
    the rig's parameters; with `edge_mm > 0` silhouettes are smoothed over about that many mm
    inside them (chords exact deeper in, exactly 0 outside, a smooth ramp between), so the
    line integrals change smoothly as an edge crosses a pixel ray.

    **Arguments:**

    - `scene`: a `Scene`; `rig`: a `Rig`.
    - `gamma`, `tilt`: stage angle and tilt in radians.
    - `edge_mm`: edge softness in mm (0 for exact chords).
    - `only_threat`: integrate the threat alone.

    **Returns:** `(rows, cols)` array of line integrals (dimensionless), `rig.image_shape`.
    """
    _check_inputs(scene, rig, edge_mm)
    dtype = rig.source_object_mm.dtype
    gamma = _check_angle(gamma, "gamma").astype(dtype)
    tilt = _check_angle(tilt, "tilt").astype(dtype)
    groups = _groups(scene, only_threat)
    windows = _window_sizes(groups, rig)
    return _line_integrals(groups, rig, gamma, tilt, windows, float(edge_mm))


def _detector_response(image, sigma_px, scatter, scatter_sigma_px):
    """`image` blurred by a Gaussian of `sigma_px`, plus `scatter` times its wide blur."""
    pad = 16
    padded = jnp.pad(image, pad, mode="edge")
    rows, cols = padded.shape
    fy = jnp.fft.fftfreq(rows).astype(image.dtype)
    fx = jnp.fft.rfftfreq(cols).astype(image.dtype)
    f2 = fy[:, None] ** 2 + fx[None, :] ** 2
    transfer = jnp.exp(-2.0 * (jnp.pi * sigma_px) ** 2 * f2) + scatter * jnp.exp(
        -2.0 * (jnp.pi * scatter_sigma_px) ** 2 * f2
    )
    spectrum = jnp.fft.rfft2(padded)
    blurred = jnp.fft.irfft2(spectrum * transfer.astype(spectrum.dtype), s=padded.shape)
    return blurred[pad:-pad, pad:-pad].astype(image.dtype) / (1.0 + scatter)


def display(
    integrals: Float[Array, "rows cols"],
    rig: Rig,
    key: PRNGKeyArray | None = None,
    *,
    blur: bool = True,
) -> Float[Array, "rows cols"]:
    """Detector and display model: gray levels from line integrals.

    `I/I0 = exp(-integrals)` (Beer-Lambert); with `blur`, the detector response: a Gaussian
    blur of `rig.blur_mm` plus scattered radiation (`rig.scatter` times a Gaussian blur of
    `rig.scatter_mm`, normalised so the open beam stays 1); quantum noise of `rig.photons` per
    pixel and read noise `rig.read_noise` when `key` is given; shown as
    `rig.black + (rig.white - rig.black) * exp(-rig.gain * tone(-log(I/I0)))` (the rig's tone
    curve; `(I/I0)**rig.gain` for `tone = TONE_KNOTS`), clipped to [0, 255].

    **Returns:** gray levels (float, not rounded), same shape as `integrals`.
    """
    intensity = jnp.exp(-integrals)
    if blur:
        pitch = rig.pixel_mm * rig.binning
        intensity = _detector_response(
            intensity, rig.blur_mm / pitch, rig.scatter, rig.scatter_mm / pitch
        )
    if key is not None:
        k1, k2 = jax.random.split(key)
        z1 = jax.random.normal(k1, intensity.shape, intensity.dtype)
        z2 = jax.random.normal(k2, intensity.shape, intensity.dtype)
        positive = jnp.maximum(intensity, 0.0)
        intensity = intensity + _safe_sqrt(positive / rig.photons) * z1 + rig.read_noise * z2
    intensity = jnp.maximum(intensity, 1e-9)
    shown = apply_tone(-jnp.log(intensity), TONE_KNOTS, rig.tone)
    gray = rig.black + (rig.white - rig.black) * jnp.exp(-rig.gain * shown)
    return jnp.clip(gray, 0.0, 255.0)


def render(
    scene: Scene,
    rig: Rig,
    gamma: Float[ArrayLike, ""],
    key: PRNGKeyArray | None = None,
    *,
    tilt: Float[ArrayLike, ""] = 0.0,
    blur: bool = True,
    edge_mm: float = 0.0,
    quantize: bool = False,
) -> Float[Array, "rows cols"] | UInt8[Array, "rows cols"]:
    """Render the X-ray image of `scene` at stage angle `gamma` (GDXray-like, white background).

    Beer-Lambert: `I = I0 exp(-sum_k mu_k l_k)` (see `line_integrals`), then the detector and
    display model of `display` (blur, noise when `key` is given, display curve).

    **Arguments:**

    - `scene`, `rig`: what and how.
    - `gamma`: stage angle in radians; `tilt`: tilt in radians.
    - `key`: a `jax.random` key for quantum and read noise; None for a noiseless image.
    - `blur`: apply the detector blur.
    - `edge_mm`: silhouette softness (see `line_integrals`).
    - `quantize`: return 8-bit gray (`uint8`, not differentiable) instead of float levels.

    **Returns:** `(rows, cols)` image of gray levels in [0, 255].
    """
    _check_inputs(scene, rig, edge_mm)
    dtype = rig.source_object_mm.dtype
    gamma = _check_angle(gamma, "gamma").astype(dtype)
    tilt = _check_angle(tilt, "tilt").astype(dtype)
    groups = _groups(scene)
    windows = _window_sizes(groups, rig)
    return _render_view(groups, rig, gamma, tilt, key, windows, float(edge_mm), blur, quantize)


@eqx.filter_jit
def _render_view(groups, rig, gamma, tilt, key, windows, edge, blur, quantize):
    integrals = _line_integrals(groups, rig, gamma, tilt, windows, edge)
    image = display(integrals, rig, key, blur=blur)
    if quantize:
        return jnp.round(image).astype(jnp.uint8)
    return image
