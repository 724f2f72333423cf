"""A parametric rotation-stage rig whose projection matrices follow from the stage angle,
fitted jointly to the markers of many views."""

from collections.abc import Callable, Sequence
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Bool, Float, Int, Shaped

from ._dlt import apply_transform
from ._refine import NORMAL_CHOLESKY


def rotation_from_vector(w: Float[Array, " 3"]) -> Float[Array, "3 3"]:
    """Rodrigues' formula: the rotation by `|w|` radians about `w / |w|` (identity for 0)."""
    theta2 = jnp.sum(w**2)
    small = theta2 < 1e-12
    safe2 = jnp.where(small, 1.0, theta2)
    theta = jnp.sqrt(safe2)
    a = jnp.where(small, 1.0 - theta2 / 6.0, jnp.sin(theta) / theta)
    b = jnp.where(small, 0.5 - theta2 / 24.0, (1.0 - jnp.cos(theta)) / safe2)
    zero = jnp.zeros_like(w[0])
    W = jnp.stack(
        [
            jnp.stack([zero, -w[2], w[1]]),
            jnp.stack([w[2], zero, -w[0]]),
            jnp.stack([-w[1], w[0], zero]),
        ]
    )
    return jnp.eye(3, dtype=w.dtype) + a * W + b * (W @ W)


def _vector_from_rotation(R: Array) -> Array:
    # Inverse of Rodrigues' formula (for starting values; a half turn from the eigenvector).
    cos = jnp.clip((jnp.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    theta = jnp.arccos(cos)
    axis = jnp.stack([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    sin = jnp.sin(theta)
    general = axis / jnp.where(sin > 1e-12, 2.0 * sin, 1.0) * theta
    half_turn = jnp.linalg.eigh((R + R.T) / 2.0)[1][:, -1] * theta
    vector = jnp.where(jnp.pi - theta < 1e-6, half_turn, general)
    return jnp.where(theta < 1e-8, jnp.zeros_like(vector), vector)


def _decompose(P: Array) -> tuple[Array, Array, Array]:
    # P ~ K [R | t] by RQ decomposition (K[2, 2] = 1, t in the scale of R).
    P = P * jnp.where(jnp.linalg.det(P[:, :3]) < 0, -1.0, 1.0)
    flip = jnp.eye(3, dtype=P.dtype)[::-1]
    q, r = jnp.linalg.qr((flip @ P[:, :3]).T)
    K, R = flip @ r.T @ flip, flip @ q.T
    D = jnp.diag(jnp.where(jnp.diag(K) < 0, -1.0, 1.0))
    K, R = K @ D, D @ R
    t = jnp.linalg.solve(K, P[:, 3])
    return K / K[2, 2], R, t


def _axis_frame(axis_angles: Float[Array, " 2"]) -> Float[Array, "3 3"]:
    # Columns e1, e2, a: the stage axis a = Ry(beta) Rx(alpha) e_z and two directions normal to it.
    alpha, beta = axis_angles[0], axis_angles[1]
    ca, sa, cb, sb = jnp.cos(alpha), jnp.sin(alpha), jnp.cos(beta), jnp.sin(beta)
    zero = jnp.zeros_like(ca)
    rx = jnp.stack(
        [jnp.stack([ca / ca, zero, zero]), jnp.stack([zero, ca, -sa]), jnp.stack([zero, sa, ca])]
    )
    ry = jnp.stack(
        [jnp.stack([cb, zero, sb]), jnp.stack([zero, cb / cb, zero]), jnp.stack([-sb, zero, cb])]
    )
    return ry @ rx


class StageRig(eqx.Module):
    """A source, a flat detector and a rotation stage, as a pinhole model whose projection
    matrix follows from the stage angle (paper sec. 3.4: the P_i of the views come from the
    calibration of the rig).

    A target point X (object frame of the stage at angle 0) turns about the stage axis, the
    line through `c` with direction `a` (object frame), by the stage angle gamma; then goes to
    the source frame by `(R0, t0)` and is projected by
    `K = [[f, skew, u0], [0, aspect f, v0], [0, 0, 1]]`:
    `P(gamma) = K [R0 Ra(gamma) | t0 + R0 (c - Ra(gamma) c)]`.

    A flat detector at any tilt under a point source is exactly this model: the central
    projection onto a plane, read in the plane's (possibly non-square, non-orthogonal)
    pixel axes, is `x ~ A [R | t] X` with `A` an invertible 3x3 matrix, and the RQ
    decomposition `A = K Q` (`K` upper triangular, `Q` a rotation absorbed into `R0`) gives
    a general upper-triangular `K`. The default `aspect = 1`, `skew = 0` (square pixels, a
    detector normal to the central ray, up to the principal point) is the special case.

    **Fields:**

    - `f`, `u0`, `v0`: focal length `fx` and principal point, pixels.
    - `rotation`: `(3,)` rotation vector of `R0` (object frame at gamma = 0 to source frame).
    - `translation`: `(3,)` `t0`, object units (mm).
    - `axis_angles`: `(2,)` `(alpha, beta)` with `a = Ry(beta) Rx(alpha) e_z` (zero: the
      object's z axis).
    - `axis_offset`: `(2,)` position of the axis: `c = c1 e1 + c2 e2` with `e1, e2` the
      first two columns of `Ry(beta) Rx(alpha)` (normal to `a`).
    - `aspect`: `fy / fx` (1: square pixels); `skew`: `K[0, 1]`, pixels (0: orthogonal axes).
    """

    f: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    u0: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    v0: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    rotation: Float[Array, " 3"] = eqx.field(converter=jnp.asarray)
    translation: Float[Array, " 3"] = eqx.field(converter=jnp.asarray)
    axis_angles: Float[Array, " 2"] = eqx.field(converter=jnp.asarray, default=(0.0, 0.0))
    axis_offset: Float[Array, " 2"] = eqx.field(converter=jnp.asarray, default=(0.0, 0.0))
    aspect: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=1.0)
    skew: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.0)

    def intrinsics(self) -> Float[Array, "3 3"]:
        """`K` (pixels)."""
        zero, one = jnp.zeros_like(self.f), jnp.ones_like(self.f)
        return jnp.stack(
            [
                jnp.stack([self.f, self.skew * one, self.u0]),
                jnp.stack([zero, self.aspect * self.f, self.v0]),
                jnp.stack([zero, zero, one]),
            ]
        )

    def axis(self) -> Float[Array, " 3"]:
        """Unit direction `a` of the stage axis, object frame."""
        return _axis_frame(self.axis_angles)[:, 2]

    def pose(self, gamma: Float[ArrayLike, ""]) -> tuple[Float[Array, "3 3"], Float[Array, " 3"]]:
        """`(R, t)` with `X_source = R X + t` at stage angle `gamma` (radians)."""
        frame = _axis_frame(self.axis_angles)
        gamma = jnp.asarray(gamma, self.f.dtype)
        Ra = rotation_from_vector(gamma * frame[:, 2])
        c = frame[:, :2] @ self.axis_offset
        R0 = rotation_from_vector(self.rotation)
        return R0 @ Ra, self.translation + R0 @ (c - Ra @ c)

    def projection(self, gamma: Float[ArrayLike, ""]) -> Float[Array, "3 4"]:
        """The projection matrix `(3, 4)` of the view at stage angle `gamma` (radians)."""
        R, t = self.pose(gamma)
        return self.intrinsics() @ jnp.concatenate([R, t[:, None]], axis=1)


class RigCalibration(eqx.Module):
    """Outcome of `calibrate_rig`.

    **Fields:**

    - `rig`: the fitted `StageRig`.
    - `angle_offsets`: `(V,)` fitted corrections of the stage angles (radians; the first is 0:
      it fixes the zero of the stage angle).
    - `projections`: `(V, 3, 4)` `rig.projection(gammas[i] + angle_offsets[i])`.
    - `rig_std`, `angle_offsets_std`: one-sigma uncertainties of the same fields, from
      `(J^T J)^-1 sigma^2` at the solution, `sigma^2` the residual variance per coordinate
      (0 for fixed parameters).
    - `covariance`: `(p, p)` covariance of the free parameters, in the order
      `f, u0, v0, rotation, translation, axis_angles, axis_offset, aspect, skew,
      angle_offsets[1:]`, leaving out fixed ones.
    - `residuals`: `(K, 2)` reprojection residuals (pixels) of all observations;
      `view`, `marker`: `(K,)` their view and marker index.
    - `view_rms`: `(V,)` RMS error per view; `rms`: over all observations (pixels per point).
    - `result`, `steps`: optimistix result code and number of steps.
    - `success`: solver success, finite values and `rms <= max_rms`.
    - `view_fits`: with images, the per-view robust fits (`CalibrationResult` per view,
      before outlier removal) whose inliers entered the joint fit; else `None`.
    """

    rig: StageRig
    angle_offsets: Float[Array, " V"]
    projections: Float[Array, "V 3 4"]
    rig_std: StageRig
    angle_offsets_std: Float[Array, " V"]
    covariance: Float[Array, "p p"]
    residuals: Float[Array, "K 2"]
    view: Int[Array, " K"]
    marker: Int[Array, " K"]
    view_rms: Float[Array, " V"]
    rms: Float[Array, ""]
    result: optx.RESULTS
    steps: Int[Array, ""]
    success: Bool[Array, ""]
    view_fits: tuple | None = None


_FIELDS = (
    "f",
    "u0",
    "v0",
    "rotation",
    "translation",
    "axis_angles",
    "axis_offset",
    "aspect",
    "skew",
)
_SIZES = (1, 1, 1, 3, 3, 2, 2, 1, 1)
_N_RIG = sum(_SIZES)  # 15
_AXIS, _OFFSET, _SHAPE = slice(9, 11), slice(11, 13), slice(13, 15)


def _rig_to_vector(rig: StageRig) -> np.ndarray:
    return np.concatenate([np.ravel(np.asarray(getattr(rig, k), np.float64)) for k in _FIELDS])


def _rig_from_vector(v: Array) -> StageRig:
    parts, i = {}, 0
    for name, size in zip(_FIELDS, _SIZES, strict=True):
        parts[name] = v[i] if size == 1 else v[i : i + size]
        i += size
    return StageRig(**parts)


class RigProblem(eqx.Module):
    """The least-squares problem of `calibrate_rig`: views padded to `n` markers, point `k`
    of view `v` counting with weight `w[v, k]` (1 observed, 0 padding), and the map from the
    fit's parameters `q` `(p,)` to the full parameter vector `start + transform @ q`, whose
    entries are the `StageRig` fields in the order `f, u0, v0, rotation (3), translation
    (3), axis_angles (2), axis_offset (2), aspect, skew` and then the angle offsets of views
    1 to V-1 (view 0's is 0). `rig_problem` builds it as `calibrate_rig` does (`transform`
    whitens the Jacobian at the start and leaves out fixed parameters); any other `start`
    and `transform` (e.g. zeros and the identity: `q` is the full vector) define the same
    residuals in other coordinates.

    **Fields:**

    - `X`: `(V, n, 3)` 3D marker positions per view; `x`: `(V, n, 2)` their pixels.
    - `w`: `(V, n)` weights (1 or 0).
    - `gammas`: `(V,)` nominal stage angles, radians.
    - `start`: `(m,)` the full vector at `q = 0`, `m = 15 + V - 1`.
    - `transform`: `(m, p)` the map of `q` into the full vector.
    """

    X: Float[Array, "V n 3"]
    x: Float[Array, "V n 2"]
    w: Float[Array, "V n"]
    gammas: Float[Array, " V"]
    start: Float[Array, " m"]
    transform: Float[Array, "m p"]

    def rig(self, q: Float[Array, " p"]) -> StageRig:
        """The `StageRig` at parameters `q`."""
        return _rig_from_vector((self.start + self.transform @ q)[:_N_RIG])

    def angle_offsets(self, q: Float[Array, " p"]) -> Float[Array, " V"]:
        """`(V,)` the stage-angle offsets at parameters `q` (radians; the first is 0)."""
        full = self.start + self.transform @ q
        return jnp.concatenate([jnp.zeros(1, full.dtype), full[_N_RIG:]])

    def projections(self, q: Float[Array, " p"]) -> Float[Array, "V 3 4"]:
        """`(V, 3, 4)` the views' projection matrices at parameters `q`:
        `rig(q).projection(gammas + angle_offsets(q))`."""
        full = self.start + self.transform @ q
        rig = _rig_from_vector(full[:_N_RIG])
        offsets = jnp.concatenate([jnp.zeros(1, full.dtype), full[_N_RIG:]])
        return jax.vmap(rig.projection)(self.gammas + offsets)


def _homogeneous_images(Ps: Array, problem: RigProblem) -> tuple[Array, Array]:
    Xh = jnp.concatenate([problem.X, jnp.ones_like(problem.X[..., :1])], axis=-1)
    return Xh, jnp.einsum("vab,vnb->vna", Ps, Xh)


def _residuals_and_jacobian(q: Array, problem: RigProblem) -> tuple[Array, Array]:
    # Residuals (V, n, 2) and their Jacobian (V, n, 2, p) by the chain rule through the
    # V projection matrices: d project(P, X) / dP in closed form, dP / dq by jacfwd of the
    # small map q -> (V, 3, 4). Much cheaper than jacfwd through every point.
    dPs, Ps = jax.jacfwd(lambda q: (problem.projections(q),) * 2, has_aux=True)(q)
    Xh, u = _homogeneous_images(Ps, problem)
    depth = u[..., 2:]
    proj = u[..., :2] / depth
    G = jnp.einsum("vnb,vabp->vnap", Xh, dPs)
    weight = problem.w[..., None]
    J = (G[..., :2, :] - proj[..., None] * G[..., 2:3, :]) * (weight / depth)[..., None]
    return (proj - problem.x) * weight, J


def pointwise_rig_residuals(q: Float[Array, " p"], problem: RigProblem) -> Float[Array, "V n 2"]:
    """The values of `rig_residuals`, with JAX's own derivatives (through every point, in
    `q` and in `problem`) instead of its structured Jacobian: a reference for that Jacobian,
    and slower in `q`."""
    Ps = problem.projections(q)
    _, u = _homogeneous_images(Ps, problem)
    return (u[..., :2] / u[..., 2:] - problem.x) * problem.w[..., None]


@jax.custom_jvp
def rig_residuals(q: Float[Array, " p"], problem: RigProblem) -> Float[Array, "V n 2"]:
    """The residuals that `calibrate_rig` minimises: the reprojection errors
    `project(P_v, X[v, k]) - x[v, k]` in pixels, times the weight `w[v, k]` (0 for padding),
    with `P_v = problem.projections(q)[v]`. The residual function for
    `optimistix.least_squares(rig_residuals, rig_solver(...), q0, problem)`.

    Its derivative in `q` (forward and reverse mode) is the chain rule through the `V`
    projection matrices (`rig_jacobian`), much cheaper than differentiating every point.
    Derivatives with respect to `problem` (the data) are not propagated: they come out as
    zero (`pointwise_rig_residuals` has them).

    **Arguments:**

    - `q`: `(p,)` the fit's parameters (`RigProblem`).
    - `problem`: a `RigProblem` (`rig_problem`).

    **Returns:** `(V, n, 2)` weighted residuals in pixels.
    """
    return pointwise_rig_residuals(q, problem)


@rig_residuals.defjvp
def _rig_residuals_jvp(primals, tangents):
    # Only derivatives in q are used (the data are constants of the fit).
    q, problem = primals
    dq, _ = tangents
    r, J = _residuals_and_jacobian(q, problem)
    return r, J @ dq


def rig_jacobian(q: Float[Array, " p"], problem: RigProblem) -> Float[Array, "K p"]:
    """The Jacobian of `rig_residuals` in `q` as a matrix `(V n 2, p)` (rows in the order of
    the flattened residuals), by the chain rule through the `V` projection matrices."""
    return _residuals_and_jacobian(q, problem)[1].reshape(-1, q.shape[0])


class _TrustRegion(optx.AbstractSearch):
    # optimistix's classical trust region (ratio cutoffs 0.01 / 0.99, factors 0.25 / 3.5)
    # with a chosen initial step size: LM damping lambda = 1 / step_size.
    inner: optx.ClassicalTrustRegion
    initial_step_size: float

    def init(self, y, f_info_struct):
        state = self.inner.init(y, f_info_struct)
        return eqx.tree_at(
            lambda s: s.step_size, state, jnp.asarray(self.initial_step_size, y.dtype)
        )

    def step(self, first_step, y, y_eval, f_info, f_eval_info, state):
        return self.inner.step(first_step, y, y_eval, f_info, f_eval_info, state)


def _quiet(**_):
    pass


class _LevenbergMarquardt(optx.AbstractGaussNewton):
    # optx.LevenbergMarquardt with an initial damping other than 1 (tolerances may be traced).
    rtol: float | Array
    atol: float | Array
    norm: Callable
    descent: optx.DampedNewtonDescent
    search: _TrustRegion
    verbose: Callable


def rig_solver(
    rtol: float | Array, atol: float | Array, initial_damping: float = 1e-3
) -> optx.AbstractLeastSquaresSolver:
    """The Levenberg-Marquardt solver of `calibrate_rig` (`rtol = atol = 1e-4` there in
    float64): damped Gauss-Newton steps from the normal equations (Cholesky), trust region
    as `optimistix.LevenbergMarquardt`, first damping `initial_damping` relative to the
    whitened `J^T J = I` of `rig_problem`'s parameters (optimistix's default is 1)."""
    return _LevenbergMarquardt(
        rtol=rtol,
        atol=atol,
        norm=optx.max_norm,
        descent=optx.DampedNewtonDescent(linear_solver=NORMAL_CHOLESKY),
        search=_TrustRegion(optx.ClassicalTrustRegion(), 1.0 / initial_damping),
        verbose=_quiet,
    )


def _weighted_normalization(points: Array, w: Array) -> Array:
    d = points.shape[-1]
    total = jnp.maximum(jnp.sum(w), 1.0)
    centroid = jnp.sum(w[:, None] * points, axis=0) / total
    spread = jnp.sum(w * jnp.linalg.norm(points - centroid[None, :], axis=-1)) / total
    s = jnp.sqrt(jnp.asarray(d, points.dtype)) / jnp.where(spread > 0, spread, 1.0)
    T = jnp.eye(d + 1, dtype=points.dtype) * s
    return T.at[:d, d].set(-s * centroid).at[d, d].set(1.0)


def _dlt_weighted(X: Array, x: Array, w: Array) -> tuple[Array, Array, Array]:
    # The normalised DLT of `dlt` on the points of weight 1 (padding has weight 0), with the
    # null vector from the eigenvectors of the 12 x 12 normal matrix A^T A (float64 and
    # Hartley normalisation keep it accurate enough for a start; much faster than the SVD
    # of A on the CPU).
    T3, T2 = _weighted_normalization(X, w), _weighted_normalization(x, w)
    Xn, xn = apply_transform(T3, X), apply_transform(T2, x)
    mean = jnp.sum(w[:, None] * Xn, axis=0) / jnp.maximum(jnp.sum(w), 1.0)
    centred = (Xn - mean[None, :]) * w[:, None]
    spread = jnp.linalg.eigvalsh(centred.T @ centred)  # ascending
    coplanar = spread[0] <= 1e-12 * spread[2]
    Xh = jnp.concatenate([Xn, jnp.ones_like(Xn[:, :1])], axis=1) * w[:, None]
    zero = jnp.zeros_like(Xh)
    A = jnp.concatenate(
        [
            jnp.concatenate([Xh, zero, -xn[:, :1] * Xh], axis=1),
            jnp.concatenate([zero, Xh, -xn[:, 1:] * Xh], axis=1),
        ]
    )
    values, vectors = jnp.linalg.eigh(A.T @ A)  # ascending
    degenerate = values[1] <= 1e3 * jnp.finfo(A.dtype).eps * values[11]
    P = jnp.linalg.solve(T2, vectors[:, 0].reshape(3, 4) @ T3)
    depth = jnp.concatenate([X, jnp.ones_like(X[:, :1])], axis=1) @ P[2]
    P = jnp.where(jnp.sum(w * jnp.sign(depth)) < 0, -P, P) / jnp.linalg.norm(P)
    return P, coplanar, degenerate


def _whitening(J: Array, floor: float) -> tuple[Array, Array]:
    # W with (J W)^T (J W) = I up to directions of relative singular value < floor (those
    # are scaled by 1 / (floor s_max)), and the singular values s of J D, D the column
    # scaling: from the eigenvectors of the small matrix (J D)^T (J D), not an SVD of J.
    scale = jnp.linalg.norm(J, axis=0)
    D = 1.0 / jnp.where(scale > 0, scale, 1.0)
    JD = J * D[None, :]
    values, vectors = jnp.linalg.eigh(JD.T @ JD)
    s = jnp.sqrt(jnp.maximum(values, 0.0))
    s = jnp.maximum(s, floor * s[-1])
    return D[:, None] * vectors / s[None, :], s


def _initial_vector(Ps: Array, gammas: Array, general: bool) -> tuple[Array, Array]:
    # Per-view DLT matrices -> K, R, t; R0 from the first view, the axis from the relative
    # rotations, t0 from the mean translation (axis through the object origin). Also
    # whether any view pair gave an axis.
    Ks, Rs, ts = jax.vmap(_decompose)(Ps)
    K = jnp.median(Ks, axis=0)
    # the relative rotation turns by the stage-angle difference wrapped to (-pi, pi];
    # near a half turn its axis direction is ambiguous, so such views are not used
    dg = (gammas[1:] - gammas[0] + jnp.pi) % (2 * jnp.pi) - jnp.pi
    w = jax.vmap(_vector_from_rotation)(Rs[1:] @ Rs[0].T)
    norm = jnp.linalg.norm(w, axis=-1)
    usable = (jnp.abs(dg) > 1e-3) & (jnp.abs(dg) < jnp.pi - 0.3) & (norm > 1e-3)
    weight = jnp.where(usable, jnp.sign(dg) / jnp.where(usable, norm, 1.0), 0.0)
    a_src = jnp.sum(weight[:, None] * w, axis=0)
    a_src = a_src / jnp.maximum(jnp.linalg.norm(a_src), jnp.finfo(a_src.dtype).tiny)
    # R_0 = R0 Ra(gamma_0), a = R0^T a_src: solve with a from the first estimate of R0
    R0 = Rs[0]
    for _ in range(3):
        R0 = Rs[0] @ rotation_from_vector(gammas[0] * (R0.T @ a_src)).T
    a = R0.T @ a_src
    alpha = jnp.arcsin(jnp.clip(-a[1], -1.0, 1.0))
    beta = jnp.arctan2(a[0], a[2])
    if general:
        f, aspect, skew = K[0, 0], K[1, 1] / K[0, 0], K[0, 1]
    else:
        f, aspect, skew = 0.5 * (K[0, 0] + K[1, 1]), jnp.ones_like(K[0, 0]), jnp.zeros_like(K[0, 0])
    scalars = lambda *v: jnp.stack(v)  # noqa: E731
    vector = jnp.concatenate(
        [
            scalars(f, K[0, 2], K[1, 2]),
            _vector_from_rotation(R0),
            jnp.mean(ts, axis=0),
            scalars(alpha, beta),
            jnp.zeros(2, K.dtype),
            scalars(aspect, skew),
        ]
    )
    return vector, jnp.any(usable)


def _setup(X, x, w, gammas, rig0, free, general):
    # The whitened problem at the start (DLT start without rig0), its zero parameters, the
    # embedding of the free parameters and the start's failure flags.
    n_views = gammas.shape[0]
    if rig0 is None:
        Ps, coplanar, degenerate = jax.vmap(_dlt_weighted)(X, x, w)
        rig0, axis_found = _initial_vector(Ps, gammas, general)
        flags = (coplanar, degenerate, axis_found)
    else:
        flags = None
    start = jnp.concatenate([rig0, jnp.zeros(n_views - 1, rig0.dtype)])
    embed = jnp.eye(start.shape[0], dtype=start.dtype)[:, np.asarray(free)]
    q0 = jnp.zeros(embed.shape[1], start.dtype)
    # Whiten the Jacobian at the start, J0 = U diag(s) V^T: with parameters q, theta =
    # theta0 + V diag(1/s) q, the Jacobian is orthonormal at the start (one unit of q moves
    # the residuals by one pixel), so Levenberg-Marquardt takes Gauss-Newton steps at once
    # even along the nearly degenerate directions of a rig (focal length against distance,
    # principal point against pose). Directions with s < 1e-7 s_max (of the column-scaled
    # Jacobian) stay scaled by 1e7 / s_max (truly degenerate: a gauge).
    problem = RigProblem(X, x, w, gammas, start, embed)
    W, _ = _whitening(rig_jacobian(q0, problem), 1e-7)
    problem = eqx.tree_at(lambda p: p.transform, problem, embed @ W)
    return problem, q0, embed, flags


@eqx.filter_jit
def _calibrate(X, x, w, gammas, flat, view, marker, rig0, free, general, tols, max_steps):
    # The whole fit in one compiled call: start, whitening, LM solve, covariance and
    # summaries. Returns the RigCalibration and the start's failure flags (or None).
    rtol, atol, max_rms = tols[0], tols[1], tols[2]
    n_views = gammas.shape[0]
    problem, q0, embed, flags = _setup(X, x, w, gammas, rig0, free, general)
    start = problem.start
    sol = optx.least_squares(
        rig_residuals, rig_solver(rtol, atol), q0, problem, max_steps=max_steps, throw=False
    )
    q = sol.value
    # the residuals and Jacobian at the solution from the solver's last accepted step
    # (optimistix's Gauss-Newton state; the Jacobian operator holds the structured J)
    residuals = sol.state.f_info.residual
    J = sol.state.f_info.jac.as_matrix()
    # Gauss-Newton covariance (J^T J)^-1 sigma^2 in physical units, from the eigenvectors
    # of the whitened normal matrix (near the identity; gauge directions left out)
    values, vectors = jnp.linalg.eigh(J.T @ J)
    inv_s2 = jnp.where(values > 1e-14 * values[-1], 1.0 / jnp.where(values > 0, values, 1.0), 0.0)
    n_obs = flat.shape[0]
    dof = jnp.maximum(2 * n_obs - q.shape[0], 1)
    residuals = residuals.reshape(-1, 2)[flat]
    sigma2 = jnp.sum(residuals**2) / dof
    transform = problem.transform
    covariance = transform @ ((vectors * inv_s2[None, :]) @ vectors.T) @ transform.T * sigma2
    std = jnp.sqrt(jnp.maximum(jnp.diag(covariance), 0.0))
    full = start + transform @ q
    rig = _rig_from_vector(full[:_N_RIG])
    offsets = jnp.concatenate([jnp.zeros(1, full.dtype), full[_N_RIG:]])
    errors2 = jnp.sum(residuals**2, axis=-1)
    counts = jnp.zeros(n_views, errors2.dtype).at[view].add(1.0)
    view_sum = jnp.zeros(n_views, errors2.dtype).at[view].add(errors2)
    view_rms = jnp.sqrt(view_sum / jnp.maximum(counts, 1.0))
    rms = jnp.sqrt(jnp.mean(errors2))
    projections = jax.vmap(rig.projection)(gammas + offsets)
    success = (
        (sol.result == optx.RESULTS.successful)
        & jnp.all(jnp.isfinite(residuals))
        & jnp.all(jnp.isfinite(projections))
        & (rms <= max_rms)
    )
    fit = RigCalibration(
        rig=rig,
        angle_offsets=offsets,
        projections=projections,
        rig_std=_rig_from_vector(std[:_N_RIG]),
        angle_offsets_std=jnp.concatenate([jnp.zeros(1, std.dtype), std[_N_RIG:]]),
        covariance=embed.T @ covariance @ embed,
        residuals=residuals,
        view=view,
        marker=marker,
        view_rms=view_rms,
        rms=rms,
        result=sol.result,
        steps=sol.stats["num_steps"],
        success=success,
    )
    return fit, flags


class MarkerDetection(eqx.Module):
    """How `calibrate_rig` finds the markers in images: `detect_markers`, then
    `match_markers` through the nominal rig's projection of each view (3 rounds, the later
    ones with the view's own DLT estimate), then a robust per-view `refine_projection`
    whose inliers enter the joint fit.

    **Fields:**

    - `polarity`: `"dark"` (balls) or `"bright"` (holes).
    - `min_area`, `max_area`: marker area limits in pixels; default from `marker_radius`
      (0.3x to 1.5x the expected image radius `r f / |t0_z|` of the nominal rig), else 4
      and 2000.
    - `marker_radius`: marker radius in object units (mm), or `None`.
    - `max_distance`: matching gate in pixels.
    - `loss`, `loss_scale`: loss of the per-view fit; matches farther than 3 `loss_scale`
      pixels from it are left out of the joint fit.
    - `max_rms`: a per-view fit above this inlier RMS (pixels) is not a success.
    """

    polarity: str = eqx.field(static=True, default="dark")
    min_area: float | None = eqx.field(static=True, default=None)
    max_area: float | None = eqx.field(static=True, default=None)
    marker_radius: float | None = eqx.field(static=True, default=None)
    max_distance: float = eqx.field(static=True, default=25.0)
    loss: str = eqx.field(static=True, default="huber")
    loss_scale: float = eqx.field(static=True, default=0.5)
    max_rms: float = eqx.field(static=True, default=1.0)

    def areas(self, rig0: StageRig) -> tuple[float, float]:
        """`(min_area, max_area)` in pixels for the nominal rig `rig0`."""
        low, high = 4.0, 2000.0
        if self.marker_radius is not None:
            r_px = float(self.marker_radius) * float(rig0.f) / abs(float(rig0.translation[2]))
            low, high = max(4.0, np.pi * (0.3 * r_px) ** 2), np.pi * (1.5 * r_px) ** 2
        low = low if self.min_area is None else float(self.min_area)
        high = high if self.max_area is None else float(self.max_area)
        return low, high


def _is_image(view) -> bool:
    a = np.asarray(view)
    return a.ndim == 3 or (a.ndim == 2 and a.shape[1] != 2)


def _markers_from_views(images, gammas, target, rig0, detection):
    # Detection and matching in the images, per-view robust fits; the inliers per view.
    from ._dlt import dlt
    from ._refine import refine_projection
    from ._target import markers_from_images

    if rig0 is None:
        raise ValueError("rig0: matching the markers of images needs a nominal rig (got None)")
    images = [np.asarray(im) for im in images]
    for i, im in enumerate(images):
        if im.ndim == 3:
            images[i] = im[..., :3].mean(axis=-1) if im.shape[-1] >= 3 else im[..., 0]
    nominal = np.asarray(jax.vmap(rig0.projection)(jnp.asarray(gammas)))
    min_area, max_area = detection.areas(rig0)
    sets, ids = markers_from_images(
        images,
        target,
        list(nominal),
        max_distance=detection.max_distance,
        polarity=detection.polarity,
        min_area=min_area,
        max_area=max_area,
    )
    fits = []
    for i, (x, idx) in enumerate(zip(sets, ids, strict=True)):
        if len(idx) < 6:
            raise ValueError(f"images[{i}]: only {len(idx)} markers matched (need 6)")
        fit = refine_projection(
            dlt(target[idx], x),
            target[idx],
            x,
            detection.loss,
            loss_scale=detection.loss_scale,
            max_rms=detection.max_rms,
        )
        keep = np.asarray(fit.inliers)
        sets[i], ids[i] = x[keep], idx[keep]
        fits.append(fit)
    return sets, ids, tuple(fits)


def _rig_problem(views, gammas, target, rig0, marker_ids, free_mask, general):
    # Checked inputs (NumPy, no device work) -> the arguments of `_calibrate` but rig0,
    # free, general.
    target = np.asarray(target, dtype=np.float64)
    if target.ndim != 2 or target.shape[1] != 3:
        raise ValueError(f"target: expected shape (N, 3), got {target.shape}")
    if not np.all(np.isfinite(target)):
        raise ValueError("target: must be finite (got NaN or inf)")
    gammas = np.asarray(gammas, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(gammas)):
        raise ValueError("gammas: must be finite (got NaN or inf)")
    n_views = gammas.shape[0]
    if len(views) != n_views:
        raise ValueError(
            f"marker_sets, gammas: expected one marker set per angle, got {len(views)} "
            f"and {n_views}"
        )
    if n_views < 2:
        raise ValueError(f"gammas: need at least 2 views, got {n_views}")
    if marker_ids is not None and len(marker_ids) != n_views:
        raise ValueError(f"marker_ids: expected {n_views} index arrays, got {len(marker_ids)}")
    xs, idss = [], []
    for i, pts in enumerate(views):
        pts = np.asarray(pts, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"marker_sets[{i}]: expected shape (n, 2), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError(f"marker_sets[{i}]: must be finite (got NaN or inf)")
        if marker_ids is None:
            ids = np.arange(target.shape[0])
            if len(pts) != target.shape[0]:
                raise ValueError(
                    f"marker_sets[{i}]: without marker_ids every view must list all "
                    f"{target.shape[0]} markers, got {len(pts)}"
                )
        else:
            ids = np.asarray(marker_ids[i], dtype=np.int64).reshape(-1)
            if ids.shape[0] != pts.shape[0]:
                raise ValueError(
                    f"marker_ids[{i}]: expected {pts.shape[0]} indices, got {ids.shape[0]}"
                )
            if ids.size and (ids.min() < 0 or ids.max() >= target.shape[0]):
                raise ValueError(f"marker_ids[{i}]: indices must lie in [0, {target.shape[0]})")
        if rig0 is None and len(pts) < 6:
            raise ValueError(
                f"marker_sets[{i}]: {len(pts)} markers; without rig0 every view needs >= 6"
            )
        xs.append(pts)
        idss.append(ids)
    if rig0 is None:
        dg = np.abs((gammas[1:] - gammas[0] + np.pi) % (2 * np.pi) - np.pi)
        if not np.any((dg > 1e-3) & (dg < np.pi - 0.3)):
            raise ValueError("gammas: need at least two views at different stage angles")
    # pad the views to one size (weight 0), so that one compiled call serves them all
    n = max(len(v) for v in xs)
    dtype = np.dtype(jnp.result_type(float))
    X = np.zeros((n_views, n, 3), dtype)
    x = np.zeros((n_views, n, 2), dtype)
    w = np.zeros((n_views, n), dtype)
    for i, (pts, ids) in enumerate(zip(xs, idss, strict=True)):
        X[i, : len(ids)], x[i, : len(ids)], w[i, : len(ids)] = target[ids], pts, 1.0
    counts = np.array([len(v) for v in xs])
    view = np.repeat(np.arange(n_views), counts)
    flat = view * n + np.concatenate([np.arange(c) for c in counts])
    marker = np.concatenate(idss)
    free = np.ones(_N_RIG + n_views - 1, dtype=bool)
    for part, on in zip((_AXIS, _OFFSET, _SHAPE), free_mask[:3], strict=True):
        free[part] = on
    if not free_mask[3]:
        free[_N_RIG:] = False
    start = None if rig0 is None else _rig_to_vector(rig0).astype(dtype)
    return X, x, w, gammas.astype(dtype), flat, view, marker, start, tuple(free.tolist())


def _checked_inputs(views, gammas, target, rig0, marker_ids, intrinsics, fits, detection):
    # calibrate_rig's inputs (marker sets, or images: detected and matched) -> the checked
    # arrays of `_rig_problem`, whether the intrinsics are general, and the per-view fits
    # of images (or None).
    if intrinsics not in ("square", "general"):
        raise ValueError(f"intrinsics: expected 'square' or 'general', got {intrinsics!r}")
    view_fits = None
    if len(views) and all(_is_image(v) for v in views):
        detection = MarkerDetection() if detection is None else detection
        views, marker_ids, view_fits = _markers_from_views(
            views,
            np.asarray(gammas, np.float64).reshape(-1),
            np.asarray(target, np.float64),
            rig0,
            detection,
        )
    general = intrinsics == "general"
    fit_axis, fit_axis_offset, fit_angle_offsets = fits
    free_mask = (fit_axis, fit_axis_offset, general, fit_angle_offsets)
    checked = _rig_problem(views, gammas, target, rig0, marker_ids, free_mask, general)
    return checked, general, view_fits


def _check_start(flags) -> None:
    # The failure flags of the DLT start (None with rig0) as errors.
    if flags is None:
        return
    coplanar, degenerate, axis_found = (np.asarray(f) for f in flags)
    for i in np.nonzero(coplanar)[0]:
        raise ValueError(
            f"marker_sets[{i}]: the 3D points are coplanar (or collinear); the DLT start "
            "needs non-coplanar points"
        )
    for i in np.nonzero(degenerate)[0]:
        raise ValueError(
            f"marker_sets[{i}]: degenerate configuration, the DLT system has more than one solution"
        )
    if not axis_found:
        raise ValueError("gammas: need at least two views at different stage angles")


_setup_jit = eqx.filter_jit(_setup)


def rig_problem(
    views: Sequence[Shaped[ArrayLike, "..."]],
    gammas: Float[ArrayLike, " V"],
    target: Float[ArrayLike, "N 3"],
    rig0: StageRig | None = None,
    *,
    marker_ids: Sequence[Int[ArrayLike, " _"]] | None = None,
    intrinsics: Literal["square", "general"] = "square",
    fit_axis: bool = True,
    fit_axis_offset: bool = True,
    fit_angle_offsets: bool = True,
    detection: MarkerDetection | None = None,
) -> tuple[RigProblem, Float[Array, " p"]]:
    """The least-squares problem that `calibrate_rig` solves, at its start, for one's own
    solver: minimise `rig_residuals(q, problem)` over `q` from `q0`, e.g.
    `optimistix.least_squares(rig_residuals, rig_solver(1e-4, 1e-4), q0, problem)`, then
    read the fit with `problem.rig(q)` and `problem.angle_offsets(q)`.

    The arguments are `calibrate_rig`'s (same checks, same start: `rig0`, or the per-view
    DLT estimates without it). The parameters `q` are the free ones, whitened at the start
    (the Jacobian there is orthonormal: one unit of `q` moves the residuals by about one
    pixel), so `q0 = 0`.

    **Returns:** `(problem, q0)`: a `RigProblem` and `(p,)` zeros.
    """
    (X, x, w, g, _, _, _, start, free), general, _ = _checked_inputs(
        views,
        gammas,
        target,
        rig0,
        marker_ids,
        intrinsics,
        (fit_axis, fit_axis_offset, fit_angle_offsets),
        detection,
    )
    problem, q0, _, flags = _setup_jit(X, x, w, g, start, free, general)
    _check_start(flags)
    return problem, q0


def calibrate_rig(
    views: Sequence[Shaped[ArrayLike, "..."]],
    gammas: Float[ArrayLike, " V"],
    target: Float[ArrayLike, "N 3"],
    rig0: StageRig | None = None,
    *,
    marker_ids: Sequence[Int[ArrayLike, " _"]] | None = None,
    intrinsics: Literal["square", "general"] = "square",
    fit_axis: bool = True,
    fit_axis_offset: bool = True,
    fit_angle_offsets: bool = True,
    detection: MarkerDetection | None = None,
    max_rms: float = 1.0,
    rtol: float | None = None,
    atol: float | None = None,
    max_steps: int = 256,
) -> RigCalibration:
    """Fit one `StageRig` to the markers of all views jointly (bundle adjustment of the rig
    parameters with the target known), so that every P_i follows from its stage angle.

    Levenberg-Marquardt (`optimistix.least_squares`) minimises the reprojection error of all
    views; the parameters are the intrinsics (`f, u0, v0`, or with `intrinsics="general"`
    also `aspect = fy / fx` and `skew`: a tilted detector, see `StageRig`), the
    stage-to-source pose, the stage axis direction and position and one angle offset per
    view (the first fixed to 0). Uncertainties come from the Gauss-Newton normal matrix,
    `cov = (J^T J)^-1 sigma^2`. Without `rig0` the start comes from per-view DLT estimates
    (needs a non-coplanar target with >= 6 markers seen per view). Everything after the
    input checks (start, fit, covariance) is one compiled call; new data of the same
    shapes and settings do not recompile.

    **Arguments:**

    - `views`: per view, the `(n_i, 2)` pixels of the markers it sees; or the image of
      the view (2-D, or 3-D colour), all views alike: then the markers are detected and
      matched as set by `detection` (`rig0` gives the nominal projections for matching and
      the start).
    - `gammas`: `(V,)` nominal stage angles of the views, radians.
    - `target`: `(N, 3)` 3D marker positions (object frame).
    - `rig0`: starting rig (optional for marker sets; needed with images). Fixed
      parameters keep its values (`aspect`, `skew` with square intrinsics).
    - `marker_ids`: per view, `(n_i,)` index into `target` of each pixel; default: view i
      sees all `N` markers in order (`n_i = N`). Not used with images.
    - `intrinsics`: `"square"` (square pixels, no skew) or `"general"` (upper-triangular
      `K`: `f, aspect, skew, u0, v0`).
    - `fit_axis`, `fit_axis_offset`, `fit_angle_offsets`: free the axis direction, its
      position and the per-view angle offsets (else they stay at `rig0`'s values / zero).
    - `detection`: a `MarkerDetection` for images (default `MarkerDetection()`).
    - `max_rms`: fits with a larger RMS error (pixels) are not a success.
    - `rtol`, `atol`, `max_steps`: solver settings. Defaults 1e-4 in float64 (1e-3 in
      float32): the fit stops at the first accepted step that moves every whitened
      parameter (one unit moves the residuals by about one pixel) and every residual by
      less than `atol + rtol |value|`. That matches scipy's default `ftol = 1e-8` (a
      relative cost decrease of 1e-8 is a step of about 1e-4 px-units at this cost), leaves
      the parameters within about 1e-3 of their standard errors and the RMS error converged
      to far below 1e-9 px (it is quadratic in the step). Values below about 1e-7 only add
      steps that the trust-region test cannot judge (their predicted cost decrease is
      below the rounding noise of the cost).

    **Returns:** a `RigCalibration` (with `view_fits` for images).
    """
    (X, x, w, g, flat, view, marker, start, free), general, view_fits = _checked_inputs(
        views,
        gammas,
        target,
        rig0,
        marker_ids,
        intrinsics,
        (fit_axis, fit_axis_offset, fit_angle_offsets),
        detection,
    )
    double = x.dtype == np.float64
    tol = 1e-4 if double else 1e-3
    tols = np.array(
        [tol if rtol is None else rtol, tol if atol is None else atol, max_rms], x.dtype
    )
    fit, flags = _calibrate(X, x, w, g, flat, view, marker, start, free, general, tols, max_steps)
    _check_start(flags)
    if view_fits is not None:
        fit = eqx.tree_at(lambda f: f.view_fits, fit, view_fits, is_leaf=lambda v: v is None)
    return fit
