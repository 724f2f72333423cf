"""False-alarm elimination across views with the epipolar (d0, eq. 5) and trifocal
(d1, eq. 6) constraints.

A real object seen in several views projects to corresponding points: the centre of its
detection in view j lies on the epipolar line of its centre in view i (d0 small), and the
centre in view k lies where the trifocal tensor transfers the pair (i, j) (d1 small). A
false alarm rarely has such partners. Detections of V views are padded to N per view and
flagged by `valid`; every function is jitted once per (V, N).
"""

import itertools
from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from xrayjax import geometry as xg


class Consistency(eqx.Module):
    """Which detections have partners in other views.

    - `epipolar`: `(V, N)` the detection has a partner in some other view with d0 < eps0
      (in both directions).
    - `trifocal`: `(V, N)` the detection is part of a triple of three views, pairwise
      epipolar-consistent, whose third member lies within eps1 of the transfer of the other
      two (d1 of eq. 6); all False when V < 3.
    - `keep`: `(V, N)` the detections that survive: `trifocal` when V >= 3, `epipolar`
      when V == 2, `valid` when V == 1.
    """

    epipolar: Bool[Array, "v n"]
    trifocal: Bool[Array, "v n"]
    keep: Bool[Array, "v n"]


def pairwise_epipolar_distances(
    P_i: Float[ArrayLike, "3 4"],
    P_j: Float[ArrayLike, "3 4"],
    xs_i: Float[ArrayLike, "ni 2"],
    xs_j: Float[ArrayLike, "nj 2"],
) -> Float[Array, "ni nj"]:
    """The d0 table of `multiview_consistency` for views i and j: `D[a, b]` is the larger of
    the two one-sided epipolar distances (eq. 5) between `xs_i[a]` and `xs_j[b]`, from
    `xs_j[b]` to the epipolar line of `xs_i[a]` and back. Jittable and differentiable.

    **Arguments:**

    - `P_i`, `P_j`: `(3, 4)` projection matrices of the two views.
    - `xs_i`: `(Ni, 2)` detection centres in view i; `xs_j`: `(Nj, 2)` in view j (pixels).

    **Returns:** `(Ni, Nj)` distances in pixels.
    """
    F = xg.fundamental_from_projections(P_i, P_j)
    forward = xg.epipolar_distance_matrix(F, xs_i, xs_j)
    backward = xg.epipolar_distance_matrix(F.T, xs_j, xs_i).T
    return jnp.maximum(forward, backward)


def triple_trifocal_distances(
    P_i: Float[ArrayLike, "3 4"],
    P_j: Float[ArrayLike, "3 4"],
    P_k: Float[ArrayLike, "3 4"],
    xs_i: Float[ArrayLike, "ni 2"],
    xs_j: Float[ArrayLike, "nj 2"],
    xs_k: Float[ArrayLike, "nk 2"],
) -> Float[Array, "ni nj nk"]:
    """The d1 table of `multiview_consistency` for views (i, j, k): `D[a, b, c]` is the
    distance (eq. 6) from `xs_k[c]` to the point that the trifocal tensor of the three views
    transfers from `(xs_i[a], xs_j[b])` (`inf` where the transfer is undefined). Jittable and
    differentiable.

    **Arguments:**

    - `P_i`, `P_j`, `P_k`: `(3, 4)` projection matrices of the three views.
    - `xs_i`, `xs_j`, `xs_k`: `(Ni, 2)`, `(Nj, 2)`, `(Nk, 2)` detection centres (pixels).

    **Returns:** `(Ni, Nj, Nk)` distances in pixels.
    """
    T = xg.trifocal_from_projections(P_i, P_j, P_k)
    return xg.trifocal_distance_tensor(T, xs_i, xs_j, xs_k)


def _scatter_any(flags: Array, index: Array, v: int) -> Array:
    """`out[i] = any(flags[p] for p with index[p] == i)`, flags `(P, N)` -> `(V, N)`."""
    return jax.ops.segment_max(flags.astype(jnp.int32), index, num_segments=v) > 0


@eqx.filter_jit
def _consistency(Ps, xs, valid, eps0, eps1, sizes, relative) -> Consistency:
    v, n = valid.shape
    sizes = jnp.where(valid, sizes, 0.0)
    safe = jnp.where(valid[..., None], xs, 0.0)
    epi = jnp.zeros((v, n), bool)
    tri = jnp.zeros((v, n), bool)
    if v >= 2:
        # Every ordered pair in one vmapped call; `lookup[i, j]` is the row of pair (i, j).
        pairs = list(itertools.permutations(range(v), 2))
        lookup = np.zeros((v, v), int)
        for p, (i, j) in enumerate(pairs):
            lookup[i, j] = p
        ii, jj = (np.array([p[m] for p in pairs]) for m in range(2))
        d0 = jax.vmap(pairwise_epipolar_distances)(
            Ps[ii], Ps[jj], safe[ii], safe[jj]
        )  # (pairs, N, N)
        tol0 = eps0 + relative * 0.5 * (sizes[ii][:, :, None] + sizes[jj][:, None, :])
        ok = (d0 < tol0) & valid[ii][:, :, None] & valid[jj][:, None, :]
        epi = _scatter_any(jnp.any(ok, axis=2), jnp.asarray(ii), v)
    if v >= 3:
        triples = list(itertools.combinations(range(v), 3))
        ti, tj, tk = (np.array([t[m] for t in triples]) for m in range(3))
        d1 = jax.vmap(triple_trifocal_distances)(
            Ps[ti], Ps[tj], Ps[tk], safe[ti], safe[tj], safe[tk]
        )
        mean3 = (
            sizes[ti][:, :, None, None] + sizes[tj][:, None, :, None] + sizes[tk][:, None, None, :]
        ) / 3
        ok3 = (
            (d1 < eps1 + relative * mean3)
            & ok[lookup[ti, tj]][:, :, :, None]
            & ok[lookup[tj, tk]][:, None, :, :]
            & ok[lookup[ti, tk]][:, :, None, :]
        )  # (triples, N, N, N)
        tri = (
            _scatter_any(jnp.any(ok3, axis=(2, 3)), jnp.asarray(ti), v)
            | _scatter_any(jnp.any(ok3, axis=(1, 3)), jnp.asarray(tj), v)
            | _scatter_any(jnp.any(ok3, axis=(1, 2)), jnp.asarray(tk), v)
        )
    if v >= 3:
        keep = tri
    elif v == 2:
        keep = epi
    else:
        keep = valid
    return Consistency(epipolar=epi, trifocal=tri, keep=keep & valid)


def _known_scalar(x, name: str) -> float | None:
    """A scalar argument's value, or None where it is traced (under jit or vmap)."""
    if jnp.ndim(x) != 0:
        raise ValueError(f"{name}: expected a scalar, got shape {jnp.shape(x)}")
    return None if isinstance(x, jax.core.Tracer) else float(x)


def multiview_consistency(
    Ps: Float[ArrayLike, "v 3 4"],
    centers: Float[ArrayLike, "v n 2"],
    valid: Bool[ArrayLike, "v n"],
    eps0: float | Float[ArrayLike, ""] = 5.0,
    eps1: float | Float[ArrayLike, ""] = 10.0,
    sizes: Float[ArrayLike, "v n"] | None = None,
    relative: float | Float[ArrayLike, ""] = 0.0,
) -> Consistency:
    """Epipolar (d0 < eps0) and trifocal (d1 < eps1) partners of every detection.

    With `sizes` (e.g. the square root of each detection box's area) and `relative` > 0 the
    tolerances grow with the detections' size: a pair is consistent when
    d0 < eps0 + relative * (mean size of the two), a triple when d1 < eps1 + relative *
    (mean size of the three). The centre of a detection box strays from the projection of
    one 3D point in proportion to the box, so large objects need the relative part.

    The triple of views (i, j, k) is the ordered one i < j < k; the tensor transfers
    (x_i, x_j) to view k. Padding entries (`valid` False) never count.

    **Arguments:**

    - `Ps`: `(V, 3, 4)` projection matrices of the views.
    - `centers`: `(V, N, 2)` detection centres (pixels; padding entries may hold anything).
    - `valid`: `(V, N)` which entries are detections.
    - `eps0`: epipolar tolerance in pixels (eq. 5); `eps1`: trifocal tolerance (eq. 6).
    - `sizes`: `(V, N)` detection sizes in pixels (default 0); `relative`: their weight.

    `eps0`, `eps1` and `relative` may be traced (e.g. `jax.vmap` over a grid of tolerances);
    they are checked only where their values are known.

    **Returns:** a `Consistency` (epipolar, trifocal, keep).
    """
    centers_in, valid_in = centers, valid
    Ps, centers = jnp.asarray(Ps), jnp.asarray(centers)
    valid = jnp.asarray(valid)
    if Ps.ndim != 3 or Ps.shape[1:] != (3, 4):
        raise ValueError(f"Ps: expected shape (V, 3, 4), got {Ps.shape}")
    v = Ps.shape[0]
    if v < 1:
        raise ValueError("Ps: expected at least one view")
    if centers.ndim != 3 or centers.shape[0] != v or centers.shape[2] != 2:
        raise ValueError(f"centers: expected shape ({v}, N, 2), got {centers.shape}")
    if valid.shape != centers.shape[:2] or valid.dtype != jnp.bool_:
        raise ValueError(
            f"valid: expected a boolean array of shape {centers.shape[:2]}, got {valid.dtype} {valid.shape}"
        )
    e0, e1, weight = (
        _known_scalar(x, name)
        for x, name in ((eps0, "eps0"), (eps1, "eps1"), (relative, "relative"))
    )
    if (e0 is not None and not e0 > 0) or (e1 is not None and not e1 > 0):
        raise ValueError(f"eps0, eps1: expected positive tolerances in pixels, got {eps0}, {eps1}")
    if weight is not None and not weight >= 0:
        raise ValueError(f"relative: expected a weight >= 0, got {relative}")
    sizes = jnp.zeros(valid.shape, Ps.dtype) if sizes is None else jnp.asarray(sizes, Ps.dtype)
    if sizes.shape != valid.shape:
        raise ValueError(
            f"sizes: expected shape {valid.shape} (views, detections), got {sizes.shape}"
        )
    centers = centers.astype(Ps.dtype)
    # NumPy on the inputs as given: concrete under jax.jit too (jnp would trace them there).
    if not any(isinstance(x, jax.core.Tracer) for x in (centers_in, valid_in)):
        c, ok = np.asarray(centers_in, float), np.asarray(valid_in)
        if not np.all(np.isfinite(np.where(ok[..., None], c, 0.0))):
            raise ValueError("centers: expected finite centres for the valid detections")
    return _consistency(
        Ps,
        centers,
        valid,
        jnp.asarray(eps0, Ps.dtype),
        jnp.asarray(eps1, Ps.dtype),
        sizes,
        jnp.asarray(relative, Ps.dtype),
    )


def pad_detections(
    centers_per_view: Sequence[ArrayLike], n: int | None = None, dtype=None
) -> tuple[Float[Array, "v n 2"], Bool[Array, "v n"]]:
    """Stack per-view detection centres `(K_v, 2)` into `(V, N, 2)` and a validity mask
    (N: the largest K_v, or `n`; a fixed `n` keeps `multiview_consistency` from recompiling)."""
    arrays = [jnp.asarray(c).reshape(-1, 2) for c in centers_per_view]
    if not arrays:
        raise ValueError("centers_per_view: expected at least one view")
    most = max(a.shape[0] for a in arrays)
    n = max(most, 1) if n is None else n
    if most > n:
        raise ValueError(f"n: a view has {most} detections, more than n = {n}")
    dtype = dtype or jnp.zeros(()).dtype
    out = jnp.zeros((len(arrays), n, 2), dtype)
    valid = jnp.zeros((len(arrays), n), bool)
    for v, a in enumerate(arrays):
        out = out.at[v, : a.shape[0]].set(a.astype(dtype))
        valid = valid.at[v, : a.shape[0]].set(True)
    return out, valid
