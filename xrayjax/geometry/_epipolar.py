"""Two-view geometry: the fundamental matrix from two projection matrices and epipolar
distances (the paper's eq. 5; Hartley & Zisserman ch. 9 and 11).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._checks import check_all_finite, check_finite, check_rank_projection
from ._points import safe_norm


def _as_homogeneous(x: Array, name: str) -> Array:
    if x.shape[-1] == 2:
        return jnp.concatenate([x, jnp.ones_like(x[..., :1])], axis=-1)
    if x.shape[-1] == 3:
        return x
    raise ValueError(
        f"{name} must be a pixel point (..., 2) or a homogeneous point (..., 3), got shape {x.shape}"
    )


def _image_normalisation(P: Array) -> Array:
    """A similarity `N` (3x3) with `N P` well conditioned: the principal point moves to the
    origin and the focal length to 1 (pixel coordinates of large detectors otherwise lose
    float32 precision in the determinants below).
    """
    m3 = P[2, :3]
    m3n2 = jnp.sum(m3**2)
    x0 = P[:2, :3] @ m3 / m3n2
    focal = jnp.sqrt(jnp.sum((P[:2, :3] - x0[:, None] * m3[None, :]) ** 2) / (2 * m3n2))
    zero, one = jnp.zeros_like(focal), jnp.ones_like(focal)
    return jnp.stack(
        [
            jnp.stack([1 / focal, zero, -x0[0] / focal]),
            jnp.stack([zero, 1 / focal, -x0[1] / focal]),
            jnp.stack([zero, zero, one]),
        ]
    )


def _normalised_cameras(*Ps: Array) -> tuple[list[Array], list[Array]]:
    """Image normalisations `N_v` and the normalised cameras `N_v P_v H / scale_v`.

    `H = diag(1, 1, 1, k)` is one world scaling shared by all cameras (it only rescales F and
    T), chosen so the translation columns are as large as the rotation blocks.
    """
    Ns = [_image_normalisation(P) for P in Ps]
    Qs = [N @ P for N, P in zip(Ns, Ps, strict=True)]
    ratios = jnp.stack([jnp.linalg.norm(Q[:, :3]) / jnp.linalg.norm(Q[:, 3]) for Q in Qs])
    k = jnp.where(jnp.all(jnp.isfinite(ratios)), jnp.exp(jnp.mean(jnp.log(ratios))), 1.0)
    Qs = [Q.at[:, 3].multiply(k) for Q in Qs]
    return Ns, [Q / jnp.linalg.norm(Q) for Q in Qs]


def _remove_row(A: Array, i: int) -> Array:
    return jnp.concatenate([A[:i], A[i + 1 :]], axis=0)


def fundamental_from_projections(
    P_i: Float[ArrayLike, "3 4"], P_j: Float[ArrayLike, "3 4"]
) -> Float[Array, "3 3"]:
    """The fundamental matrix of two views from their projection matrices.

    Computed from 4x4 determinants of the rows of `P_i` and `P_j` (H&Z eq. 17.3), so it needs
    no pseudo-inverse and is exact for any pair of finite cameras. It satisfies
    `x_j^T F x_i = 0` for corresponding points and has unit Frobenius norm, with the sign
    fixed so that its largest-magnitude entry is positive.

    Rank-deficient projection matrices and coincident camera centres (for which no epipolar
    geometry exists) raise an error.

    **Arguments:**

    - `P_i`, `P_j`: projection matrices `(3, 4)` of views i and j.

    **Returns:** `F`, `(3, 3)`.
    """
    P_i = check_rank_projection(jnp.asarray(P_i), "P_i")
    P_j = check_rank_projection(jnp.asarray(P_j), "P_j")
    (N_i, N_j), (A, B) = _normalised_cameras(P_i, P_j)
    rows = []
    for q in range(3):  # row of F <-> row removed from B (view j)
        row = []
        for p in range(3):  # column of F <-> row removed from A (view i)
            sign = 1.0 if (p + q) % 2 == 0 else -1.0
            row.append(
                sign * jnp.linalg.det(jnp.concatenate([_remove_row(A, p), _remove_row(B, q)]))
            )
        rows.append(jnp.stack(row))
    F = N_j.T @ jnp.stack(rows) @ N_i  # back to pixels: x_j^T F x_i = (N_j x_j)^T F_n (N_i x_i)
    norm = jnp.linalg.norm(jnp.stack(rows))
    F = eqx.error_if(
        F,
        norm <= 1e3 * jnp.finfo(F.dtype).eps,
        "P_i and P_j have coincident camera centres: there is no epipolar geometry",
    )
    norm = jnp.linalg.norm(F)
    F = F / norm
    flat = F.reshape(-1)
    return F * jnp.sign(flat[jnp.argmax(jnp.abs(flat))])


def _null_vector_rank2(M: Float[Array, "3 3"]) -> Float[Array, "3"]:
    """A vector orthogonal to the columns of a rank-2 matrix (`v^T M = 0`): the largest of
    the three cross products of its columns.
    """
    return _null_vector_and_sine(M)[0]


def _null_vector_and_sine(M: Float[Array, "3 3"]) -> tuple[Float[Array, "3"], Float[Array, ""]]:
    """`_null_vector_rank2` and the sine of the angle between the two columns it came from
    (about 0 when M has rank 1 and the null vector is undefined).
    """
    pairs = ((0, 1), (1, 2), (2, 0))
    crosses = jnp.stack([jnp.cross(M[:, a], M[:, b]) for a, b in pairs])
    norms = jnp.linalg.norm(M, axis=0)
    scales = jnp.stack([norms[a] * norms[b] for a, b in pairs])
    best = jnp.argmax(jnp.sum(crosses**2, axis=-1))
    scale = scales[best]
    sine = jnp.linalg.norm(crosses[best]) / jnp.where(scale > 0, scale, 1.0)
    return crosses[best], sine


def epipole(F: Float[ArrayLike, "3 3"]) -> Float[Array, "3"]:
    """The epipole of view i, `F e_i = 0` (homogeneous, unit norm): the image of the other
    camera's centre. The epipole of view j is `epipole(F.T)`.
    """
    F = check_finite(jnp.asarray(F), "F")
    e = _null_vector_rank2(F.T)
    return e / jnp.linalg.norm(e)


def epipolar_line(F: Float[ArrayLike, "3 3"], x_i: Float[ArrayLike, " d"]) -> Float[Array, "3"]:
    """The epipolar line `l_j = F x_i` in view j, scaled so that `l_j . (x, y, 1)` is the signed
    distance in pixels (`a^2 + b^2 = 1`).

    `x_i` is a pixel point `(2,)` or a homogeneous point `(3,)` (points at infinity allowed).
    At the epipole `F x_i = 0` and every line through the epipole of view j is epipolar:
    the zero vector is returned. NaN or inf in `F` or `x_i` is an error.
    """
    F, x_i = check_all_finite(F=jnp.asarray(F), x_i=jnp.asarray(x_i))
    line, degenerate = _line_data(F, x_i)
    n2 = line[0] ** 2 + line[1] ** 2
    ok = (n2 > 0) & ~degenerate
    return jnp.where(ok, line / jnp.sqrt(jnp.where(ok, n2, 1.0)), jnp.zeros_like(line))


def _line_data(F: Array, x_i: Array) -> tuple[Array, Array]:
    """The epipolar line of x_i (unscaled) and whether it is degenerate (x_i at the epipole,
    where the whole vector `F x_i` vanishes; `eps^(2/3)` relative to `|F| |x_i|`).
    """
    x = _as_homogeneous(x_i, "x_i")
    line = F @ x
    tol = jnp.finfo(line.dtype).eps ** (2 / 3) * jnp.linalg.norm(F) * jnp.linalg.norm(x)
    return line, jnp.linalg.norm(line) <= tol


def _point_line_distance(line: Array, degenerate: Array, e_j: Array, x_j: Array) -> Array:
    x = _as_homogeneous(x_j, "x_j")
    n2 = line[0] ** 2 + line[1] ** 2
    w = x[2]
    at_infinity = w == 0
    w_safe = jnp.where(at_infinity, 1.0, w)
    ok = n2 > 0
    d_line = jnp.where(
        ok, jnp.abs(line @ x) / (jnp.abs(w_safe) * jnp.sqrt(jnp.where(ok, n2, 1.0))), jnp.inf
    )
    # x_i on the epipole: its ray is the baseline, whose image in view j is the epipole e_j.
    e_w = jnp.where(e_j[2] == 0, 1.0, e_j[2])
    d_epipole = jnp.where(e_j[2] == 0, jnp.inf, safe_norm(x[:2] / w_safe - e_j[:2] / e_w))
    d = jnp.where(degenerate, d_epipole, d_line)
    return jnp.where(at_infinity, jnp.inf, d)


def epipolar_distance(
    F: Float[ArrayLike, "3 3"],
    x_i: Float[ArrayLike, " di"],
    x_j: Float[ArrayLike, " dj"],
    *,
    check: bool = True,
) -> Float[Array, ""]:
    """The paper's eq. 5: the distance in pixels from `x_j` to the epipolar line of `x_i`,
    `|x_j^T F x_i| / sqrt(l_1^2 + l_2^2)` with `l = F x_i`.

    Defined everywhere: for `x_i` on the epipole of view i (its ray is the baseline) the
    distance from `x_j` to the epipole of view j is returned; for `x_j` at infinity
    (homogeneous `w = 0`) the distance is `inf`. NaN or inf in `F`, `x_i` or `x_j` is an
    error naming the argument (`equinox.error_if`, inside `jit` too).

    **Arguments:**

    - `F`: fundamental matrix with `x_j^T F x_i = 0`.
    - `x_i`, `x_j`: pixel points `(2,)` (or homogeneous `(3,)`) in views i and j.
    - `check`: `False` leaves out the finiteness check, for jitted hot paths whose inputs
      were checked beforehand (on a small vmapped call the check's branch costs a few
      microseconds on CPU, about 5%); NaN then gives NaN or inf, silently.

    **Returns:** a scalar distance in pixels.
    """
    F, x_i, x_j = jnp.asarray(F), jnp.asarray(x_i), jnp.asarray(x_j)
    if check:
        F, x_i, x_j = check_all_finite(F=F, x_i=x_i, x_j=x_j)
    return _epipolar_distance(F, x_i, x_j)


def _epipolar_distance(F: Array, x_i: Array, x_j: Array) -> Array:
    """`epipolar_distance` without the input checks."""
    line, degenerate = _line_data(F, x_i)
    return _point_line_distance(line, degenerate, _null_vector_rank2(F), x_j)


def epipolar_distance_matrix(
    F: Float[ArrayLike, "3 3"],
    xs_i: Float[ArrayLike, "n di"],
    xs_j: Float[ArrayLike, "m dj"],
    *,
    check: bool = True,
) -> Float[Array, "n m"]:
    """`epipolar_distance` (eq. 5) for all pairs: `D[a, b]` is the distance from `xs_j[b]` to
    the epipolar line of `xs_i[a]`. NaN or inf in `F`, `xs_i` or `xs_j` is an error naming
    the argument (inside `jit` too); the check costs one pass over the inputs and one
    branch, small beside the `n * m` distances. `check=False` leaves it out (inputs checked
    beforehand).
    """
    F, xs_i, xs_j = jnp.asarray(F), jnp.asarray(xs_i), jnp.asarray(xs_j)
    if check:
        F, xs_i, xs_j = check_all_finite(F=F, xs_i=xs_i, xs_j=xs_j)
    lines, degenerate = jax.vmap(_line_data, in_axes=(None, 0))(F, xs_i)
    e_j = _null_vector_rank2(F)  # e_j^T F = 0
    per_line = jax.vmap(_point_line_distance, in_axes=(None, None, None, 0))
    return jax.vmap(per_line, in_axes=(0, 0, None, None))(lines, degenerate, e_j, xs_j)


def symmetric_epipolar_distance(
    F: Float[ArrayLike, "3 3"], x_i: Float[ArrayLike, " di"], x_j: Float[ArrayLike, " dj"]
) -> Float[Array, ""]:
    """Root mean square of the two epipolar distances, `sqrt((d(x_j, F x_i)^2 +
    d(x_i, F^T x_j)^2) / 2)`, in pixels (cf. H&Z eq. 11.10). NaN or inf is an error.
    """
    F, x_i, x_j = check_all_finite(F=jnp.asarray(F), x_i=jnp.asarray(x_i), x_j=jnp.asarray(x_j))
    d_j = _epipolar_distance(F, x_i, x_j)
    d_i = _epipolar_distance(F.T, x_j, x_i)
    return jnp.sqrt((d_j**2 + d_i**2) / 2)


def sampson_distance(
    F: Float[ArrayLike, "3 3"], x_i: Float[ArrayLike, "2"], x_j: Float[ArrayLike, "2"]
) -> Float[Array, ""]:
    """The Sampson (first-order geometric) error in pixels: the square root of H&Z eq. 11.9,
    `|x_j^T F x_i| / sqrt((F x_i)_1^2 + (F x_i)_2^2 + (F^T x_j)_1^2 + (F^T x_j)_2^2)`.
    Zero for an exact correspondence; 0 when both points sit on their epipoles. NaN or inf
    is an error.
    """
    F, x_i, x_j = check_all_finite(F=jnp.asarray(F), x_i=jnp.asarray(x_i), x_j=jnp.asarray(x_j))
    xi = _as_homogeneous(x_i, "x_i")
    xj = _as_homogeneous(x_j, "x_j")
    a = F @ xi
    b = F.T @ xj
    den2 = a[0] ** 2 + a[1] ** 2 + b[0] ** 2 + b[1] ** 2
    ok = den2 > 0
    return jnp.where(ok, jnp.abs(xj @ a) / jnp.sqrt(jnp.where(ok, den2, 1.0)), 0.0)
