"""Three-view geometry: the trifocal tensor from three projection matrices, point transfer
and the paper's trifocal distance (eq. 6; Hartley & Zisserman ch. 15-17).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._checks import check_all_finite, check_rank_projection
from ._epipolar import _as_homogeneous, _normalised_cameras, _null_vector_and_sine, _remove_row
from ._points import safe_norm


def trifocal_from_projections(
    P_i: Float[ArrayLike, "3 4"], P_j: Float[ArrayLike, "3 4"], P_k: Float[ArrayLike, "3 4"]
) -> Float[Array, "3 3 3"]:
    """The trifocal tensor `T[a, q, r]` of views (i, j, k) from their projection matrices,
    `T_a^{qr} = (-1)^(a+1) det[~P_i^a; P_j^q; P_k^r]` (H&Z eq. 17.12), where `~P_i^a` is
    `P_i` without row a. Deterministic, valid for general (non-canonical) cameras, scaled
    to unit Frobenius norm.

    **Returns:** `T`, `(3, 3, 3)`, with the incidence `x_i^a l_j_q l_k_r T[a, q, r] = 0`.
    """
    A = check_rank_projection(jnp.asarray(P_i), "P_i")
    B = check_rank_projection(jnp.asarray(P_j), "P_j")
    C = check_rank_projection(jnp.asarray(P_k), "P_k")
    (N_i, N_j, N_k), (A, B, C) = _normalised_cameras(A, B, C)
    slices = []
    for a in range(3):
        sign = 1.0 if a % 2 == 0 else -1.0
        rest = _remove_row(A, a)
        stacks = jnp.stack(
            [
                jnp.stack([jnp.concatenate([rest, B[q : q + 1], C[r : r + 1]]) for r in range(3)])
                for q in range(3)
            ]
        )
        slices.append(sign * jnp.linalg.det(stacks))
    T = jnp.stack(slices)
    T = eqx.error_if(
        T,
        jnp.linalg.norm(T) <= 1e3 * jnp.finfo(T.dtype).eps,
        "P_i, P_j, P_k give a degenerate trifocal tensor (coincident camera centres?)",
    )
    # Back to pixels (H&Z sec. 15.1.3): points of view i transform with N_i, lines of views
    # j and k with N^T, so T_pix[a, q, r] = N_i[a', a] N_j^-1[q, q'] N_k^-1[r, r'] T[a', q', r'].
    T = jnp.einsum("xa,qy,rz,xyz->aqr", N_i, jnp.linalg.inv(N_j), jnp.linalg.inv(N_k), T)
    return T / jnp.linalg.norm(T)


def transfer_point(
    T: Float[ArrayLike, "3 3 3"],
    x_i: Float[ArrayLike, " di"],
    x_j: Float[ArrayLike, " dj"],
    *,
    check: bool = True,
) -> Float[Array, "2"]:
    """Transfer a correspondence `(x_i, x_j)` to view k with the trifocal tensor.

    Uses the line through `x_j` perpendicular to the epipolar line of `x_i` in view j
    (H&Z sec. 15.3, algorithm 15.1 step (ii)), so the transfer stays accurate for any `x_j`,
    including points on or near the epipolar line (where a fixed line would degenerate); if
    `x_j` is off the epipolar line, the result is the transfer of its orthogonal projection
    onto that line. The epipolar line is read from `x_i^a T[a]` (its columns are points on
    it), so no fundamental matrix is needed.

    When `x_i` lies on the epipole the epipolar line is undefined and the result is `inf`.
    NaN or inf in `T`, `x_i` or `x_j` is an error naming the argument (`equinox.error_if`,
    inside `jit` too). `check=False` leaves the check out, for jitted hot paths whose inputs
    were checked beforehand (its branch costs a few microseconds per call on CPU); NaN then
    gives NaN, silently.

    **Returns:** `x_k`, a pixel point `(2,)`.
    """
    T, x_i, x_j = jnp.asarray(T), jnp.asarray(x_i), jnp.asarray(x_j)
    if check:
        T, x_i, x_j = check_all_finite(T=T, x_i=x_i, x_j=x_j)
    return _transfer_point(T, x_i, x_j)


def _transfer_point(T: Array, x_i: Array, x_j: Array) -> Array:
    """`transfer_point` without the input checks."""
    xi = _as_homogeneous(x_i, "x_i")
    xj = _as_homogeneous(x_j, "x_j")
    M = jnp.einsum("a,aqr->qr", xi, T)
    l_e, sine = _null_vector_and_sine(M)  # epipolar line of x_i in view j: l_e^T M = 0
    # At the epipole M drops to rank 1 and the epipolar line is undefined.
    undefined = sine <= 1e3 * jnp.finfo(M.dtype).eps
    # Line through x_j perpendicular to l_e = (a, b, c): normal (b, -a).
    a, b = l_e[0], l_e[1]
    l_perp = jnp.stack([b * xj[2], -a * xj[2], -(b * xj[0] - a * xj[1])])
    xk = l_perp @ M
    w = xk[2]
    scale = jnp.max(jnp.abs(xk))
    bad = (jnp.abs(w) <= 64 * jnp.finfo(xk.dtype).eps * scale) | (scale == 0) | undefined
    w_safe = jnp.where(bad, 1.0, w)
    return jnp.where(bad, jnp.inf, xk[:2] / w_safe)


def trifocal_distance(
    T: Float[ArrayLike, "3 3 3"],
    x_i: Float[ArrayLike, "2"],
    x_j: Float[ArrayLike, "2"],
    x_k: Float[ArrayLike, "2"],
    *,
    check: bool = True,
) -> Float[Array, ""]:
    """The paper's eq. 6: the distance in pixels between `x_k` and the point transferred from
    `(x_i, x_j)` by the trifocal tensor. `inf` where the transfer is undefined; NaN or inf
    in the inputs is an error naming the argument (`check=False` leaves the check out, as in
    `transfer_point`).
    """
    T, x_i, x_j, x_k = (jnp.asarray(a) for a in (T, x_i, x_j, x_k))
    if check:
        T, x_i, x_j, x_k = check_all_finite(T=T, x_i=x_i, x_j=x_j, x_k=x_k)
    return safe_norm(x_k - _transfer_point(T, x_i, x_j))


def trifocal_distance_tensor(
    T: Float[ArrayLike, "3 3 3"],
    xs_i: Float[ArrayLike, "n 2"],
    xs_j: Float[ArrayLike, "m 2"],
    xs_k: Float[ArrayLike, "l 2"],
    *,
    check: bool = True,
) -> Float[Array, "n m l"]:
    """`trifocal_distance` (eq. 6) for all triples: `D[a, b, c]` is the distance from `xs_k[c]`
    to the transfer of `(xs_i[a], xs_j[b])`. The `n * m` transfers are computed once. NaN or
    inf in `T` or the points is an error naming the argument (inside `jit` too); the check
    costs one pass over the inputs and one branch, small beside the `n * m * l` distances.
    `check=False` leaves it out (inputs checked beforehand).
    """
    T, xs_i, xs_j, xs_k = (jnp.asarray(a) for a in (T, xs_i, xs_j, xs_k))
    if check:
        T, xs_i, xs_j, xs_k = check_all_finite(T=T, xs_i=xs_i, xs_j=xs_j, xs_k=xs_k)
    transfer = jax.vmap(jax.vmap(_transfer_point, in_axes=(None, None, 0)), in_axes=(None, 0, None))
    x_hat = transfer(T, xs_i, xs_j)  # (n, m, 2)
    diff = x_hat[:, :, None, :] - xs_k[None, None, :, :]
    return safe_norm(diff)
