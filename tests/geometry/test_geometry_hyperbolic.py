"""The image-intensifier model of GDXray's castings rig, on synthetic and real (C0001) data."""

import jax
import numpy as np
import pytest
from scenes_geometry import rot_x, rot_y, rot_z

from xrayjax import geometry as g

# A model of the size of C0001's (768 x 572 pixels, strong screen curvature).
PARAMS = dict(alpha=4.72, u0=280.0, v0=380.0, f=880.0, a=330.0, b=330.0, kx=1.2, ky=1.2)


def hyperbolic_np(p, Hp, X):
    """Independent transcription of the model: w[0] is the row, w[1] the column."""
    Xs = X @ Hp[:3, :3].T + Hp[:3, 3]
    x, y = p["f"] * Xs[:, 0] / Xs[:, 2], p["f"] * Xs[:, 1] / Xs[:, 2]
    c = 1 / np.sqrt(1 - x**2 / p["a"] ** 2 - y**2 / p["b"] ** 2)
    x2, y2 = c * x, c * y
    ca, sa = np.cos(p["alpha"]), np.sin(p["alpha"])
    row = p["kx"] * ca * x2 + p["ky"] * sa * y2 + p["u0"]
    col = -p["kx"] * sa * x2 + p["ky"] * ca * y2 + p["v0"]
    return np.stack([col, row], axis=1)


def pose(wx, wy, wz, t):
    H = np.eye(4)
    H[:3, :3] = rot_x(wx) @ rot_y(wy) @ rot_z(wz)
    H[:3, 3] = t
    return H


@pytest.fixture
def scene():
    rng = np.random.default_rng(0)
    X = rng.uniform(-40, 40, size=(50, 3))
    return g.HyperbolicModel(**PARAMS), pose(0.03, 0.0, 0.4, [1.3, 88.0, 510.0]), X


def test_project_hyperbolic_matches_independent_transcription(scene):
    model, Hp, X = scene
    np.testing.assert_allclose(
        g.project_hyperbolic(model, Hp, X), hyperbolic_np(PARAMS, Hp, X), rtol=1e-12
    )


def test_linear_projection_is_undistorted_image_exactly(scene):
    model, Hp, X = scene
    undistorted = g.undistort_hyperbolic(model, g.project_hyperbolic(model, Hp, X))
    np.testing.assert_allclose(g.project(g.linear_projection(model, Hp), X), undistorted, atol=1e-9)
    # and the distortion is not negligible: up to several pixels here
    assert np.max(np.abs(np.asarray(undistorted) - hyperbolic_np(PARAMS, Hp, X))) > 1.0


def test_points_off_the_screen_are_inf_not_nan(scene):
    model, Hp, _ = scene
    far = np.array([[400.0, 0.0, 0.0], [10.0, 5.0, 0.0]])  # the first ray misses the screen
    w = np.asarray(g.project_hyperbolic(model, Hp, far))
    assert np.all(np.isinf(w[0])) and np.all(np.isfinite(w[1]))
    grad = jax.grad(lambda X: g.project_hyperbolic(model, Hp, X)[1, 0])(far)
    assert np.all(np.isfinite(np.asarray(grad)))


def test_hyperbolic_is_differentiable_and_jittable(scene):
    model, Hp, X = scene
    J = jax.jit(jax.jacfwd(g.project_hyperbolic, argnums=2))(model, Hp, X[0])
    eps = 1e-5
    fd = (
        hyperbolic_np(PARAMS, Hp, X[:1] + [eps, 0, 0])
        - hyperbolic_np(PARAMS, Hp, X[:1] - [eps, 0, 0])
    ) / (2 * eps)
    np.testing.assert_allclose(np.asarray(J)[:, 0], fd[0], rtol=1e-6)


def test_epipolar_geometry_applies_to_undistorted_points(scene):
    model, _, X = scene
    H1, H2 = pose(0.03, 0.0, 0.4, [1.3, 88.0, 510.0]), pose(0.03, 0.0, 0.5, [1.3, 88.0, 510.0])
    x1 = g.undistort_hyperbolic(model, g.project_hyperbolic(model, H1, X))
    x2 = g.undistort_hyperbolic(model, g.project_hyperbolic(model, H2, X))
    F = g.fundamental_from_projections(
        g.linear_projection(model, H1), g.linear_projection(model, H2)
    )
    assert np.max(np.abs(np.diag(np.asarray(g.epipolar_distance_matrix(F, x1, x2))))) < 1e-6


# --- real data: GDXray Castings/C0001 ----------------------------------------------------


def _c0001(root):
    from xrayjax.data import GDXray

    db = GDXray(root)
    model, Hp = db.castings_rig("C0001")
    boxes = db.ground_truth("C0001")
    Ps = np.stack([np.asarray(g.linear_projection(model, H)) for H in Hp])
    centres = {
        k: np.asarray(g.undistort_hyperbolic(model, g.box_center(b))) for k, b in boxes.items()
    }
    return model, Hp, Ps, boxes, centres


_PAD = 12  # more boxes than any C0001 view has; padding gives one compiled shape


@jax.jit
def _tables(Ps_i, Ps_j, a, b):
    """Eq. 5 tables for a batch of view pairs (padded point sets)."""
    F = jax.vmap(g.fundamental_from_projections)(Ps_i, Ps_j)
    return jax.vmap(g.epipolar_distance_matrix)(F, a, b)


def _distance_tables(Ps, centres, pairs, boxes_from=None):
    """`D[n]` = the eq. 5 table of the boxes of view k against those of view q (or of the view
    `boxes_from[(k, q)]`, a control), for each pair `(k, q)` of 1-based image numbers.
    """
    pad = lambda x: np.concatenate([x, np.full((_PAD - len(x), 2), 1e7)])  # noqa: E731
    other = [q if boxes_from is None else boxes_from[(k, q)] for k, q in pairs]
    i = np.array([k - 1 for k, _ in pairs])
    j = np.array([q - 1 for _, q in pairs])
    a = np.stack([pad(centres[k]) for k, _ in pairs])
    b = np.stack([pad(centres[o]) for o in other])
    D = np.asarray(_tables(Ps[i], Ps[j], a, b))
    return [
        D[n, : len(centres[k]), : len(centres[o])]
        for n, ((k, _), o) in enumerate(zip(pairs, other, strict=True))
    ]


def _partner_rate(Ps, centres, pairs, tol=3.0, boxes_from=None):
    """Share of boxes of view k with a box of view q within `tol` px of their epipolar line."""
    nearest = np.concatenate(
        [D.min(axis=1) for D in _distance_tables(Ps, centres, pairs, boxes_from)]
    )
    return float(np.mean(nearest < tol))


def test_c0001_tracked_defects_satisfy_the_epipolar_constraint(gdxray_root):
    _, _, Ps, boxes, centres = _c0001(gdxray_root)
    keys = sorted(boxes)
    adjacent = [(k, k + 1) for k in keys if k + 1 in boxes]
    rate = _partner_rate(Ps, centres, adjacent)
    # Control: the same F of views (p, p+1), with the boxes of a view 30 positions away.
    far = {(k, q): keys[(keys.index(k) + 30) % len(keys)] for k, q in adjacent}
    rate_shuffled = _partner_rate(Ps, centres, adjacent, boxes_from=far)
    assert rate > 0.85, rate
    assert rate_shuffled < 0.15, rate_shuffled


def test_c0001_wrong_rotation_convention_breaks_the_constraint(gdxray_root):
    model, Hp, _, boxes, centres = _c0001(gdxray_root)
    keys = sorted(boxes)
    adjacent = [(k, k + 1) for k in keys if k + 1 in boxes]
    # Transposed rotations (the inverse convention) must fit far worse than the reader's.
    Hp_wrong = Hp.copy()
    Hp_wrong[:, :3, :3] = np.transpose(Hp[:, :3, :3], (0, 2, 1))
    Ps_wrong = np.stack([np.asarray(g.linear_projection(model, H)) for H in Hp_wrong])
    assert _partner_rate(Ps_wrong, centres, adjacent) < 0.3


def test_c0001_triangulated_defects_reproject_into_other_views_boxes(gdxray_root):
    model, Hp, Ps, boxes, centres = _c0001(gdxray_root)
    views, pairs, targets = [], [], []
    triples = [k for k in sorted(boxes) if k + 3 in boxes and k + 1 in boxes]
    tables = _distance_tables(Ps, centres, [(k, k + 3) for k in triples])
    for k, D in zip(triples, tables, strict=True):
        for a in range(D.shape[0]):
            b = int(np.argmin(D[a]))
            if D[a, b] < 3.0:
                views.append([k - 1, k + 2])
                pairs.append([centres[k][a], centres[k + 3][b]])
                targets.append(k + 1)
    views, pairs = np.array(views), np.array(pairs)
    X = jax.jit(jax.vmap(g.triangulate))(Ps[views], pairs)
    # Into the view between the two (k + 1), through the image intensifier (distorted pixels).
    w = np.asarray(
        jax.vmap(g.project_hyperbolic, in_axes=(None, 0, 0))(model, Hp[np.array(targets) - 1], X)
    )
    hits = [
        bool(np.any((B[:, 0] <= p[0]) & (p[0] <= B[:, 2]) & (B[:, 1] <= p[1]) & (p[1] <= B[:, 3])))
        for B, p in zip((boxes[t] for t in targets), w, strict=True)
    ]
    assert len(hits) > 100
    assert np.mean(hits) > 0.5, (sum(hits), len(hits))
