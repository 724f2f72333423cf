"""The counterpart of the paper's Fig. 11: the views of one inspection of the Fig. 2 loop with
the candidates' boxes, the epipolar line (eq. 5) and the trifocal transfer (eq. 6)."""

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ._figures import _box


def _segment_in(line: np.ndarray, width: int, height: int) -> np.ndarray | None:
    """The two ends `(2, 2)` of the part of the line `a x + b y + c = 0` inside the image
    `[-0.5, width - 0.5] x [-0.5, height - 0.5]`; None when it misses the image."""
    a, b, c = (float(v) for v in line)
    x0, x1, y0, y1 = -0.5, width - 0.5, -0.5, height - 0.5
    points = []
    if abs(b) > 0:
        for x in (x0, x1):
            y = -(a * x + c) / b
            if y0 <= y <= y1:
                points.append((x, y))
    if abs(a) > 0:
        for y in (y0, y1):
            x = -(b * y + c) / a
            if x0 <= x <= x1:
                points.append((x, y))
    if len(points) < 2:
        return None
    p = np.asarray(points)
    d = np.sum((p[:, None, :] - p[None, :, :]) ** 2, axis=-1)
    i, j = np.unravel_index(int(np.argmax(d)), d.shape)
    if d[i, j] == 0:
        return None
    return p[[i, j]]


def _epipolar_line(P_a, P_b, m_a):
    """The epipolar line in view b of m_a (unit normal), jitted on first use."""
    global _EPIPOLAR
    if _EPIPOLAR is None:
        import jax

        from xrayjax import geometry as xg

        _EPIPOLAR = jax.jit(
            lambda P_a, P_b, m_a: xg.epipolar_line(xg.fundamental_from_projections(P_a, P_b), m_a)
        )
    return np.asarray(_EPIPOLAR(P_a, P_b, m_a), float)


def _transfer(P_a, P_b, P_c, m_a, m_b):
    """The point of view c transferred from (m_a, m_b) by the trifocal tensor, jitted."""
    global _TRANSFER
    if _TRANSFER is None:
        import jax

        from xrayjax import geometry as xg

        _TRANSFER = jax.jit(
            lambda P_a, P_b, P_c, m_a, m_b: xg.transfer_point(
                xg.trifocal_from_projections(P_a, P_b, P_c), m_a, m_b
            )
        )
    return np.asarray(_TRANSFER(P_a, P_b, P_c, m_a, m_b), float)


_EPIPOLAR = _TRANSFER = None


def _tracked_before(steps: Sequence[Any], t: int) -> list[int]:
    """The earlier steps (before `t`) with a tracked candidate, latest last."""
    return [u for u in range(t) if steps[u].tracked >= 0]


def inspection_views_figure(
    images: Sequence[Any] | Callable[[int], Any],
    inspection: Any,
    P: Any,
    truth: Any = None,
    names: Sequence[Any] | None = None,
    title: str | None = None,
):
    """The views of one `xrayjax.active.PaperInspection` side by side (the counterpart of the
    paper's Fig. 11), in the order they were taken, four to a row.

    Each panel shows the view's candidates (the tracked one in red with its score, the
    others in yellow, those the geometric constraints dropped dashed; the final detection
    marked "final"), the ground truth in green when given, and as title the stage angle, the
    pose state of the tracked candidate and the action taken (the rotation of a C or D move,
    or why the inspection stopped). From the second view on, the epipolar line (eq. 5) of
    the previous tracked centre m_a (the latest earlier view with a tracked candidate),
    `l = F m_a` with `F = xrayjax.geometry.fundamental_from_projections(P_a, P_view)`, is
    drawn in cyan across the view; from the third on, the point transferred by the trifocal
    tensor (eq. 6) from the previous two tracked centres (m_b, m_a),
    `transfer_point(trifocal_from_projections(P_b, P_a, P_view), m_b, m_a)`, as a magenta
    cross. The tracked centres are white dots. The lines are labelled "epipolar line" and
    the crosses "transferred point" (matplotlib labels), for readers of the figure's data.

    **Arguments:**

    - `images`: the recorded images indexed by position (`PaperStep.index`), a sequence or a
      function `i -> image` (2-D, gray levels 0-255).
    - `inspection`: a `PaperInspection`.
    - `P`: `(N, 3, 4)` projection matrices indexed by position.
    - `truth`: ground-truth boxes `(N, 4)` indexed by position (a sequence may hold None
      for views without one), or None.
    - `names`: N labels of the positions for the titles (e.g. the image numbers); default
      the position indices.
    - `title`: the figure's title (default: the verdict and why the inspection stopped).

    **Returns:** the matplotlib `Figure`.
    """
    import matplotlib.pyplot as plt

    steps = getattr(inspection, "steps", None)
    if steps is None or not hasattr(inspection, "final_step"):
        raise ValueError(f"inspection: expected a PaperInspection, got {type(inspection).__name__}")
    if not steps:
        raise ValueError("inspection: expected at least one step")
    P = np.asarray(P, float)
    top = max(s.index for s in steps)
    if P.ndim != 3 or P.shape[1:] != (3, 4) or P.shape[0] <= top:
        raise ValueError(
            f"P: expected (N, 3, 4) projection matrices indexed by position, N > {top}, "
            f"got shape {P.shape}"
        )
    if not np.all(np.isfinite(P)):
        raise ValueError("P: expected finite projection matrices")
    if callable(images):
        get = images
    else:
        if len(images) <= top:
            raise ValueError(
                f"images: expected the images indexed by position (more than {top}), "
                f"got {len(images)}"
            )
        get = lambda i: images[i]
    if truth is not None and len(truth) <= top:
        raise ValueError(
            f"truth: expected boxes indexed by position (more than {top}), got {len(truth)}"
        )
    if names is not None and len(names) <= top:
        raise ValueError(
            f"names: expected labels indexed by position (more than {top}), got {len(names)}"
        )

    n = len(steps)
    cols = min(n, 4)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 3.9 * rows), squeeze=False)
    flat = list(axes.ravel())
    for extra in flat[n:]:
        extra.set_axis_off()
    for t, (ax, step) in enumerate(zip(flat, steps, strict=False)):
        image = np.asarray(get(step.index))
        if image.ndim == 3:
            image = image.mean(axis=-1)
        height, width = image.shape[:2]
        ax.imshow(image, cmap="gray", vmin=0, vmax=255)
        if truth is not None and truth[step.index] is not None:
            _box(ax, np.asarray(truth[step.index], float), edgecolor="tab:green", linewidth=1.5)
        for j, (box, score) in enumerate(zip(step.boxes, step.scores, strict=True)):
            dashed = bool(step.dropped[j])
            style = "--" if dashed else "-"
            if j == step.tracked:
                _box(ax, box, edgecolor="red", linewidth=2.0, linestyle=style)
                ax.text(box[0], box[1] - 4, f"{score:.2f}", color="red", fontsize=7)
            else:
                colour = "orange" if dashed else "yellow"
                _box(ax, box, edgecolor=colour, linewidth=1.0, linestyle=style)
        if inspection.final_step == t:
            box = inspection.final_box
            ax.text(box[0], box[3] + 10, "final", color="red", fontsize=7, va="top")
        if step.tracked >= 0:
            m = step.centers[step.tracked]
            ax.plot([m[0]], [m[1]], "o", color="white", markersize=3, label="tracked centre")
        earlier = _tracked_before(steps, t)
        if earlier:
            a = steps[earlier[-1]]
            line = _epipolar_line(P[a.index], P[step.index], np.asarray(a.centers[a.tracked]))
            segment = _segment_in(line, width, height) if np.any(line) else None
            if segment is not None:
                ax.plot(
                    segment[:, 0], segment[:, 1], "-", color="cyan", lw=1.0, label="epipolar line"
                )
        if len(earlier) >= 2:
            b, a = steps[earlier[-2]], steps[earlier[-1]]
            x = _transfer(
                P[b.index],
                P[a.index],
                P[step.index],
                np.asarray(b.centers[b.tracked]),
                np.asarray(a.centers[a.tracked]),
            )
            if np.all(np.isfinite(x)):
                ax.plot(
                    [x[0]], [x[1]], "x", color="magenta", markersize=8, mew=2,
                    label="transferred point",
                )  # fmt: skip
        ax.set_xlim(-0.5, width - 0.5)
        ax.set_ylim(height - 0.5, -0.5)
        label = f"image {names[step.index]}" if names is not None else f"position {step.index}"
        if step.move is None:
            action = f"stop ({inspection.stop})"
        else:
            action = f"{step.move} move {step.action_deg:+g} deg"
        ax.set_title(
            f"{t + 1}: {label}, {step.gamma_deg:g} deg\n{step.state}, {action}", fontsize=8
        )
        ax.set_axis_off()
    if title is None:
        verdict = "threat found" if inspection.final_step is not None else "no threat found"
        title = f"{verdict} (stop: {inspection.stop})"
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
