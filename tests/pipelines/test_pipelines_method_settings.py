"""A recipe's D move (nd_move) reaches the loop of every row, and a bad one is refused."""

import pytest

from xrayjax import active, pipelines

SETTINGS = {
    "plain": {"score_threshold": 2.0, "pose_max_distance": 0.5, "nd_move": "spread"},
    "G": {
        "score_threshold": 1.0,
        "pose_max_distance": 0.7,
        "eps0": 12.0,
        "eps1": 30.0,
        "center": "box",
        "nd_move": "new",
    },
}


def test_each_row_takes_its_tables_nd_move():
    assert pipelines.method_from_settings("Q", "q", False, SETTINGS).loop.nd_move == "spread"
    assert pipelines.method_from_settings("Q+G", "q", True, SETTINGS).loop.nd_move == "new"


def test_a_table_without_nd_move_takes_the_loops_default():
    plain = {k: v for k, v in SETTINGS["plain"].items() if k != "nd_move"}
    method = pipelines.method_from_settings("Q", "q", False, {**SETTINGS, "plain": plain})
    assert method.loop.nd_move == active.PaperLoopConfig().nd_move


def test_a_bad_nd_move_is_refused_naming_the_field():
    bad = {**SETTINGS, "plain": {**SETTINGS["plain"], "nd_move": "sideways"}}
    with pytest.raises(ValueError, match="nd_move: expected one of"):
        pipelines.method_from_settings("Q", "q", False, bad)
