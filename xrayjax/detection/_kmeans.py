"""k-means (k-means++ seeding, Lloyd iterations) in JAX, for the visual vocabulary."""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int, PRNGKeyArray


class KMeansResult(NamedTuple):
    """`centres` `(k, D)`, `labels` `(N,)` (index of each point's centre), `inertia`
    (sum of squared distances to the assigned centres) and `iterations` (Lloyd steps run)."""

    centres: Float[Array, "k d"]
    labels: Int[Array, " n"]
    inertia: Float[Array, ""]
    iterations: Int[Array, ""]


def squared_distances(x: Float[Array, "n d"], c: Float[Array, "k d"]) -> Float[Array, "n k"]:
    """`(N, k)` table of squared Euclidean distances, clipped at 0."""
    d = jnp.sum(x * x, axis=1)[:, None] - 2.0 * (x @ c.T) + jnp.sum(c * c, axis=1)[None, :]
    return jnp.maximum(d, 0.0)


_CHUNK = 2048


def nearest_centres(x: Float[Array, "n d"], c: Float[Array, "k d"]) -> tuple[Array, Array]:
    """Index of the nearest centre of each point and its squared distance, computed in
    chunks of rows so that memory stays `O(chunk * k)`."""
    n = x.shape[0]
    if n <= _CHUNK:
        d = squared_distances(x, c)
        labels = jnp.argmin(d, axis=1)
        return labels, jnp.take_along_axis(d, labels[:, None], axis=1)[:, 0]
    n_chunks = -(-n // _CHUNK)
    padded = jnp.zeros((n_chunks * _CHUNK, x.shape[1]), x.dtype).at[:n].set(x)

    def one(chunk):
        d = squared_distances(chunk, c)
        labels = jnp.argmin(d, axis=1)
        return labels, jnp.take_along_axis(d, labels[:, None], axis=1)[:, 0]

    labels, d = jax.lax.map(one, padded.reshape(n_chunks, _CHUNK, x.shape[1]))
    return labels.reshape(-1)[:n], d.reshape(-1)[:n]


def _kmeanspp(key: PRNGKeyArray, x: Array, k: int) -> Array:
    n = x.shape[0]
    key, sub = jax.random.split(key)
    first = jax.random.randint(sub, (), 0, n)
    centres = jnp.zeros((k, x.shape[1]), x.dtype).at[0].set(x[first])
    d2 = jnp.sum((x - x[first][None, :]) ** 2, axis=1)

    def body(i, state):
        centres, d2, key = state
        key, sub = jax.random.split(key)
        total = jnp.sum(d2)
        # D^2 sampling; if every point already coincides with a centre, pick uniformly.
        p = jnp.where(total > 0, d2 / jnp.where(total > 0, total, 1.0), jnp.full_like(d2, 1.0 / n))
        idx = jax.random.choice(sub, n, p=p)
        centres = centres.at[i].set(x[idx])
        d2 = jnp.minimum(d2, jnp.sum((x - x[idx][None, :]) ** 2, axis=1))
        return centres, d2, key

    centres, _, _ = jax.lax.fori_loop(1, k, body, (centres, d2, key))
    return centres


@functools.partial(jax.jit, static_argnames=("k", "max_iter"))
def _kmeans(key: PRNGKeyArray, x: Array, k: int, max_iter: int, tol: Array) -> KMeansResult:
    centres = _kmeanspp(key, x, k)

    def assign(c):
        labels, d = nearest_centres(x, c)
        return labels, jnp.sum(d)

    def step(state):
        centres, _, it, _ = state
        labels, _ = assign(centres)
        counts = jax.ops.segment_sum(jnp.ones(x.shape[0], x.dtype), labels, num_segments=k)
        sums = jax.ops.segment_sum(x, labels, num_segments=k)
        # An empty cluster keeps its centre.
        new = jnp.where(counts[:, None] > 0, sums / jnp.maximum(counts, 1)[:, None], centres)
        shift = jnp.max(jnp.sum((new - centres) ** 2, axis=1))
        return new, shift, it + 1, labels

    def cond(state):
        _, shift, it, _ = state
        return (it < max_iter) & (shift > tol)

    init = (centres, jnp.asarray(jnp.inf, x.dtype), jnp.asarray(0), jnp.zeros(x.shape[0], int))
    centres, _, iterations, _ = jax.lax.while_loop(cond, step, init)
    labels, inertia = assign(centres)
    return KMeansResult(centres, labels, inertia, iterations)


def kmeans(
    key: PRNGKeyArray,
    descriptors: Float[ArrayLike, "n d"],
    k: int,
    max_iter: int = 50,
    tol: float = 1e-6,
) -> KMeansResult:
    """k-means clustering: k-means++ seeding (Arthur & Vassilvitskii 2007), then Lloyd
    iterations until no centre moves more than `sqrt(tol)` or `max_iter` steps. Jitted.

    **Arguments:**

    - `key`: `jax.random` key for the seeding.
    - `descriptors`: `(N, D)` points (e.g. SIFT descriptors), `N >= k`.
    - `k`: number of clusters (static).
    - `max_iter`: most Lloyd iterations (static).
    - `tol`: stop when the largest squared centre shift is at most `tol`.

    **Returns:**

    A `KMeansResult` (centres `(k, D)`, labels `(N,)`, inertia, iterations).
    """
    x = jnp.asarray(descriptors)
    if x.ndim != 2:
        raise ValueError(f"descriptors: expected shape (N, D), got {x.shape}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    k = int(k)
    if k < 1 or k > x.shape[0]:
        raise ValueError(f"k: expected 1 <= k <= N = {x.shape[0]}, got {k}")
    if not bool(jnp.all(jnp.isfinite(x))):
        raise ValueError("descriptors: contain non-finite values")
    return _kmeans(key, x, k, int(max_iter), jnp.asarray(tol, x.dtype))
