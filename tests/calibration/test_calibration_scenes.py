"""Synthetic calibration scenes shared by the calibration tests (an independent generator:
pixel-integrated Gaussian blobs at the exact projections of known 3D markers), and tests of
the generator itself."""

import math

import numpy as np
from scipy.special import erf


def look_at_projection(f=1500.0, principal=(320.0, 240.0), angles=(0.3, -0.2, 0.5), distance=800.0):
    """A pinhole P = K [R | t] built with NumPy only (independent of xrayjax.geometry)."""
    ax, ay, az = angles
    cx, sx, cy, sy, cz, sz = (
        math.cos(ax),
        math.sin(ax),
        math.cos(ay),
        math.sin(ay),
        math.cos(az),
        math.sin(az),
    )
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    K = np.array([[f, 0, principal[0]], [0, f, principal[1]], [0, 0, 1.0]])
    t = np.array([3.0, -2.0, distance])
    return K @ np.concatenate([Rx @ Ry @ Rz, t[:, None]], axis=1)


def project_numpy(P, X):
    h = np.concatenate([X, np.ones((len(X), 1))], axis=1) @ P.T
    return h[:, :2] / h[:, 2:]


def ball_target(n=50, half=40.0, seed=0, min_separation=12.0, P=None, shape=(480, 640), margin=15):
    """n 3D markers in a cube of half-size `half` (mm) whose images are at least
    `min_separation` pixels apart and `margin` pixels inside the image."""
    rng = np.random.default_rng(seed)
    chosen = []
    while len(chosen) < n:
        X = rng.uniform(-half, half, 3)
        if P is not None:
            x = project_numpy(P, X[None])[0]
            if not (margin < x[0] < shape[1] - margin and margin < x[1] < shape[0] - margin):
                continue
            if any(
                np.linalg.norm(x - project_numpy(P, c[None])[0]) < min_separation for c in chosen
            ):
                continue
        chosen.append(X)
    return np.array(chosen)


def render_blobs(
    shape, centres, sigma=1.6, contrast=0.5, noise=0.01, polarity="dark", seed=0, background=0.85
):
    """Gray image in [0, 1] with a pixel-integrated Gaussian blob (peak `contrast`) at each
    centre (x, y); pixel [r, c] covers [c - 0.5, c + 0.5] x [r - 0.5, r + 0.5]."""
    h, w = shape
    image = np.full(shape, background, dtype=np.float64)
    sign = -1.0 if polarity == "dark" else 1.0
    norm = 2.0 * math.pi * sigma**2
    r = int(math.ceil(5 * sigma))
    s = math.sqrt(2.0) * sigma
    for cx, cy in np.asarray(centres):
        x0, x1 = max(int(cx) - r, 0), min(int(cx) + r + 2, w)
        y0, y1 = max(int(cy) - r, 0), min(int(cy) + r + 2, h)
        xs = np.arange(x0, x1)
        ys = np.arange(y0, y1)
        gx = 0.5 * (erf((xs + 0.5 - cx) / s) - erf((xs - 0.5 - cx) / s))
        gy = 0.5 * (erf((ys + 0.5 - cy) / s) - erf((ys - 0.5 - cy) / s))
        image[y0:y1, x0:x1] += sign * contrast * norm * np.outer(gy, gx)
    rng = np.random.default_rng(seed)
    return image + rng.normal(0.0, noise, shape)


def test_blob_centroid_is_the_centre():
    centres = np.array([[30.3, 40.7], [70.55, 20.25]])
    image = render_blobs((64, 100), centres, noise=0.0, polarity="bright", background=0.0)
    for cx, cy in centres:
        ys, xs = np.mgrid[int(cy) - 12 : int(cy) + 13, int(cx) - 12 : int(cx) + 13]
        wgt = image[ys, xs]
        np.testing.assert_allclose(
            [(wgt * xs).sum() / wgt.sum(), (wgt * ys).sum() / wgt.sum()], [cx, cy], atol=1e-6
        )
        assert abs(wgt.max() - 0.5) < 0.15


def test_ball_target_separated_and_inside():
    P = look_at_projection()
    X = ball_target(30, P=P)
    x = project_numpy(P, X)
    assert X.shape == (30, 3)
    d = np.linalg.norm(x[:, None] - x[None], axis=-1) + np.eye(30) * 1e9
    assert d.min() >= 12.0
    assert (x > 15).all() and (x[:, 0] < 625).all() and (x[:, 1] < 465).all()
