"""n-view triangulation (linear, normalised DLT; Hartley & Zisserman sec. 12.2)."""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._checks import check_finite, check_rank_projections
from ._points import dehomogenize, project


def triangulate(Ps: Float[ArrayLike, "v 3 4"], xs: Float[ArrayLike, "v 2"]) -> Float[Array, "3"]:
    """The 3D point seen at `xs[v]` in views `Ps[v]`, for `V >= 2` views.

    Linear triangulation: the null vector of the `2V x 4` system `x P^3 - P^1 = 0`,
    `y P^3 - P^2 = 0` (H&Z eq. 12.2), solved by SVD after translating and scaling the image
    points to unit spread and scaling every row to unit norm, so the result is accurate in
    float32 for pixel coordinates of large detectors. A point triangulated at infinity
    (parallel rays) comes back with `inf` coordinates.

    Errors naming the argument (`equinox.error_if`, inside `jit` too): NaN or inf in `Ps` or
    `xs`; a rank-deficient `Ps[v]`; camera centres that all coincide (the stacked `3V x 4`
    rows of `Ps` have rank < 4); and a system of rank < 3, where the rays of `xs` do not
    fix one point (they all run along the line through the camera centres).

    **Arguments:**

    - `Ps`: projection matrices `(V, 3, 4)`.
    - `xs`: pixel points `(V, 2)`, one per view.

    **Returns:** `X`, `(3,)`.
    """
    Ps = jnp.asarray(Ps)
    xs = jnp.asarray(xs)
    if Ps.ndim != 3 or Ps.shape[1:] != (3, 4):
        raise ValueError(f"Ps must be projection matrices (V, 3, 4), got shape {Ps.shape}")
    if Ps.shape[0] < 2:
        raise ValueError(f"triangulate needs at least 2 views, got Ps with shape {Ps.shape}")
    if xs.shape != (Ps.shape[0], 2):
        raise ValueError(
            f"xs must have one point per view: Ps has {Ps.shape[0]} views, xs has shape {xs.shape}"
        )
    Ps = check_rank_projections(Ps, "Ps")
    xs = check_finite(xs, "xs")
    Ps = eqx.error_if(
        Ps,
        _coincident_centres(Ps),
        "Ps must have at least two distinct camera centres (got coincident ones)",
    )
    centre = jnp.mean(xs, axis=0)
    offsets = xs - centre[None]
    spread = jnp.sqrt(jnp.mean(jnp.sum(offsets**2, axis=-1)))
    scale = jnp.where(spread > 0, spread, 1.0)
    u = offsets / scale
    zero, one = jnp.zeros_like(scale), jnp.ones_like(scale)
    N = jnp.stack(
        [
            jnp.stack([1 / scale, zero, -centre[0] / scale]),
            jnp.stack([zero, 1 / scale, -centre[1] / scale]),
            jnp.stack([zero, zero, one]),
        ]
    )
    Pn = jnp.einsum("ij,vjk->vik", N, Ps)
    # First pass in the given world frame, then a second one with the world origin moved to
    # the first estimate, where the homogeneous solution is close to (0, 0, 0, 1) and so
    # well conditioned in float32.
    X0_h, s = _solve_homogeneous(Pn, u)
    # Rank < 3: a pencil of solutions (the shifted frame below would hide it, X0 being
    # arbitrary then).
    X0_h = eqx.error_if(
        X0_h,
        jax.lax.stop_gradient(s[2] <= 100 * jnp.finfo(s.dtype).eps * s[0]),
        "xs do not fix one point: every ray runs along the line through the camera centres",
    )
    X0 = dehomogenize(X0_h)
    X0 = jnp.where(jnp.isfinite(X0), X0, 0.0)
    shift = jnp.concatenate([jnp.eye(3, dtype=Ps.dtype), X0[:, None]], axis=1)
    shift = jnp.concatenate([shift, jnp.eye(4, dtype=Ps.dtype)[3:]], axis=0)
    delta_h, _ = _solve_homogeneous(jnp.einsum("vij,jk->vik", Pn, shift), u)
    return X0 + dehomogenize(delta_h)


def _coincident_centres(Ps: Array) -> Array:
    """Whether all cameras share one centre: the `3V` rows of `Ps` then have a common null
    vector (rank < 4). The fourth column is scaled like the first three (one world scale
    for all views) and every row to unit norm, so the test does not depend on units."""
    Ps = jax.lax.stop_gradient(Ps)
    ratios = jnp.linalg.norm(Ps[:, :, :3], axis=(1, 2)) / jnp.linalg.norm(Ps[:, :, 3], axis=1)
    k = jnp.exp(jnp.mean(jnp.log(jnp.where(jnp.isfinite(ratios), ratios, 1.0))))
    rows = Ps.at[:, :, 3].multiply(k).reshape(-1, 4)
    rows = rows / jnp.linalg.norm(rows, axis=-1, keepdims=True)  # rows are non-zero (rank 3)
    s = jnp.linalg.svd(rows, compute_uv=False)
    return s[3] <= 100 * jnp.finfo(rows.dtype).eps * s[0]


def _solve_homogeneous(Pn: Array, u: Array) -> tuple[Array, Array]:
    """The unit null vector of the normalised `2V x 4` system and its singular values."""
    Pn = Pn / jnp.linalg.norm(Pn, axis=(1, 2), keepdims=True)
    rows = jnp.concatenate([u[:, :1] * Pn[:, 2] - Pn[:, 0], u[:, 1:] * Pn[:, 2] - Pn[:, 1]], axis=0)
    rows = rows / jnp.linalg.norm(rows, axis=-1, keepdims=True)
    _, s, vt = jnp.linalg.svd(rows, full_matrices=False)
    return vt[-1], s


def reprojection_errors(
    Ps: Float[ArrayLike, "v 3 4"], X: Float[ArrayLike, "3"], xs: Float[ArrayLike, "v 2"]
) -> Float[Array, " v"]:
    """Distance in pixels, per view, between `project(Ps[v], X)` and `xs[v]`."""
    reprojected = jax.vmap(project, in_axes=(0, None))(jnp.asarray(Ps), jnp.asarray(X))
    return jnp.linalg.norm(reprojected - jnp.asarray(xs), axis=-1)
