"""Synthetic scenes for the geometry tests: random well-conditioned X-ray views.

Cameras follow the rig of the paper (a source orbiting the object on a rotation stage, a
flat detector of 2688 x 2208 pixels); everything is drawn from a NumPy seed so hypothesis
can shrink to a reproducible case.
"""

import numpy as np

WIDTH, HEIGHT = 2688, 2208


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def stage_camera(gamma, rng, focal=None, distance=None, tilt=None):
    """P of a source at `distance` mm looking at the stage axis, object turned by gamma."""
    focal = rng.uniform(3000, 6000) if focal is None else focal
    distance = rng.uniform(500, 900) if distance is None else distance
    tilt = rng.uniform(-0.2, 0.2) if tilt is None else tilt
    K = np.array(
        [
            [focal, rng.uniform(-2, 2), WIDTH / 2 + rng.uniform(-100, 100)],
            [0, focal * rng.uniform(0.98, 1.02), HEIGHT / 2 + rng.uniform(-100, 100)],
            [0, 0, 1],
        ]
    )
    # Object Z axis (stage axis) becomes the image's -y direction; optical axis horizontal.
    R = rot_x(-np.pi / 2 + tilt) @ rot_z(gamma)
    t = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), distance])
    return K @ np.c_[R, t], K, R, t


def random_views(seed, n_views=3, spread=0.6):
    """`n_views` cameras of one rig at random stage angles (at least 5 degrees apart)."""
    rng = np.random.default_rng(seed)
    focal, distance, tilt = rng.uniform(3000, 6000), rng.uniform(500, 900), rng.uniform(-0.2, 0.2)
    gammas = np.sort(rng.uniform(-spread, spread, size=n_views))
    gammas = gammas + np.arange(n_views) * np.deg2rad(5)
    return [stage_camera(g, rng, focal, distance, tilt)[0] for g in gammas], rng


def random_points(rng, n, radius=100.0):
    """3D points inside the object volume (a ball of `radius` mm about the stage centre)."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * radius * rng.uniform(0, 1, size=(n, 1)) ** (1 / 3)


def project_np(P, X):
    x = X @ P[:, :3].T + P[:, 3]
    return x[:, :2] / x[:, 2:]


def fundamental_np(P1, P2):
    """Independent reference: F = [e2]_x P2 P1^+ (H&Z eq. 9.1), x2^T F x1 = 0."""
    C1 = np.linalg.svd(P1)[2][-1]
    e2 = P2 @ C1
    ex = np.array([[0, -e2[2], e2[1]], [e2[2], 0, -e2[0]], [-e2[1], e2[0], 0]])
    F = ex @ P2 @ np.linalg.pinv(P1)
    return F / np.linalg.norm(F)
