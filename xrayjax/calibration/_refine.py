"""Refinement of a projection matrix by Levenberg-Marquardt on the reprojection error."""

from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import optimistix as optx
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ._checks import as_float_array, check_correspondences
from ._dlt import apply_transform, normalizing_transform, project_points

# Levenberg-Marquardt steps from the normal equations (Cholesky): compiles about twice as fast
# as the default QR of the damped Jacobian; parameters are scaled, so float64 keeps the
# squared condition number harmless.
NORMAL_CHOLESKY = lx.Normal(lx.Cholesky())

Loss = Literal["l2", "huber", "cauchy"]
_LOSSES = ("l2", "huber", "cauchy")


class CalibrationResult(eqx.Module):
    """Outcome of a calibration fit.

    **Fields:**

    - `P`: the fitted projection matrix `(3, 4)`, unit Frobenius norm.
    - `residuals`: `(n, 2)` reprojection residuals `project(P, X) - x` in pixels.
    - `errors`: `(n,)` their lengths in pixels.
    - `inliers`: `(n,)` points whose error is at most the inlier threshold (all points for l2).
    - `rms`: root mean square reprojection error over all points, pixels (per point, i.e.
      `sqrt(mean(errors**2))`).
    - `inlier_rms`: the same over the inliers.
    - `result`: the `optimistix.RESULTS` code of the (last) least-squares solve.
    - `steps`: number of Levenberg-Marquardt steps taken (summed over reweighting rounds).
    - `success`: true only if the solver succeeded, everything is finite, at least 6 points
      are inliers and `inlier_rms <= max_rms`. A failed or poor fit is never a success.
    """

    P: Float[Array, "3 4"]
    residuals: Float[Array, "n 2"]
    errors: Float[Array, " n"]
    inliers: Bool[Array, " n"]
    rms: Float[Array, ""]
    inlier_rms: Float[Array, ""]
    result: optx.RESULTS
    steps: Int[Array, ""]
    success: Bool[Array, ""]


def robust_weights(errors: Float[Array, "*n"], loss: Loss, scale: ArrayLike) -> Float[Array, "*n"]:
    """Iteratively-reweighted-least-squares weights `w(e) = rho'(e^2)` of a loss on the
    error length `e`: 1 (l2), `min(1, c/e)` (Huber), `1/(1 + (e/c)^2)` (Cauchy), `c = scale`.
    """
    if loss == "l2":
        return jnp.ones_like(errors)
    if loss == "huber":
        return jnp.minimum(1.0, scale / jnp.maximum(errors, jnp.finfo(errors.dtype).tiny))
    if loss == "cauchy":
        return 1.0 / (1.0 + (errors / scale) ** 2)
    raise ValueError(f"loss: expected one of {_LOSSES}, got {loss!r}")


class ProjectionChart(eqx.Module):
    """The chart of projection matrices in which `refine_projection` fits, with the data of
    the fit.

    Coordinates are Hartley-normalised (`normalizing_transform`: `T3` of the 3D points, `T2`
    of the pixels). The 11 parameters `d` move the normalised start `Pn0` (unit Frobenius
    norm) in the plane orthogonal to it, `Pn(d) = Pn0 + reshape(basis @ d, (3, 4))`, which
    fixes the scale gauge of `P`; `d = 0` is the start.

    **Fields:**

    - `Pn0`: `(3, 4)` the normalised start `T2 P0 T3^-1 / |T2 P0 T3^-1|`.
    - `basis`: `(12, 11)` orthonormal basis of the plane orthogonal to `Pn0` (row-major
      entries of a 3x4 matrix).
    - `Xn`: `(n, 3)` normalised 3D points; `xn`: `(n, 2)` normalised pixels.
    - `T3`: `(4, 4)` and `T2`: `(3, 3)` the normalising transforms.
    - `sqrt_w`: `(n,)` square roots of the point weights (ones for l2).
    """

    Pn0: Float[Array, "3 4"]
    basis: Float[Array, "12 11"]
    Xn: Float[Array, "n 3"]
    xn: Float[Array, "n 2"]
    T3: Float[Array, "4 4"]
    T2: Float[Array, "3 3"]
    sqrt_w: Float[Array, " n"]

    def projection(self, d: Float[ArrayLike, " 11"]) -> Float[Array, "3 4"]:
        """The projection matrix `(3, 4)` in pixels at chart parameters `d`, unit Frobenius
        norm: `T2^-1 Pn(d) T3`, normalised."""
        Pn = self.Pn0 + (self.basis @ jnp.asarray(d)).reshape(3, 4)
        P = jnp.linalg.solve(self.T2, Pn @ self.T3)
        return P / jnp.linalg.norm(P)


def projection_residuals(d: Float[Array, " 11"], chart: ProjectionChart) -> Float[Array, "n 2"]:
    """The residuals that `refine_projection` minimises: the reprojection errors
    `project(P(d), X_i) - x_i` in pixels, each point's scaled by `sqrt_w[i]`, with `P(d)`
    the chart's projection matrix at `d` (`ProjectionChart`). The residual function for
    `optimistix.least_squares(projection_residuals, solver, d0, chart)`.

    **Arguments:**

    - `d`: `(11,)` chart parameters.
    - `chart`: a `ProjectionChart` (`projection_chart`).

    **Returns:** `(n, 2)` weighted residuals in pixels.
    """
    # Normalised coordinates; dividing by the image normalisation scale gives pixels.
    Pn = chart.Pn0 + (chart.basis @ d).reshape(3, 4)
    return (project_points(Pn, chart.Xn) - chart.xn) / chart.T2[0, 0] * chart.sqrt_w[:, None]


def _tangent_basis(p: Float[Array, " 12"]) -> Float[Array, "12 11"]:
    # The basis only picks the chart (any plane transverse to the solution gives the same
    # normalised P), so no derivative flows through it; JAX has no JVP for a full SVD.
    p = jax.lax.stop_gradient(p)
    _, _, vt = jnp.linalg.svd(p[None, :], full_matrices=True)
    return vt[1:].T


def _chart(P0: Array, X: Array, x: Array, sqrt_w: Array) -> ProjectionChart:
    T3 = normalizing_transform(X)
    T2 = normalizing_transform(x)
    Pn0 = T2 @ P0 @ jnp.linalg.inv(T3)
    Pn0 = Pn0 / jnp.linalg.norm(Pn0)
    return ProjectionChart(
        Pn0=Pn0,
        basis=_tangent_basis(Pn0.reshape(-1)),
        Xn=apply_transform(T3, X),
        xn=apply_transform(T2, x),
        T3=T3,
        T2=T2,
        sqrt_w=sqrt_w,
    )


def projection_chart(
    P0: Float[ArrayLike, "3 4"],
    X: Float[ArrayLike, "n 3"],
    x: Float[ArrayLike, "n 2"],
    sqrt_w: Float[ArrayLike, " n"] | None = None,
) -> ProjectionChart:
    """The chart and data of `refine_projection`'s fit around the start `P0`
    (`ProjectionChart`), for `projection_residuals`. Jittable.

    **Arguments:**

    - `P0`: `(3, 4)` the start, e.g. from `dlt`.
    - `X`: `(n, 3)` 3D marker positions, `n >= 6`; `x`: `(n, 2)` their pixels.
    - `sqrt_w`: `(n,)` square roots of the point weights (default ones).

    **Returns:** a `ProjectionChart`.
    """
    X, x = check_correspondences(X, x, minimum=6)
    P0 = as_float_array(P0, "P0", (3, 4)).astype(X.dtype)
    if P0.shape != (3, 4):
        raise ValueError(f"P0: expected shape (3, 4), got {P0.shape}")
    n = X.shape[0]
    if sqrt_w is None:
        sqrt_w = jnp.ones(n, X.dtype)
    else:
        sqrt_w = as_float_array(sqrt_w, "sqrt_w", ()).astype(X.dtype)
        if sqrt_w.shape != (n,):
            raise ValueError(
                f"sqrt_w: expected shape ({n},) (one weight per point), got {sqrt_w.shape}"
            )
    return _chart(P0, X, x, sqrt_w)


def _summary(P, X, x, inlier_threshold, max_rms, result, steps) -> CalibrationResult:
    residuals = project_points(P, X) - x
    errors = jnp.linalg.norm(residuals, axis=-1)
    finite = jnp.all(jnp.isfinite(residuals)) & jnp.all(jnp.isfinite(P))
    inliers = errors <= inlier_threshold
    n_in = jnp.sum(inliers)
    rms = jnp.sqrt(jnp.mean(errors**2))
    inlier_rms = jnp.sqrt(
        jnp.sum(jnp.where(inliers, errors**2, 0.0)) / jnp.maximum(n_in, 1).astype(errors.dtype)
    )
    success = (result == optx.RESULTS.successful) & finite & (n_in >= 6) & (inlier_rms <= max_rms)
    return CalibrationResult(
        P=P,
        residuals=residuals,
        errors=errors,
        inliers=inliers,
        rms=rms,
        inlier_rms=inlier_rms,
        result=result,
        steps=steps,
        success=success,
    )


@eqx.filter_jit
def _refine(P0, X, x, loss, loss_scale, inlier_threshold, max_rms, rounds, rtol, atol, max_steps):
    chart = _chart(P0, X, x, jnp.ones(X.shape[0], X.dtype))
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol, linear_solver=NORMAL_CHOLESKY)

    def errors_at(d):
        return jnp.linalg.norm(projection_residuals(d, chart), axis=-1)

    def solve(d, sqrt_w):
        weighted = eqx.tree_at(lambda c: c.sqrt_w, chart, sqrt_w)
        sol = optx.least_squares(
            projection_residuals, solver, d, weighted, max_steps=max_steps, throw=False
        )
        return sol.value, sol.result, sol.stats["num_steps"]

    d0 = jnp.zeros(11, X.dtype)
    d, result, steps = solve(d0, jnp.sqrt(robust_weights(errors_at(d0), loss, loss_scale)))

    def reweight(_, carry):
        d, _result, steps = carry
        d, result, more = solve(d, jnp.sqrt(robust_weights(errors_at(d), loss, loss_scale)))
        return d, result, steps + more

    if rounds > 1:
        d, result, steps = jax.lax.fori_loop(1, rounds, reweight, (d, result, steps))
    return _summary(chart.projection(d), X, x, inlier_threshold, max_rms, result, steps)


def refine_projection(
    P0: Float[ArrayLike, "3 4"],
    X: Float[ArrayLike, "n 3"],
    x: Float[ArrayLike, "n 2"],
    loss: Loss = "l2",
    *,
    loss_scale: float = 1.0,
    inlier_threshold: float | None = None,
    max_rms: float = 1.0,
    reweighting_rounds: int = 10,
    rtol: float | None = None,
    atol: float | None = None,
    max_steps: int = 256,
) -> CalibrationResult:
    """Refine a projection matrix by minimising the reprojection error (Hartley & Zisserman
    sec. 7.2, "gold standard") with `optimistix.least_squares` and Levenberg-Marquardt.

    The cost is `sum_i rho(|project(P, X_i) - x_i|^2)` in pixels. The scale gauge of `P` is
    fixed by a chart of 11 parameters on the plane through `P0` orthogonal to it (Hartley
    normalised coordinates); robust losses are minimised by iteratively reweighted least
    squares: each round scales the residuals of point i by `sqrt(w_i)`, `w_i` the loss weight
    (`robust_weights`) at the previous round's errors. The fit runs in JAX's default float
    type: float64 when `jax_enable_x64` is on (recommended), else float32 with looser default
    tolerances.

    **Arguments:**

    - `P0`: initial projection matrix `(3, 4)`, e.g. from `dlt`.
    - `X`: `(n, 3)` 3D marker positions, `n >= 6`.
    - `x`: `(n, 2)` their measured pixels `(x, y)`.
    - `loss`: `"l2"`, `"huber"` or `"cauchy"`.
    - `loss_scale`: the robust loss's scale `c` in pixels (errors beyond it are down-weighted).
    - `inlier_threshold`: error (pixels) up to which a point counts as an inlier; default
      `3 * loss_scale` for robust losses and all points for l2.
    - `max_rms`: a fit whose inlier RMS exceeds this (pixels) is reported as not a success.
    - `reweighting_rounds`: rounds of reweighting for the robust losses (l2 uses one solve).
    - `rtol`, `atol`: Levenberg-Marquardt tolerances (default 1e-10 in float64, 1e-5 in float32).
    - `max_steps`: step limit of each solve.

    **Returns:** a `CalibrationResult`.
    """
    if loss not in _LOSSES:
        raise ValueError(f"loss: expected one of {_LOSSES}, got {loss!r}")
    if not loss_scale > 0:
        raise ValueError(f"loss_scale: expected a positive number of pixels, got {loss_scale}")
    if reweighting_rounds < 1:
        raise ValueError(f"reweighting_rounds: expected >= 1, got {reweighting_rounds}")
    X, x = check_correspondences(X, x, minimum=6)
    # optimistix's Levenberg-Marquardt needs one dtype throughout: float64 whenever x64 is on
    dtype = jnp.result_type(float)
    X, x = X.astype(dtype), x.astype(dtype)
    P0 = as_float_array(P0, "P0", (3, 4)).astype(dtype)
    if P0.shape != (3, 4):
        raise ValueError(f"P0: expected shape (3, 4), got {P0.shape}")
    if inlier_threshold is None:
        inlier_threshold = float("inf") if loss == "l2" else 3.0 * loss_scale
    double = X.dtype == jnp.float64
    tol = 1e-10 if double else 1e-5
    rounds = 1 if loss == "l2" else int(reweighting_rounds)

    def dynamic(value):  # traced, so new values do not recompile
        return jnp.asarray(value, dtype)

    return _refine(
        P0,
        X,
        x,
        loss,
        dynamic(loss_scale),
        dynamic(inlier_threshold),
        dynamic(max_rms),
        rounds,
        dynamic(tol if rtol is None else rtol),
        dynamic(tol if atol is None else atol),
        max_steps,
    )
