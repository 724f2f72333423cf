"""Homogeneous coordinates and central projection."""

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float


def homogeneous(x: Float[ArrayLike, "*batch n"]) -> Float[Array, "*batch n+1"]:
    """Append a 1 to the last axis: `(..., n) -> (..., n + 1)`."""
    x = jnp.asarray(x)
    return jnp.concatenate([x, jnp.ones_like(x[..., :1])], axis=-1)


def dehomogenize(x: Float[ArrayLike, "*batch m"]) -> Float[Array, "*batch m-1"]:
    """Divide by the last coordinate: `(..., n + 1) -> (..., n)`.

    Points at infinity (last coordinate 0) map to `inf` components, not NaN, with the sign
    of the finite coordinates.
    """
    x = jnp.asarray(x)
    w = x[..., -1:]
    safe = jnp.where(w == 0, 1, w)
    finite = x[..., :-1] / safe
    at_infinity = jnp.where(x[..., :-1] == 0, 0.0, jnp.sign(x[..., :-1]) * jnp.inf)
    return jnp.where(w == 0, at_infinity, finite)


def project(
    P: Float[ArrayLike, "3 4"], X: Float[ArrayLike, "*batch 3"]
) -> Float[Array, "*batch 2"]:
    """Project 3D points with a projection matrix, `x ~ P [X; 1]`.

    **Arguments:**

    - `P`: projection matrix `(3, 4)`.
    - `X`: 3D points `(..., 3)`.

    **Returns:** pixel points `(..., 2)` as `(x, y)` = (column, row).
    """
    P = jnp.asarray(P)
    X = jnp.asarray(X)
    return dehomogenize(jnp.einsum("ij,...j->...i", P, homogeneous(X)))


def safe_norm(v: Float[ArrayLike, "*batch n"]) -> Float[Array, "*batch"]:
    """Euclidean norm over the last axis with a finite gradient at 0 (the double-`where`
    trick) and `inf` for non-finite input.
    """
    v = jnp.asarray(v)
    n2 = jnp.sum(v**2, axis=-1)
    finite = jnp.isfinite(n2)
    positive = finite & (n2 > 0)
    norm = jnp.sqrt(jnp.where(positive, n2, 1.0))
    return jnp.where(positive, norm, jnp.where(finite, 0.0, jnp.inf))
