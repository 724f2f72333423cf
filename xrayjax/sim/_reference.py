"""A NumPy implementation of the twin's line integrals (reference and benchmark baseline).

Written independently of the JAX renderer, loop over objects, vectorised over pixels, float64.
"""

import numpy as np

from ._materials import _ENERGIES_KEV, _mu_table_numpy
from ._objects import Primitives, Scene

_BIG = 1e6


def _rot(angles):
    wx, wy, wz = angles
    cx, sx = np.cos(wx), np.sin(wx)
    cy, sy = np.cos(wy), np.sin(wy)
    cz, sz = np.cos(wz), np.sin(wz)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rx @ ry @ rz


def _mu(energy_kev):
    logs = np.log(_mu_table_numpy())
    return np.exp(
        np.array([np.interp(np.log(energy_kev), np.log(_ENERGIES_KEV), row) for row in logs])
    )


def _interval(o, d, half):
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - o) / d
        t2 = (half - o) / d
    lo = np.where(d == 0, np.where(np.abs(o) <= half, -np.inf, np.inf), np.minimum(t1, t2))
    hi = np.where(d == 0, np.where(np.abs(o) <= half, np.inf, -np.inf), np.maximum(t1, t2))
    return lo, hi


def _quadric_interval(o, d, semi, axes):
    q = [o[i] / semi[i] if axes[i] else 0.0 * o[i] for i in range(3)]
    e = [d[i] / semi[i] if axes[i] else 0.0 * d[i] for i in range(3)]
    A = sum(x * x for x in e)
    B = sum(a * b for a, b in zip(q, e, strict=True))
    C = sum(x * x for x in q) - 1.0
    disc = B * B - A * C
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        lo = np.where(A > 0, (-B - root) / A, np.where(C <= 0, -np.inf, np.inf))
        hi = np.where(A > 0, (-B + root) / A, np.where(C <= 0, np.inf, -np.inf))
    lo = np.where((A > 0) & (disc < 0), np.inf, lo)
    return lo, hi


def _primitive_chord(kind, o, d, size):
    if kind == 0:
        lo, hi = _quadric_interval(o, d, size, (1, 1, 1))
    elif kind == 1:
        lo, hi = np.full(d[0].shape, -np.inf), np.full(d[0].shape, np.inf)
        for i in range(3):
            a, b = _interval(o[i], d[i], size[i])
            lo, hi = np.maximum(lo, a), np.minimum(hi, b)
    elif kind == 2:
        lo, hi = _quadric_interval(o, d, size, (1, 1, 0))
        a, b = _interval(o[2], d[2], size[2])
        lo, hi = np.maximum(lo, a), np.minimum(hi, b)
    else:
        lo, hi = _quadric_interval(o, d, 1.3 * size, (1, 1, 1))
        for i in range(3):
            a, b = _interval(o[i], d[i], size[i])
            lo, hi = np.maximum(lo, a), np.minimum(hi, b)
    return np.maximum(hi - lo, 0.0), lo


def _texture_at(texture, x, y, half, mode="constant"):
    rows, cols = texture.shape
    u = (x + half[0]) / (2 * half[0]) * cols - 0.5
    v = (y + half[1]) / (2 * half[1]) * rows - 0.5
    padded = np.pad(texture, 1, mode=mode)
    u = np.clip(u + 1, 0, cols + 0.999)
    v = np.clip(v + 1, 0, rows + 0.999)
    iu, iv = np.floor(u).astype(int), np.floor(v).astype(int)
    fu, fv = u - iu, v - iv
    return (padded[iv, iu] * (1 - fu) + padded[iv, iu + 1] * fu) * (1 - fv) + (
        padded[iv + 1, iu] * (1 - fu) + padded[iv + 1, iu + 1] * fu
    ) * fv


def line_integrals_numpy(scene: Scene, rig, gamma: float, windows: bool = True) -> np.ndarray:
    """Line integrals of `scene` seen by `rig` at stage angle `gamma` (NumPy, float64): an
    implementation of `line_integrals` written independently of the JAX renderer (a loop
    over objects, vectorised over pixels), to check it against and to time it by.

    With `windows`, each object is evaluated only in the pixel window around its projection
    that the JAX renderer uses (same cost model); otherwise over the whole image.

    **Returns:** the `rig.image_shape` array of line integrals.
    """
    from ._render import _groups, _window_sizes

    R, t = (np.asarray(a, float) for a in rig.pose(float(gamma)))
    K = np.asarray(rig.intrinsics(), float)
    P = K @ np.c_[R, t]
    source = -R.T @ t
    rows, cols = rig.image_shape
    mu = _mu(float(rig.energy_kev))
    pitch = float(rig.pixel_mm) * rig.binning
    min_width = pitch * float(rig.source_object_mm) / float(rig.source_detector_mm)
    groups = _groups(scene)
    sizes = _window_sizes(groups, rig) if windows else [None] * len(groups)
    out = np.zeros((rows, cols))
    for group, win in zip(groups, sizes, strict=True):
        win = (rows, cols) if win is None else win
        names = ["center", "angles", "material", "density"]
        if isinstance(group, Primitives):
            names += ["kind", "size", "wall"]
        else:
            names += ["half_size", "thickness", "texture"]
            if group.relief is not None:
                names += ["relief"]
        g = {name: np.asarray(getattr(group, name)) for name in names}
        for i in range(g["center"].shape[0]):
            if g["density"][i] == 0:
                continue
            c = g["center"][i]
            h = P @ np.append(c, 1.0)
            r0 = int(np.clip(np.round(h[1] / h[2]) - (win[0] - 1) // 2, 0, rows - win[0]))
            c0 = int(np.clip(np.round(h[0] / h[2]) - (win[1] - 1) // 2, 0, cols - win[1]))
            v, u = np.mgrid[r0 : r0 + win[0], c0 : c0 + win[1]]
            cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)])
            Rp = _rot(g["angles"][i])
            M = Rp.T @ R.T
            d = np.einsum("ij,jhw->ihw", M, cam)
            d /= np.linalg.norm(d, axis=0, keepdims=True)
            o0 = Rp.T @ (source - c)
            s = -np.einsum("i,ihw->hw", o0, d)
            o = o0[:, None, None] + s[None] * d
            scale = g["density"][i] * mu[g["material"][i]]
            if isinstance(group, Primitives):
                kind, size = int(g["kind"][i]), g["size"][i]
                chord, _ = _primitive_chord(kind, o, d, size)
                if g["wall"][i] > 0:
                    inner = np.maximum(size - g["wall"][i], 1e-6 * size)
                    chord = chord - _primitive_chord(kind, o, d, inner)[0]
                value = scale * chord
            else:
                half, thick = g["half_size"][i], float(g["thickness"][i])
                width = max(thick, min_width)
                chord, t_in = _primitive_chord(1, o, d, np.array([half[0], half[1], width / 2]))
                t_in = np.where(chord > 0, t_in, 0.0)
                total = np.zeros(chord.shape)
                n = group.samples
                for k in range(n):
                    tk = t_in + (k + 0.5) / n * chord
                    x, y = o[0] + tk * d[0], o[1] + tk * d[1]
                    value = _texture_at(g["texture"][i], x, y, half)
                    if "relief" in g:
                        top = _texture_at(g["relief"][i], x, y, half, "edge") * width / 2
                        z = o[2] + tk * d[2]
                        dz = 0.5 * np.abs(d[2]) * chord / n
                        lo_z, hi_z = np.maximum(z - dz, -top), np.minimum(z + dz, top)
                        overlap = np.maximum(hi_z - lo_z, 0.0)
                        with np.errstate(divide="ignore", invalid="ignore"):
                            share = np.where(
                                dz > 1e-9, overlap / (2 * dz), (np.abs(z) <= top) * 1.0
                            )
                        value = value * share
                    total += value
                value = scale * chord * total / n * (thick / width)
            out[r0 : r0 + win[0], c0 : c0 + win[1]] += value
    return out
