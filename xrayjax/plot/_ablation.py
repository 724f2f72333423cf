"""Figure of the discount ablation of the paper's Table 1."""

from collections.abc import Sequence
from typing import Any

import numpy as np

_STYLES = (("-", "o"), ("--", "s"), (":", "^"), ("-.", "D"), ("-", "v"), ("--", "x"))


def discount_ablation_figure(
    discounts: Any,
    q: Any,
    next_state: Any,
    states: Sequence[str] | None = None,
    edges: Sequence[tuple[str, str]] | None = None,
    title: str | None = None,
):
    """The Q matrix and the next best view against the discount eta (eq. 3), as computed by
    `xrayjax.active.discount_ablation`: one panel per non-terminal state with Q(s, s') of each
    of its edges against eta, and a last panel with each state's next state against eta.

    **Arguments:**

    - `discounts`: `(D,)` values of eta.
    - `q`: `(D, S, S)` Q for each discount (rows s, columns s').
    - `next_state`: `(D, S)` index of each state's next best view.
    - `states`: the S state names (default: the paper's, in the order of its Table 1).
    - `edges`: the (s, s') moves (default `xrayjax.active.PAPER_EDGES`); a state whose only
      edge is to itself is terminal and has no panel.
    - `title`: the figure's title.

    **Returns:** the matplotlib `Figure`.
    """
    import matplotlib.pyplot as plt

    if states is None or edges is None:
        from xrayjax.active import _paper

        states = _paper.PAPER_STATES if states is None else states
        edges = _paper.PAPER_EDGES if edges is None else edges
    states = tuple(states)
    discounts = np.asarray(discounts, float)
    q = np.asarray(q, float)
    next_state = np.asarray(next_state)
    if discounts.ndim != 1 or discounts.shape[0] == 0:
        raise ValueError(f"discounts: expected a non-empty 1-D array, got shape {discounts.shape}")
    d, s = discounts.shape[0], len(states)
    if q.shape != (d, s, s):
        raise ValueError(
            f"q: expected shape {(d, s, s)} (discounts, states, states), got {q.shape}"
        )
    if next_state.shape != (d, s):
        raise ValueError(f"next_state: expected shape {(d, s)}, got {next_state.shape}")
    unknown = sorted({n for e in edges for n in e} - set(states))
    if unknown:
        raise ValueError(f"edges: unknown state(s) {unknown}; expected names from {states}")
    moves = {a: [b for x, b in edges if x == a] for a in states}
    open_states = [a for a in states if any(b != a for b in moves[a])]

    panels = len(open_states) + 1
    cols = min(3, panels)
    rows = -(-panels // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.7 * cols, 3.0 * rows), squeeze=False)
    flat = list(axes.ravel())
    for ax, a in zip(flat, open_states, strict=False):
        i = states.index(a)
        for k, b in enumerate(moves[a]):
            line, marker = _STYLES[k % len(_STYLES)]
            ax.plot(
                discounts,
                q[:, i, states.index(b)],
                linestyle=line,
                marker=marker,
                markersize=7 - k,
                fillstyle="none",
                label=f"-> {b}",
            )
        ax.set_title(f"Q({a}, s')", fontsize=9)
        ax.set_xlabel("discount eta")
        ax.set_ylim(-5, 105)
        ax.legend(fontsize=7)
    ax = flat[len(open_states)]
    rows_idx = [states.index(a) for a in open_states]
    grid = next_state[:, rows_idx].T
    ax.imshow(grid, cmap="tab10", vmin=0, vmax=9, aspect="auto")
    for r, i in enumerate(rows_idx):
        for c in range(d):
            ax.text(c, r, states[int(next_state[c, i])], ha="center", va="center", fontsize=6)
    step = max(1, d // 6)
    ax.set_xticks(range(0, d, step), [f"{v:g}" for v in discounts[::step]])
    ax.set_yticks(range(len(open_states)), open_states)
    ax.set_xlabel("discount eta")
    ax.set_title("next best view", fontsize=9)
    for extra in flat[panels:]:
        extra.set_axis_off()
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
