"""The image-intensifier (hyperbolic) projection model of GDXray's castings rig.

Mery & Filbert (2002), appendix A: a point M in object coordinates goes to the source frame
by the manipulator pose `Hp = [R t; 0 1]`, is projected centrally `(x, y) = f (X, Y) / Z`,
is distorted by the curved screen `(x'', y'') = c (x, y)` with
`c = 1 / sqrt(1 - x^2/a^2 - y^2/b^2)`, and lands on `w = A (x'', y'', 1)` with
`A = [[kx cos(alpha), ky sin(alpha), u0], [-kx sin(alpha), ky cos(alpha), v0]]`, where
`w[0]` is the image row and `w[1]` the column. xrayjax returns `(x=column, y=row)`.
"""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._points import homogeneous


class HyperbolicModel(eqx.Module):
    """Parameters `(alpha, u0, v0, f, a, b, kx, ky)` of the image-intensifier model, in the
    order of GDXray's `HyperbolicModel.txt`.
    """

    alpha: Float[Array, ""]
    u0: Float[Array, ""]
    v0: Float[Array, ""]
    f: Float[Array, ""]
    a: Float[Array, ""]
    b: Float[Array, ""]
    kx: Float[Array, ""]
    ky: Float[Array, ""]

    def __init__(self, alpha, u0, v0, f, a, b, kx, ky):
        values = [alpha, u0, v0, f, a, b, kx, ky]
        names = ["alpha", "u0", "v0", "f", "a", "b", "kx", "ky"]
        for name, value in zip(names, values, strict=True):
            setattr(self, name, jnp.asarray(value, dtype=jnp.result_type(float)))

    def _screen_to_pixel(self) -> Float[Array, "3 3"]:
        """3x3 map from screen coordinates (x'', y'', 1) to (column, row, 1)."""
        c, s = jnp.cos(self.alpha), jnp.sin(self.alpha)
        zero, one = jnp.zeros_like(c), jnp.ones_like(c)
        row = jnp.stack([self.kx * c, self.ky * s, self.u0])
        col = jnp.stack([-self.kx * s, self.ky * c, self.v0])
        return jnp.stack([col, row, jnp.stack([zero, zero, one])])


def _source_frame(Hp: Array, X: Array) -> Array:
    return jnp.einsum("ij,...j->...i", Hp[:3, :], homogeneous(X))


def project_hyperbolic(
    model: HyperbolicModel, Hp: Float[ArrayLike, "4 4"], X: Float[ArrayLike, "*batch 3"]
) -> Float[Array, "*batch 2"]:
    """Project 3D object points through the image intensifier (distorted image).

    **Arguments:**

    - `model`: the `HyperbolicModel`.
    - `Hp`: the manipulator pose `(4, 4)` of the view (object to source frame).
    - `X`: 3D points `(..., 3)` in object coordinates.

    **Returns:** pixel points `(..., 2)` as `(x=column, y=row)`; `inf` for points whose ray
    misses the intensifier's screen (`x^2/a^2 + y^2/b^2 >= 1`).
    """
    Xs = _source_frame(jnp.asarray(Hp), jnp.asarray(X))
    xy = model.f * Xs[..., :2] / Xs[..., 2:]
    r2 = (xy[..., 0] / model.a) ** 2 + (xy[..., 1] / model.b) ** 2
    on_screen = r2 < 1
    c = 1 / jnp.sqrt(jnp.where(on_screen, 1 - r2, 1.0))
    screen = c[..., None] * xy
    A = model._screen_to_pixel()
    w = jnp.einsum("ij,...j->...i", A[:2], homogeneous(screen))
    # Rays outside the screen's ellipse (x^2/a^2 + y^2/b^2 >= 1) have no image: inf, not NaN.
    return jnp.where(on_screen[..., None], w, jnp.inf)


def undistort_hyperbolic(
    model: HyperbolicModel, w: Float[ArrayLike, "*batch 2"]
) -> Float[Array, "*batch 2"]:
    """Remove the screen distortion: map distorted pixels `(x=column, y=row)` to the pixels
    the linear model `linear_projection(model, Hp)` gives, by the closed-form inverse
    `s = 1 / (1 + x''^2/a^2 + y''^2/b^2)`, `(x, y) = sqrt(s) (x'', y'')`.
    """
    A = model._screen_to_pixel()
    screen = jnp.einsum("ij,...j->...i", jnp.linalg.inv(A)[:2], homogeneous(jnp.asarray(w)))
    s = 1 / (1 + (screen[..., 0] / model.a) ** 2 + (screen[..., 1] / model.b) ** 2)
    linear = jnp.sqrt(s)[..., None] * screen
    return jnp.einsum("ij,...j->...i", A[:2], homogeneous(linear))


def linear_projection(model: HyperbolicModel, Hp: Float[ArrayLike, "4 4"]) -> Float[Array, "3 4"]:
    """The projection matrix `P = A diag(f, f, 1) [R | t]` of the undistorted image, so that
    `project(P, X) == undistort_hyperbolic(model, project_hyperbolic(model, Hp, X))`.
    """
    Hp = jnp.asarray(Hp)
    A = model._screen_to_pixel()
    one = jnp.ones_like(model.f)
    focal = jnp.diag(jnp.stack([model.f, model.f, one]))
    return A @ focal @ Hp[:3, :]
