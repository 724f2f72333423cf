"""Linear (DLT) estimation of a projection matrix, normalised as in Hartley & Zisserman."""

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ..geometry import project
from ._checks import check_correspondences, fail_if


def project_points(P: Array, X: Array) -> Array:
    """`project(P, X_i)` for every row of `X` `(n, 3)`."""
    return jax.vmap(project, in_axes=(None, 0))(P, X)


def normalizing_transform(points: Float[ArrayLike, "n d"]) -> Float[Array, "d+1 d+1"]:
    """Similarity `T` that moves the centroid of `points` to the origin and scales them to
    mean distance `sqrt(d)` from it (Hartley & Zisserman, sec. 4.4.4).

    **Arguments:**

    - `points`: `(n, d)` points.

    **Returns:** `(d + 1, d + 1)` homogeneous transform, `T @ [p; 1]` the normalised point.
    """
    points = jnp.asarray(points)
    d = points.shape[-1]
    centroid = jnp.mean(points, axis=0)
    spread = jnp.mean(jnp.linalg.norm(points - centroid[None, :], axis=-1))
    spread = jnp.where(spread > 0, spread, 1.0)
    s = jnp.sqrt(jnp.asarray(d, points.dtype)) / spread
    T = jnp.eye(d + 1, dtype=points.dtype) * s
    T = T.at[:d, d].set(-s * centroid).at[d, d].set(1.0)
    return T


def apply_transform(T: Array, points: Array) -> Array:
    return points @ T[:-1, :-1].T + T[None, :-1, -1]


@jax.jit
def _dlt_core(X: Array, x: Array) -> tuple[Array, Array, Array]:
    T3 = normalizing_transform(X)
    T2 = normalizing_transform(x)
    Xn = apply_transform(T3, X)
    xn = apply_transform(T2, x)
    centred = jnp.linalg.svd(Xn - jnp.mean(Xn, axis=0, keepdims=True), compute_uv=False)
    coplanar = centred[2] <= 1e-6 * centred[0]
    n = X.shape[0]
    Xh = jnp.concatenate([Xn, jnp.ones((n, 1), Xn.dtype)], axis=1)
    zero = jnp.zeros_like(Xh)
    rows_u = jnp.concatenate([Xh, zero, -xn[:, :1] * Xh], axis=1)
    rows_v = jnp.concatenate([zero, Xh, -xn[:, 1:] * Xh], axis=1)
    A = jnp.concatenate([rows_u, rows_v], axis=0)
    _, s, vt = jnp.linalg.svd(A, full_matrices=False)
    degenerate = s[10] <= 1e3 * jnp.finfo(A.dtype).eps * s[0]
    Pn = vt[-1].reshape(3, 4)
    P = jnp.linalg.solve(T2, Pn @ T3)
    P = P / jnp.linalg.norm(P)
    depth = jnp.concatenate([X, jnp.ones((n, 1), X.dtype)], axis=1) @ P[2]
    return jnp.where(jnp.sum(jnp.sign(depth)) < 0, -P, P), coplanar, degenerate


def dlt(X: Float[ArrayLike, "n 3"], x: Float[ArrayLike, "n 2"]) -> Float[Array, "3 4"]:
    """Normalised direct linear transform: the `P` minimising the algebraic error of
    `x_i ~ P [X_i; 1]` (Hartley & Zisserman, algorithm 7.1, with the data normalisation of
    sec. 4.4.4).

    `P` is returned with unit Frobenius norm and the sign that puts the points in front of the
    source (positive depth `P[2] @ [X; 1]` for most points).

    **Arguments:**

    - `X`: `(n, 3)` 3D marker positions, `n >= 6`, not all on one plane.
    - `x`: `(n, 2)` their pixels `(x, y)`.

    **Returns:** the projection matrix `(3, 4)`.

    Raises `ValueError` (inside `jit`: a run-time error) for fewer than 6 points, mismatched
    shapes, non-finite values, coplanar or otherwise degenerate 3D points.
    """
    X, x = check_correspondences(X, x, minimum=6)
    P, coplanar, degenerate = _dlt_core(X, x)
    P = fail_if(
        P,
        coplanar,
        "X: the 3D points are coplanar (or collinear); the DLT needs non-coplanar points",
    )
    return fail_if(
        P, degenerate, "X, x: degenerate configuration, the DLT system has more than one solution"
    )
