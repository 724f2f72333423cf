"""n-view triangulation: linear DLT (Hartley & Zisserman sec. 12.2) refined to the least
reprojection error (sec. 12.3)."""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._checks import check_finite, check_rank_projections
from ._points import dehomogenize, project


def triangulate(Ps: Float[ArrayLike, "v 3 4"], xs: Float[ArrayLike, "v 2"]) -> Float[Array, "3"]:
    """The 3D point seen at `xs[v]` in views `Ps[v]`, for `V >= 2` views.

    The point of least squared reprojection error `sum_v |project(Ps[v], X) - xs[v]|^2`
    (H&Z sec. 12.3), found from the linear solution (the null vector of the `2V x 4` system
    `x P^3 - P^1 = 0`, `y P^3 - P^2 = 0`, H&Z eq. 12.2, with the image points translated and
    scaled to unit spread and each `Ps[v]` scaled to `|P^3_{1:3}| = 1`, so every row's
    residual is its pixel error times the point's depth) by Gauss-Newton steps, each kept
    only if it lowers the error: the result reprojects at least as well as the linear one.
    The steps are taken in a frame centred on the estimate, so the result is accurate in
    float32 for pixel coordinates of large detectors. Its derivative is the minimiser's
    (implicit function theorem), not that of the steps. A point triangulated at infinity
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
    # One depth unit for every view: with `|P^3_{1:3}| = 1` the third coordinate of
    # `P X` is the depth of X, so each row's algebraic residual is the pixel error times
    # that depth (the same for all views up to their distance differences), whatever scale
    # each `Ps[v]` came in.
    depth_norm = jnp.linalg.norm(Pn[:, 2, :3], axis=-1)
    Pn = Pn / jnp.where(depth_norm > 0, depth_norm, 1.0)[:, None, None]
    rows = jnp.concatenate([u[:, :1] * Pn[:, 2] - Pn[:, 0], u[:, 1:] * Pn[:, 2] - Pn[:, 1]])
    _, _, vt = jnp.linalg.svd(rows, full_matrices=False)
    X0_h = eqx.error_if(
        vt[-1],
        _pencil(rows),
        "xs do not fix one point: every ray runs along the line through the camera centres",
    )
    X0 = dehomogenize(X0_h)
    at_infinity = ~jnp.all(jnp.isfinite(X0))
    # Gauss-Newton without derivatives (the derivative is the minimiser's, below), in the
    # frame centred on X: the step is small, so accurate in float32.
    fixed = jax.lax.stop_gradient((Pn, u))
    X = _refine(jax.lax.stop_gradient(jnp.where(at_infinity, 0.0, X0)), *fixed)
    # The derivative of the minimiser (implicit function theorem): a Newton step of the
    # cost's gradient, zero in value at the minimum, carries `-H^-1 d(grad)`.
    newton = _newton_step(X, Pn, u)
    X = X - newton + jax.lax.stop_gradient(newton)
    return jnp.where(at_infinity, dehomogenize(X0_h), X)


# Gauss-Newton steps after the linear solution. On noisy stage views (2 to 5 views, 0.1 to
# 3 px) its RMS reprojection error is at most 0.7% above the least, which two steps reach
# to 1e-6; the other two are a margin.
_REFINEMENTS = 4


@jax.jit  # one compilation per shape for eager calls too (the loop's body is traced once)
def _refine(X: Array, Pn: Array, u: Array) -> Array:
    """`X` after `_REFINEMENTS` Gauss-Newton steps on the normalised reprojection error."""
    # The cost's rounding: that of each residual (`eps` times its terms) times `2 |r|`.
    rounding = 32 * jnp.finfo(u.dtype).eps * jnp.sqrt(2 * u.size) * (1 + jnp.max(jnp.abs(u)))
    start = (X, _cost(jnp.zeros_like(X), X, Pn, u), jnp.ones_like(rounding))
    X, _, _ = jax.lax.fori_loop(
        0, _REFINEMENTS, lambda _, state: _gauss_newton_step(state, (Pn, u), rounding), start
    )
    return X


@jax.jit
def _newton_step(X: Array, Pn: Array, u: Array) -> Array:
    """`H^-1 grad` of the cost at `X`, the Hessian `H` held constant."""
    zero = jnp.zeros_like(X)
    H = jax.hessian(_cost)(zero, X, *jax.lax.stop_gradient((Pn, u)))
    return jnp.linalg.solve(H, jax.grad(_cost)(zero, X, Pn, u))


def _gauss_newton_step(
    state: tuple[Array, Array, Array], fixed: tuple[Array, Array], rounding: Array
) -> tuple[Array, Array, Array]:
    """One Gauss-Newton step from `X` (cost `cost`), scaled by `shrink`: kept unless it raises
    the cost beyond its rounding; one that does is retried at a quarter of its length."""
    X, cost, shrink = state
    zero = jnp.zeros_like(X)
    q, r = jnp.linalg.qr(jax.jacfwd(_residuals)(zero, X, *fixed))
    step = -shrink * jax.scipy.linalg.solve_triangular(r, q.T @ _residuals(zero, X, *fixed))
    new_cost = _cost(step, X, *fixed)
    better = new_cost <= cost + rounding * jnp.sqrt(cost)  # False for NaN
    return (
        jnp.where(better, X + step, X),
        jnp.where(better, jnp.minimum(new_cost, cost), cost),
        jnp.where(better, 1.0, shrink / 4),
    )


def _residuals(step: Array, X: Array, Pn: Array, u: Array) -> Array:
    """Normalised reprojection residuals `(2V,)` of the point `X + step`."""
    Xh = jnp.concatenate([step, jnp.ones_like(step[:1])])
    shifted = Pn.at[:, :, 3].add(Pn[:, :, :3] @ X)  # Pn in the frame centred on X
    p = shifted @ Xh
    return (p[:, :2] / p[:, 2:] - u).reshape(-1)


def _cost(step: Array, X: Array, Pn: Array, u: Array) -> Array:
    r = _residuals(step, X, Pn, u)
    return jnp.sum(r * r)


def _pencil(rows: Array) -> Array:
    """Whether the `2V x 4` system has rank < 3, a pencil of solutions (rows scaled to unit
    norm so the test does not depend on units)."""
    rows = jax.lax.stop_gradient(rows)
    rows = rows / jnp.linalg.norm(rows, axis=-1, keepdims=True)
    s = jnp.linalg.svd(rows, compute_uv=False)
    return s[2] <= 100 * jnp.finfo(s.dtype).eps * s[0]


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


def reprojection_errors(
    Ps: Float[ArrayLike, "v 3 4"], X: Float[ArrayLike, "3"], xs: Float[ArrayLike, "v 2"]
) -> Float[Array, " v"]:
    """Distance in pixels, per view, between `project(Ps[v], X)` and `xs[v]`."""
    reprojected = jax.vmap(project, in_axes=(0, None))(jnp.asarray(Ps), jnp.asarray(X))
    return jnp.linalg.norm(reprojected - jnp.asarray(xs), axis=-1)
