"""The Fig. 11 counterpart: the views of one inspection, with the epipolar line of the previous
tracked centre and the trifocal transfer checked against the projections of a 3D point on a
twin rig (closed forms), and the boxes' styles."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest

from xrayjax import active, geometry as xg, plot, sim

RIG = sim.Rig(binning=8)  # 276 x 336 px
POSITIONS_DEG = np.array([0.0, 30.0, 90.0, 150.0, 240.0])
POINT = np.array([12.0, -20.0, 15.0])  # mm, in the bag: a point of the threat


def _scene():
    P = np.stack([np.asarray(RIG.projection(np.deg2rad(g)), float) for g in POSITIONS_DEG])
    m = np.stack([np.asarray(xg.project(p, POINT), float) for p in P])
    return P, m


def _step(index, m, tracked, move, action, dropped=(False, False)):
    """Two candidates: the threat (its box around the projected point m) and a false alarm."""
    centers = np.array([m, [40.0, 50.0]])
    boxes = np.concatenate([centers - 15.0, centers + 15.0], axis=1)
    states = ("DE1", "D1") if move is not None else ("GP", "D1")
    return active.PaperStep(
        index=index,
        gamma_deg=float(POSITIONS_DEG[index]),
        boxes=boxes,
        scores=np.array([2.0, 1.0]),
        centers=centers,
        states=states,
        tracked=tracked,
        state=states[tracked] if tracked >= 0 else "ND",
        move=move,
        action_deg=action,
        dropped=np.array(dropped),
        d0=np.full(2, np.nan),
        d1=np.full(2, np.nan),
    )


def _inspection(m):
    # Views 0, 1, 3, 2 (positions), the third with every candidate dropped (no tracked one).
    steps = (
        _step(0, m[0], 0, "C", 30.0),
        _step(1, m[1], 0, "C", 120.0, (False, True)),
        _step(3, m[3], -1, "D", -60.0, (True, True)),
        _step(2, m[2], 0, None, None, (False, True)),
    )
    return active.PaperInspection(steps, 3, steps[3].boxes[0].copy(), 2.0, "GP")


def _labelled(ax, label):
    return [line for line in ax.get_lines() if line.get_label() == label]


def _point_to_segment_line(segment, x):
    """Distance in pixels from x to the line through the two ends of a drawn segment."""
    p, q = (np.array([u, v, 1.0]) for u, v in segment)
    line = np.cross(p, q)
    return abs(float(line @ np.array([*x, 1.0]))) / np.hypot(line[0], line[1])


def test_epipolar_lines_and_transfer_pass_through_the_true_projections():
    P, m = _scene()
    height, width = RIG.image_shape
    assert np.all((m > 0) & (m < [width, height]))  # the point is seen in every view
    images = [np.full((height, width), 180, np.uint8)] * len(POSITIONS_DEG)
    ins = _inspection(m)
    fig = plot.inspection_views_figure(images, ins, P, names=[5, 6, 7, 8, 9])
    axes = [ax for ax in fig.axes if ax.images]
    assert len(axes) == 4
    # The first view has no earlier one: no line, no transferred point.
    assert not _labelled(axes[0], "epipolar line")
    assert not _labelled(axes[0], "transferred point")
    # Each later view: the line of the latest earlier tracked centre (the third view has no
    # tracked candidate, so the fourth's comes from the second) passes through the true
    # projection of the 3D point there, x_j^T F x_i = 0 with x_i, x_j its projections.
    previous = {1: 0, 2: 1, 3: 1}
    for t in (1, 2, 3):
        (line,) = _labelled(axes[t], "epipolar line")
        segment = np.stack([line.get_xdata(), line.get_ydata()], axis=1)
        index = ins.steps[t].index
        assert _point_to_segment_line(segment, m[index]) < 1e-6
        # and it is F m_a itself: both ends lie on the closed-form line
        a = ins.steps[previous[t]]
        F = xg.fundamental_from_projections(P[a.index], P[index])
        closed = np.asarray(xg.epipolar_line(F, a.centers[0]), float)
        assert np.abs(segment @ closed[:2] + closed[2]).max() < 1e-6
        # the segment spans the image (ends on its border)
        on_border = np.isclose(segment[:, 0], -0.5) | np.isclose(segment[:, 0], width - 0.5)
        on_border |= np.isclose(segment[:, 1], -0.5) | np.isclose(segment[:, 1], height - 0.5)
        assert on_border.all()
    # The transfer from the previous two tracked centres lands on the true projection: in the
    # third view from views 1 and 2, in the fourth from views 1 and 2 as well (the third has
    # no tracked centre).
    assert not _labelled(axes[1], "transferred point")
    for t in (2, 3):
        (cross,) = _labelled(axes[t], "transferred point")
        x = np.array([cross.get_xdata()[0], cross.get_ydata()[0]])
        np.testing.assert_allclose(x, m[ins.steps[t].index], atol=1e-6)
    plt.close(fig)


def test_boxes_titles_and_truth():
    P, m = _scene()
    height, width = RIG.image_shape
    images = lambda i: np.full((height, width), 180, np.uint8)
    ins = _inspection(m)
    truth = [None if i == 2 else np.array([*(m[i] - 16), *(m[i] + 16)]) for i in range(5)]
    fig = plot.inspection_views_figure(images, ins, P, truth=truth, title="t")
    axes = [ax for ax in fig.axes if ax.images]
    # View 1: ground truth, the tracked candidate (red), the other (yellow).
    styles = [(p.get_edgecolor()[:3], p.get_linestyle()) for p in axes[0].patches]
    assert len(styles) == 3
    assert [s for _, s in styles].count("--") == 0
    # View 2: the other candidate dropped (dashed); view 3: both dropped, no tracked centre.
    assert [p.get_linestyle() for p in axes[1].patches].count("--") == 1
    assert [p.get_linestyle() for p in axes[2].patches].count("--") == 2
    assert not _labelled(axes[2], "tracked centre")
    # The last view (position 2) has no ground truth given: only its two candidates.
    assert len(axes[3].patches) == 2
    assert axes[0].get_title() == "1: position 0, 0 deg\nDE1, C move +30 deg"
    assert axes[2].get_title() == "3: position 3, 150 deg\nND, D move -60 deg"
    assert axes[3].get_title() == "4: position 2, 90 deg\nGP, stop (GP)"
    assert "final" in [text.get_text() for text in axes[3].texts]
    assert fig._suptitle.get_text() == "t"
    plt.close(fig)


def test_errors_name_the_argument():
    P, m = _scene()
    images = [np.zeros((276, 336), np.uint8)] * 5
    ins = _inspection(m)
    with pytest.raises(ValueError, match="P: expected"):
        plot.inspection_views_figure(images, ins, P[:3])
    with pytest.raises(ValueError, match="images: expected"):
        plot.inspection_views_figure(images[:2], ins, P)
    with pytest.raises(ValueError, match="truth: expected"):
        plot.inspection_views_figure(images, ins, P, truth=np.zeros((2, 4)))
    with pytest.raises(ValueError, match="inspection: expected a PaperInspection"):
        plot.inspection_views_figure(images, object(), P)
