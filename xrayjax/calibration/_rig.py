"""A parametric rotation-stage rig whose projection matrices follow from the stage angle,
fitted jointly to the markers of many views."""

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..geometry import project
from ._checks import as_float_array
from ._dlt import _dlt_core, dlt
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


def _vector_from_rotation(R: np.ndarray) -> np.ndarray:
    # Inverse of Rodrigues' formula (NumPy, for starting values).
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    if theta < 1e-8:
        return np.zeros(3)
    if np.pi - theta < 1e-6:
        vals, vecs = np.linalg.eigh((R + R.T) / 2.0)
        return vecs[:, -1] * theta
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return axis / (2.0 * np.sin(theta)) * theta


def _rotation_numpy(w: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(w)
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    W = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * W + (1.0 - np.cos(theta)) * (W @ W)


def _decompose_numpy(P: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # P ~ K [R | t] by RQ decomposition (NumPy twin of geometry.decompose_projection, used for
    # starting values without compiling anything).
    P = P * np.sign(np.linalg.det(P[:, :3]))
    flip = np.eye(3)[::-1]
    q, r = np.linalg.qr((flip @ P[:, :3]).T)
    K, R = flip @ r.T @ flip, flip @ q.T
    D = np.diag(np.sign(np.diag(K)))
    K, R = K @ D, D @ R
    t = np.linalg.solve(K, P[:, 3])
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
    the source frame by `(R0, t0)` and is projected by `K = [[f, 0, u0], [0, f, v0], [0, 0, 1]]`:
    `P(gamma) = K [R0 Ra(gamma) | t0 + R0 (c - Ra(gamma) c)]`.

    **Fields:**

    - `f`, `u0`, `v0`: focal length and principal point, pixels (square pixels, no skew).
    - `rotation`: `(3,)` rotation vector of `R0` (object frame at gamma = 0 to source frame).
    - `translation`: `(3,)` `t0`, object units (mm).
    - `axis_angles`: `(2,)` `(alpha, beta)` with `a = Ry(beta) Rx(alpha) e_z` (zero: the
      object's z axis).
    - `axis_offset`: `(2,)` position of the axis: `c = c1 e1 + c2 e2` with `e1, e2` the
      first two columns of `Ry(beta) Rx(alpha)` (normal to `a`).
    """

    f: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    u0: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    v0: Float[Array, ""] = eqx.field(converter=jnp.asarray)
    rotation: Float[Array, " 3"] = eqx.field(converter=jnp.asarray)
    translation: Float[Array, " 3"] = eqx.field(converter=jnp.asarray)
    axis_angles: Float[Array, " 2"] = eqx.field(converter=jnp.asarray, default=(0.0, 0.0))
    axis_offset: Float[Array, " 2"] = eqx.field(converter=jnp.asarray, default=(0.0, 0.0))

    def intrinsics(self) -> Float[Array, "3 3"]:
        """`K` (pixels)."""
        zero, one = jnp.zeros_like(self.f), jnp.ones_like(self.f)
        return jnp.stack(
            [
                jnp.stack([self.f, zero, self.u0]),
                jnp.stack([zero, self.f, self.v0]),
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
      `(J^T J)^-1 sigma^2` at the solution, `sigma^2` the residual variance per coordinate.
    - `covariance`: `(p, p)` covariance of the free parameters, in the order of the fields
      (`f, u0, v0, rotation, translation, axis_angles, axis_offset, angle_offsets[1:]`,
      leaving out fixed ones).
    - `residuals`: `(K, 2)` reprojection residuals (pixels) of all observations;
      `view`, `marker`: `(K,)` their view and marker index.
    - `view_rms`: `(V,)` RMS error per view; `rms`: over all observations (pixels per point).
    - `result`, `steps`: optimistix result code and number of steps.
    - `success`: solver success, finite values and `rms <= max_rms`.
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


_FIELDS = ("f", "u0", "v0", "rotation", "translation", "axis_angles", "axis_offset")
_SIZES = (1, 1, 1, 3, 3, 2, 2)


def _rig_to_vector(rig: StageRig) -> Array:
    return jnp.concatenate([jnp.ravel(getattr(rig, k)) for k in _FIELDS])


def _rig_from_vector(v: Array) -> StageRig:
    parts, i = {}, 0
    for name, size in zip(_FIELDS, _SIZES, strict=True):
        parts[name] = v[i] if size == 1 else v[i : i + size]
        i += size
    return StageRig(**parts)


def _unpack(p: Array, args):
    start, transform, free, n_views = args[3], args[4], args[5], args[6]
    full = start + free @ (transform @ p)
    rig = _rig_from_vector(full[:13])
    offsets = jnp.concatenate([jnp.zeros(1, full.dtype), full[13 : 13 + n_views - 1]])
    return rig, offsets


def _rig_residuals(p: Float[Array, " p"], args) -> Float[Array, "K 2"]:
    X, x, view, _, _, _, _, gammas = args
    rig, offsets = _unpack(p, args)
    Ps = jax.vmap(rig.projection)(gammas + offsets)
    return jax.vmap(project)(Ps[view], X) - x


def _preconditioned(p0, args):
    # Whiten the Jacobian at the start, J0 = U diag(s) V^T: with parameters q, theta = theta0 +
    # V diag(1/s) q, the Jacobian is orthonormal at the start, so Levenberg-Marquardt takes
    # Gauss-Newton steps at once even along the nearly degenerate directions of a rig (focal
    # length against distance, principal point against translation). Directions with
    # s < 1e-9 s_max are left scaled by 1e9 / s_max (truly degenerate: a gauge).
    X, x, view, start, transform, free, n_views, gammas = args
    J0 = jax.jacfwd(_rig_residuals)(p0, args).reshape(-1, p0.shape[0])
    _, s, vt = jnp.linalg.svd(J0, full_matrices=False)
    s = jnp.maximum(s, 1e-9 * s[0])
    return (X, x, view, start, transform @ (vt.T / s[None, :]), free, n_views, gammas)


@eqx.filter_jit
def _solve(p0, args, marker, rtol, atol, max_steps, max_rms):
    args = _preconditioned(p0, args)
    X, x, view, start, transform, free, n_views, gammas = args
    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol, linear_solver=NORMAL_CHOLESKY)
    sol = optx.least_squares(_rig_residuals, solver, p0, args, max_steps=max_steps, throw=False)
    p = sol.value
    residuals = _rig_residuals(p, args)
    J = jax.jacfwd(_rig_residuals)(p, args).reshape(-1, p0.shape[0])
    # Gauss-Newton covariance (J^T J)^-1 sigma^2 from the SVD of J, in physical units.
    _, s, vt = jnp.linalg.svd(J, full_matrices=False)
    inv_s2 = jnp.where(s > 1e-12 * s[0], 1.0 / jnp.where(s > 0, s, 1.0) ** 2, 0.0)
    dof = jnp.maximum(residuals.size - p0.shape[0], 1)
    sigma2 = jnp.sum(residuals**2) / dof
    covariance = transform @ ((vt.T * inv_s2[None, :]) @ vt) @ transform.T * sigma2
    std = free @ jnp.sqrt(jnp.maximum(jnp.diag(covariance), 0.0))
    rig, offsets = _unpack(p, args)
    rig_std = _rig_from_vector(std[:13])
    offsets_std = jnp.concatenate([jnp.zeros(1, std.dtype), std[13:]])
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
    return RigCalibration(
        rig=rig,
        angle_offsets=offsets,
        projections=projections,
        rig_std=rig_std,
        angle_offsets_std=offsets_std,
        covariance=covariance,
        residuals=residuals,
        view=view,
        marker=marker,
        view_rms=view_rms,
        rms=rms,
        result=sol.result,
        steps=sol.stats["num_steps"],
        success=success,
    )


_dlt_batch = jax.jit(jax.vmap(_dlt_core))


def _initial_rig(Ps: np.ndarray, gammas: np.ndarray) -> StageRig:
    # Per-view DLT matrices -> K, R, t; R0 from the first view, the axis from the relative
    # rotations, t0 from the mean translation (axis through the object origin).
    Ks, Rs, ts = (np.stack(a) for a in zip(*(_decompose_numpy(P) for P in Ps), strict=True))
    K = np.median(Ks, axis=0)
    f = 0.5 * (K[0, 0] + K[1, 1])
    axes = []
    for i in range(1, len(Rs)):
        # the relative rotation turns by the stage-angle difference wrapped to (-pi, pi];
        # near a half turn its axis direction is ambiguous, so such views are not used
        dg = (gammas[i] - gammas[0] + np.pi) % (2 * np.pi) - np.pi
        w = _vector_from_rotation(Rs[i] @ Rs[0].T)
        if 1e-3 < abs(dg) < np.pi - 0.3 and np.linalg.norm(w) > 1e-3:
            axes.append(w / np.linalg.norm(w) * np.sign(dg))
    if not axes:
        raise ValueError("gammas: need at least two views at different stage angles")
    a_src = np.mean(axes, axis=0)
    a_src /= np.linalg.norm(a_src)
    rot0_at_gamma0 = Rs[0]
    # R_0 = R0 Ra(gamma_0), a = R0^T a_src: solve with a from the first estimate of R0.
    R0 = rot0_at_gamma0
    for _ in range(3):
        a = R0.T @ a_src
        Ra = _rotation_numpy(gammas[0] * a)
        R0 = rot0_at_gamma0 @ Ra.T
    a = R0.T @ a_src
    alpha = np.arcsin(np.clip(-a[1], -1.0, 1.0))
    beta = np.arctan2(a[0], a[2])
    return StageRig(
        f=f,
        u0=K[0, 2],
        v0=K[1, 2],
        rotation=_vector_from_rotation(R0),
        translation=np.mean(ts, axis=0),
        axis_angles=np.array([alpha, beta]),
        axis_offset=np.zeros(2),
    )


def _rig_problem(
    marker_sets, gammas, target, rig0, marker_ids, fit_axis, fit_axis_offset, fit_angle_offsets
):
    # Checked inputs -> (p0, args, marker) of the scaled least-squares problem.
    target = as_float_array(target, "target", (3,))
    if target.ndim != 2:
        raise ValueError(f"target: expected shape (N, 3), got {target.shape}")
    # optimistix's Levenberg-Marquardt needs one dtype throughout: float64 whenever x64 is on
    dtype = jnp.result_type(float)
    target = target.astype(dtype)
    gammas = as_float_array(gammas, "gammas", (len(np.atleast_1d(np.asarray(gammas))),))
    gammas = gammas.astype(dtype).reshape(-1)
    n_views = gammas.shape[0]
    if len(marker_sets) != n_views:
        raise ValueError(
            f"marker_sets, gammas: expected one marker set per angle, got {len(marker_sets)} "
            f"and {n_views}"
        )
    if n_views < 2:
        raise ValueError(f"gammas: need at least 2 views, got {n_views}")
    if marker_ids is not None and len(marker_ids) != n_views:
        raise ValueError(f"marker_ids: expected {n_views} index arrays, got {len(marker_ids)}")
    xs, Xs, views, markers = [], [], [], []
    for i, pts in enumerate(marker_sets):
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
        xs.append(pts)
        Xs.append(np.asarray(target)[ids])
        views.append(np.full(len(ids), i))
        markers.append(ids)
    x = jnp.asarray(np.concatenate(xs), dtype)
    X = jnp.asarray(np.concatenate(Xs), dtype)
    view = jnp.asarray(np.concatenate(views))
    marker = jnp.asarray(np.concatenate(markers))
    g = np.asarray(gammas, dtype=np.float64)
    if rig0 is None:
        for i in range(n_views):
            if len(xs[i]) < 6:
                raise ValueError(
                    f"marker_sets[{i}]: {len(xs[i])} markers; without rig0 every view needs >= 6"
                )
        if len({len(v) for v in xs}) == 1:  # one batched DLT for views of equal size
            Ps, coplanar, degenerate = _dlt_batch(
                jnp.asarray(np.stack(Xs), dtype), jnp.asarray(np.stack(xs), dtype)
            )
            for i in np.nonzero(np.asarray(coplanar) | np.asarray(degenerate))[0]:
                dlt(Xs[i], xs[i])  # raises the per-view error
            Ps = np.asarray(Ps)
        else:
            Ps = np.stack([np.asarray(dlt(Xs[i], xs[i])) for i in range(n_views)])
        rig0 = _initial_rig(Ps, g)
    start_rig = np.asarray(_rig_to_vector(rig0), dtype=np.float64)
    start = np.concatenate([start_rig, np.zeros(n_views - 1)])
    free_mask = np.ones(13 + n_views - 1, dtype=bool)
    if not fit_axis:
        free_mask[9:11] = False
    if not fit_axis_offset:
        free_mask[11:13] = False
    if not fit_angle_offsets:
        free_mask[13:] = False
    free = np.eye(len(free_mask))[:, free_mask]
    args = (
        X,
        x,
        view,
        jnp.asarray(start, dtype),
        jnp.eye(int(free_mask.sum()), dtype=dtype),
        jnp.asarray(free, dtype),
        n_views,
        gammas,
    )
    p0 = jnp.zeros(int(free_mask.sum()), dtype)
    return p0, args, marker


def calibrate_rig(
    marker_sets: Sequence[Float[ArrayLike, "_ 2"]],
    gammas: Float[ArrayLike, " V"],
    target: Float[ArrayLike, "N 3"],
    rig0: StageRig | None = None,
    *,
    marker_ids: Sequence[Int[ArrayLike, " _"]] | None = None,
    fit_axis: bool = True,
    fit_axis_offset: bool = True,
    fit_angle_offsets: bool = True,
    max_rms: float = 1.0,
    rtol: float | None = None,
    atol: float | None = None,
    max_steps: int = 256,
) -> RigCalibration:
    """Fit one `StageRig` to the markers of all views jointly (bundle adjustment of the rig
    parameters with the target known), so that every P_i follows from its stage angle.

    Levenberg-Marquardt (`optimistix.least_squares`) minimises the reprojection error of all
    views; the parameters are the intrinsics `f, u0, v0`, the stage-to-source pose, the stage
    axis direction and position and one angle offset per view (the first fixed to 0).
    Uncertainties come from the Gauss-Newton normal matrix, `cov = (J^T J)^-1 sigma^2`.
    Without `rig0` the start comes from per-view `dlt` estimates (needs a non-coplanar target
    with >= 6 markers seen per view).

    **Arguments:**

    - `marker_sets`: per view, `(n_i, 2)` pixels of the markers it sees.
    - `gammas`: `(V,)` nominal stage angles of the views, radians.
    - `target`: `(N, 3)` 3D marker positions (object frame).
    - `rig0`: starting rig (optional).
    - `marker_ids`: per view, `(n_i,)` index into `target` of each pixel; default: view i
      sees all `N` markers in order (`n_i = N`).
    - `fit_axis`, `fit_axis_offset`, `fit_angle_offsets`: free the axis direction, its
      position and the per-view angle offsets (else they stay at `rig0`'s values / zero).
    - `max_rms`: fits with a larger RMS error (pixels) are not a success.
    - `rtol`, `atol`, `max_steps`: solver settings (default tolerances 1e-8 in float64 on
      the whitened parameters, where one unit moves the residuals by about one pixel: the RMS
      is then converged to about 1e-14 px).

    **Returns:** a `RigCalibration`.
    """
    p0, args, marker = _rig_problem(
        marker_sets, gammas, target, rig0, marker_ids, fit_axis, fit_axis_offset, fit_angle_offsets
    )
    tol = 1e-8 if p0.dtype == jnp.float64 else 1e-5
    return _solve(
        p0,
        args,
        marker,
        tol if rtol is None else rtol,
        tol if atol is None else atol,
        max_steps,
        max_rms,
    )
