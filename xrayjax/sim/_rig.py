"""The rig: point source, flat-panel detector and rotation stage of the digital twin."""

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._camera import rotation_x, rotation_z

# Object frame -> source (camera) frame at gamma = 0: object X -> image columns (right),
# object Z (the stage axis, up) -> image rows upwards, object Y -> along the beam.
_VIEW = ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))

TONE_KNOTS = (
    0.0, 0.03, 0.06, 0.1, 0.15, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0,
    1.25, 1.5, 1.8, 2.2, 2.6, 3.0, 3.5, 4.0, 5.0, 6.5,
)  # fmt: skip
"""Optical densities `-log(I/I0)` at which `Rig.tone` gives the displayed density."""

# Displayed density at TONE_KNOTS, fitted to the gray levels of GDXray baggage scenes on
# procedural and GDXray-textured bags together (`python benchmarks/twin.py --fit-tone`), the
# three lowest knots then raised to 0.060, 0.066, 0.078 (the light fringe of the bags).
DEFAULT_TONE = (
    0.000, 0.060, 0.066, 0.078, 0.119, 0.181, 0.295, 0.441, 0.565, 0.669, 0.763,
    0.855, 0.936, 1.065, 1.374, 1.685, 1.884, 2.039, 2.158, 2.348, 2.825,
)  # fmt: skip


def apply_tone(
    density: Array, knots: ArrayLike | Sequence[float], tone: ArrayLike | Sequence[float]
) -> Array:
    """The displayed density of optical density `density` under a tone curve: the
    piecewise-linear curve through (`knots`, `tone`), extended linearly beyond both ends
    (JAX; differentiable). `Rig` shows `-log(I/I0)` as `apply_tone(-log(I/I0), TONE_KNOTS,
    rig.tone)`.

    **Arguments:**

    - `density`: optical densities, any shape (a JAX array; its dtype is kept).
    - `knots`: `(K,)` increasing optical densities (`TONE_KNOTS`), K >= 2.
    - `tone`: `(K,)` displayed density at each knot (`Rig.tone`).

    **Returns:** the displayed densities, shape and dtype of `density`.
    """
    k = jnp.asarray(knots, density.dtype)
    tone = jnp.asarray(tone, density.dtype)
    slope_lo = (tone[1] - tone[0]) / (k[1] - k[0])
    slope_hi = (tone[-1] - tone[-2]) / (k[-1] - k[-2])
    inner = jnp.interp(density, k, tone)
    return (
        inner
        + slope_lo * jnp.minimum(density - k[0], 0.0)
        + slope_hi * jnp.maximum(density - k[-1], 0.0)
    )


def invert_tone(displayed: ArrayLike, rig: "Rig") -> np.ndarray:
    """The optical density `-log(I/I0)` whose displayed density under the tone curve of
    `rig` (`apply_tone` with `TONE_KNOTS` and `rig.tone`, an increasing curve) is
    `displayed`: the inverse of the curve, extended linearly beyond both ends (NumPy,
    float64).

    **Returns:** the optical densities, shape of `displayed`.
    """
    knots = np.asarray(TONE_KNOTS, float)
    tone = np.asarray(rig.tone, float)
    a = np.asarray(displayed, float)
    slope_lo = (tone[1] - tone[0]) / (knots[1] - knots[0])
    slope_hi = (tone[-1] - tone[-2]) / (knots[-1] - knots[-2])
    out = np.interp(a, tone, knots)
    out = np.where(a < tone[0], knots[0] + (a - tone[0]) / slope_lo, out)
    return np.where(a > tone[-1], knots[-1] + (a - tone[-1]) / slope_hi, out)


class Rig(eqx.Module):
    """A cone-beam X-ray rig with a rotation stage, after the paper's hardware.

    A point source at the origin of the camera frame; a flat panel (Canon CXDI-50G:
    2208 x 2688 pixels of 0.16 mm) perpendicular to the central ray at `source_detector_mm`;
    the rotation axis at `source_object_mm` from the source, parallel to the detector columns.
    The object turns about its own Z axis by the stage angle gamma (and tilts about the
    horizontal detector axis by `tilt`). A 3D point X of the object frame lands on the pixel
    `project(P, X)` with `P = K [R | t]`, `R = V Rx(tilt) Rz(gamma)`, `t = (0, 0, source_object_mm)`,
    `K = [[f, 0, u0], [0, f, v0], [0, 0, 1]]`, `f = source_detector_mm / (pixel_mm * binning)` and
    the principal point at the detector centre plus `offset_mm`. Pixel (column j, row i) has
    its centre at (j, i); binned images have shape `detector_shape // binning`.

    Rendering and display: the effective photon energy `energy_kev` sets every material's mu;
    the gray level is `black + (white - black) * exp(-gain * tone(-log(I/I0)))`, with `tone`
    the piecewise-linear curve through (`TONE_KNOTS`, `tone`) (the default fitted to the gray
    levels of GDXray baggage scenes; `tone=TONE_KNOTS` gives `(I/I0)**gain`; white background);
    `photons` per binned pixel set the quantum noise, `blur_mm` the detector's Gaussian blur,
    `scatter` the share of scattered radiation (a wide Gaussian of `scatter_mm` of the
    transmitted intensity added to it, as in real images where metal is never fully black).

    **Fields:**

    - `source_detector_mm`, `source_object_mm`, `pixel_mm`, `offset_mm` (2,): geometry.
    - `energy_kev`, `white`, `black`, `gain`, `tone` (`len(TONE_KNOTS)`,), `photons`,
      `blur_mm`, `read_noise`, `scatter`, `scatter_mm`: physics and display.
    - `detector_shape` (static): (rows, columns) of the full panel.
    - `binning` (static): pixels binned per side.
    """

    source_detector_mm: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=1000.0)
    source_object_mm: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=850.0)
    pixel_mm: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.16)
    offset_mm: Float[Array, "2"] = eqx.field(converter=jnp.asarray, default=(0.0, 0.0))
    energy_kev: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=60.0)
    white: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=250.0)
    black: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.0)
    gain: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=1.0)
    tone: Float[Array, " knots"] = eqx.field(converter=jnp.asarray, default=DEFAULT_TONE)
    photons: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=80000.0)
    blur_mm: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.6)
    read_noise: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.002)
    scatter: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.005)
    scatter_mm: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=40.0)
    detector_shape: tuple[int, int] = eqx.field(static=True, default=(2208, 2688))
    binning: int = eqx.field(static=True, default=4)

    def __check_init__(self):
        if not isinstance(self.binning, int) or self.binning < 1:
            raise ValueError(f"binning: expected a positive integer, got {self.binning!r}")
        rows, cols = self.detector_shape
        if rows // self.binning < 2 or cols // self.binning < 2:
            raise ValueError(
                f"binning: {self.binning} leaves fewer than 2 pixels of the "
                f"{rows} x {cols} detector"
            )
        if jnp.shape(self.offset_mm) != (2,):
            raise ValueError(f"offset_mm: expected shape (2,), got {jnp.shape(self.offset_mm)}")
        values = {
            name: getattr(self, name)
            for name in (
                "source_detector_mm",
                "source_object_mm",
                "pixel_mm",
                "energy_kev",
                "photons",
                "gain",
            )
        }
        if jnp.shape(self.tone) != (len(TONE_KNOTS),):
            raise ValueError(
                f"tone: expected shape ({len(TONE_KNOTS)},), got {jnp.shape(self.tone)}"
            )
        if any(isinstance(v, jax.core.Tracer) for v in (*values.values(), self.tone)):
            return  # built inside a transformation: checked where it was concrete
        tone = np.asarray(self.tone, float)
        if not (np.all(np.isfinite(tone)) and np.all(np.diff(tone) > 0)):
            raise ValueError(f"tone: expected finite, strictly increasing values, got {tone}")
        for name, value in values.items():
            if jnp.shape(value) != () or not bool(jnp.isfinite(value)) or not float(value) > 0:
                raise ValueError(f"{name}: expected a positive finite scalar, got {value}")
        if not float(self.source_object_mm) < float(self.source_detector_mm):
            raise ValueError(
                "source_object_mm: expected the stage axis between source and detector "
                f"({float(self.source_object_mm)} >= {float(self.source_detector_mm)} mm)"
            )
        if not 10.0 <= float(self.energy_kev) <= 200.0:
            raise ValueError(
                f"energy_kev: expected a value in [10, 200] keV, got {self.energy_kev}"
            )

    @property
    def image_shape(self) -> tuple[int, int]:
        """(rows, columns) of a rendered image."""
        return (self.detector_shape[0] // self.binning, self.detector_shape[1] // self.binning)

    @property
    def magnification(self) -> Float[Array, ""]:
        """Magnification at the rotation axis, `source_detector_mm / source_object_mm`."""
        return self.source_detector_mm / self.source_object_mm

    def intrinsics(self) -> Float[Array, "3 3"]:
        """The intrinsic matrix K in binned pixels."""
        rows, cols = self.image_shape
        pitch = self.pixel_mm * self.binning
        f = self.source_detector_mm / pitch
        u0 = (cols - 1) / 2 + self.offset_mm[0] / pitch
        v0 = (rows - 1) / 2 + self.offset_mm[1] / pitch
        zero = jnp.zeros_like(f)
        one = jnp.ones_like(f)
        return jnp.stack(
            [jnp.stack([f, zero, u0]), jnp.stack([zero, f, v0]), jnp.stack([zero, zero, one])]
        )

    def pose(
        self, gamma: Float[ArrayLike, ""], tilt: Float[ArrayLike, ""] = 0.0
    ) -> tuple[Float[Array, "3 3"], Float[Array, "3"]]:
        """Rotation R and translation t taking object coordinates to the source frame.

        **Arguments:**

        - `gamma`: stage angle in radians (rotation about the object's Z axis).
        - `tilt`: tilt in radians about the horizontal detector axis, applied after gamma.

        **Returns:** `(R, t)` with `X_source = R X + t`.
        """
        dtype = self.source_object_mm.dtype
        gamma = jnp.asarray(gamma, dtype)
        tilt = jnp.asarray(tilt, dtype)
        view = jnp.asarray(_VIEW, dtype)
        rotation = view @ rotation_x(tilt) @ rotation_z(gamma)
        zero = jnp.zeros_like(self.source_object_mm)
        translation = jnp.stack([zero, zero, self.source_object_mm])
        return rotation, translation

    def projection(
        self, gamma: Float[ArrayLike, ""], tilt: Float[ArrayLike, ""] = 0.0
    ) -> Float[Array, "3 4"]:
        """The projection matrix `P = K [R | t]` of the view at stage angle `gamma`.

        A point X (object frame, mm) is rendered at the pixel `P [X; 1]` (dehomogenised),
        exactly where `render` puts it.

        **Arguments:**

        - `gamma`: stage angle in radians.
        - `tilt`: tilt in radians about the horizontal detector axis.

        **Returns:** `(3, 4)` projection matrix in binned pixels.
        """
        rotation, translation = self.pose(gamma, tilt)
        return self.intrinsics() @ jnp.concatenate([rotation, translation[:, None]], axis=1)
