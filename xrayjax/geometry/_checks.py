"""Input checks shared by the geometry functions.

Outside `jax.jit` the checks raise at once with the argument's name; inside `jit` they are
`equinox.error_if` run-time errors with the same message (set `EQX_ON_ERROR=nan` to turn
them into NaNs instead).
"""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array


def check_finite(x: Array, name: str) -> Array:
    """`x` unchanged, or an error naming `name` if it holds NaN or inf."""
    return eqx.error_if(x, ~jnp.all(jnp.isfinite(x)), f"{name} must be finite (got NaN or inf)")


def check_rank_projection(P: Array, name: str) -> Array:
    """`P` unchanged, or an error if its left 3x4 block is rank-deficient (rank < 3)."""
    P = check_finite(P, name)
    # Rank is invariant to row scaling; unit rows make the test independent of pixel units.
    norms = jnp.linalg.norm(P, axis=1, keepdims=True)
    rows = P / jnp.where(norms > 0, norms, 1.0)
    s = jnp.linalg.svd(rows, compute_uv=False)
    deficient = s[2] <= 100 * jnp.finfo(P.dtype).eps * s[0]
    return eqx.error_if(
        P, deficient, f"{name} must have rank 3 (got a rank-deficient projection matrix)"
    )
