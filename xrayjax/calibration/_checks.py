"""Input checks of the calibration functions.

Outside `jax.jit` a failed check raises `ValueError` at once, naming the argument; inside
`jit` the same message becomes an `equinox.error_if` run-time error.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike


def fail_if(x: Array, predicate: ArrayLike, message: str) -> Array:
    """`x` unchanged, or an error with `message` where `predicate` is true."""
    if isinstance(predicate, jax.core.Tracer) or isinstance(x, jax.core.Tracer):
        return eqx.error_if(x, predicate, message)
    if bool(predicate):
        raise ValueError(message)
    return x


def as_float_array(x: ArrayLike, name: str, shape_tail: tuple[int, ...]) -> Array:
    """`x` as a floating JAX array whose trailing axes are `shape_tail`, checked finite."""
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    if x.shape[x.ndim - len(shape_tail) :] != shape_tail or x.ndim < len(shape_tail):
        tail = ", ".join(str(s) for s in shape_tail)
        raise ValueError(f"{name}: expected shape (..., {tail}), got {x.shape}")
    return fail_if(x, ~jnp.all(jnp.isfinite(x)), f"{name}: must be finite (got NaN or inf)")


def check_correspondences(X: ArrayLike, x: ArrayLike, minimum: int) -> tuple[Array, Array]:
    """3D points `(n, 3)` and pixels `(n, 2)` as float arrays of one dtype, `n >= minimum`."""
    X = as_float_array(X, "X", (3,))
    x = as_float_array(x, "x", (2,))
    if X.ndim != 2 or x.ndim != 2:
        raise ValueError(f"X and x: expected (n, 3) and (n, 2), got {X.shape} and {x.shape}")
    if X.shape[0] != x.shape[0]:
        raise ValueError(
            f"X and x: expected the same number of points, got {X.shape[0]} and {x.shape[0]}"
        )
    if X.shape[0] < minimum:
        raise ValueError(f"X, x: need at least {minimum} correspondences, got {X.shape[0]}")
    dtype = X.dtype if X.dtype == x.dtype else jnp.result_type(float)
    return X.astype(dtype), x.astype(dtype)
