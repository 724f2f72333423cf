"""Input checks shared by the geometry functions.

Outside `jax.jit` the checks raise `equinox.EquinoxRuntimeError` at once with the argument's
name; inside `jit` they are `equinox.error_if` run-time errors with the same message (a
`RuntimeError`; `equinox.filter_jit` shows it without XLA's traceback; set `EQX_ON_ERROR=nan`
to turn them into NaNs instead). Each costs one reduction over its argument and one branch;
under `jax.vmap` the batch is reduced first, so a vmapped check is still one branch.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array


def check_finite(x: Array, name: str) -> Array:
    """`x` unchanged, or an error naming `name` if it holds NaN or inf."""
    return eqx.error_if(x, ~jnp.all(jnp.isfinite(x)), f"{name} must be finite (got NaN or inf)")


def check_all_finite(**named: Array) -> tuple[Array, ...]:
    """The arrays unchanged, in the order given, or an error naming the first that holds NaN
    or inf; one branch for all of them (cheaper than one `check_finite` each)."""
    names, arrays = tuple(named), tuple(named.values())
    bad = jnp.stack([~jnp.all(jnp.isfinite(a)) for a in arrays])
    msgs = [f"{name} must be finite (got NaN or inf)" for name in names]
    return eqx.branched_error_if(arrays, jnp.any(bad), jnp.argmax(bad), msgs)


def _rank_deficient(P: Array) -> Array:
    """Whether the `(..., 3, 4)` matrices `P` have rank < 3 (one flag per matrix)."""
    P = jax.lax.stop_gradient(P)  # a predicate only: no derivative of the SVD is needed
    # Rank is invariant to row scaling; unit rows make the test independent of pixel units.
    norms = jnp.linalg.norm(P, axis=-1, keepdims=True)
    rows = P / jnp.where(norms > 0, norms, 1.0)
    s = jnp.linalg.svd(rows, compute_uv=False)
    return s[..., 2] <= 100 * jnp.finfo(P.dtype).eps * s[..., 0]


def check_rank_projection(P: Array, name: str) -> Array:
    """`P` unchanged, or an error if its left 3x4 block is rank-deficient (rank < 3)."""
    P = check_finite(P, name)
    return eqx.error_if(
        P, _rank_deficient(P), f"{name} must have rank 3 (got a rank-deficient projection matrix)"
    )


def check_rank_projections(Ps: Array, name: str) -> Array:
    """`Ps` `(V, 3, 4)` unchanged, or an error naming the first rank-deficient `Ps[v]`."""
    Ps = check_finite(Ps, name)
    deficient = _rank_deficient(Ps)
    msgs = [
        f"{name}[{v}] must have rank 3 (got a rank-deficient projection matrix)"
        for v in range(Ps.shape[0])
    ]
    return eqx.branched_error_if(Ps, jnp.any(deficient), jnp.argmax(deficient), msgs)
