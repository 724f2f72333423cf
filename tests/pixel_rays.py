"""The rays of a projection matrix, computed from P alone in NumPy: an independent reference
for the renderer's tests."""

import numpy as np


def pixel_rays(P, shape):
    """Camera centre `(3,)` and unit ray directions `(rows, cols, 3)` of every pixel."""
    P = np.asarray(P)
    M, p4 = P[:, :3], P[:, 3]
    centre = -np.linalg.solve(M, p4)
    rows, cols = shape
    v, u = np.mgrid[0:rows, 0:cols]
    pix = np.stack([u, v, np.ones_like(u)], -1).astype(float)
    d = pix @ np.linalg.inv(M).T
    return centre, d / np.linalg.norm(d, axis=-1, keepdims=True)
