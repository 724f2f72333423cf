"""The confusion matrix of estimated against true labels."""

import itertools

import numpy as np
import pytest

from xrayjax.evaluation import confusion_matrix

STATES = ("DE1", "D1", "DE2", "D2", "ND", "GP")


def test_hand_computed():
    true = ["GP", "GP", "D1", "DE1", "D1"]
    est = ["GP", "ND", "D1", "D1", "GP"]
    got = confusion_matrix(true, est, ("D1", "DE1", "GP", "ND"))
    want = np.array([[1, 0, 1, 0], [1, 0, 0, 0], [0, 0, 1, 1], [0, 0, 0, 0]])
    np.testing.assert_array_equal(got, want)
    assert got.dtype == np.int64


@pytest.mark.parametrize("seed", range(5))
def test_against_a_brute_force_count(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 60))
    labels = list(STATES)
    true = [labels[i] for i in rng.integers(0, 5, n)]  # ND never true
    est = [labels[i] for i in rng.integers(0, 6, n)]
    got = confusion_matrix(true, est, labels)
    assert got.shape == (6, 6) and got.sum() == n
    for (i, a), (j, b) in itertools.product(enumerate(labels), repeat=2):
        assert got[i, j] == sum(t == a and e == b for t, e in zip(true, est, strict=True))
    # rows are the true counts, columns the estimated counts
    np.testing.assert_array_equal(got.sum(axis=1), [true.count(s) for s in labels])
    np.testing.assert_array_equal(got.sum(axis=0), [est.count(s) for s in labels])
    assert np.trace(got) == sum(t == e for t, e in zip(true, est, strict=True))
    # relabelling permutes rows and columns
    order = rng.permutation(6)
    np.testing.assert_array_equal(
        confusion_matrix(true, est, [labels[k] for k in order]), got[np.ix_(order, order)]
    )


def test_any_hashable_labels():
    got = confusion_matrix([0, 1, 1, 2], np.array([0, 1, 2, 2]), [0, 1, 2])
    np.testing.assert_array_equal(got, [[1, 0, 0], [0, 1, 1], [0, 0, 1]])
    np.testing.assert_array_equal(confusion_matrix([], [], ["GP"]), [[0]])


def test_errors_name_the_argument():
    with pytest.raises(ValueError, match="true, estimated: expected the same length, got 2 and 1"):
        confusion_matrix(["GP", "D1"], ["GP"], STATES)
    with pytest.raises(ValueError, match=r"true: labels 'X' are not among labels"):
        confusion_matrix(["GP", "X"], ["GP", "GP"], STATES)
    with pytest.raises(ValueError, match=r"estimated: labels 'Q', 'Z' are not among labels"):
        confusion_matrix(["GP", "GP", "GP"], ["Z", "Q", "GP"], STATES)
    with pytest.raises(ValueError, match="labels: expected at least one label"):
        confusion_matrix([], [], [])
    with pytest.raises(ValueError, match="labels: expected distinct labels, 'GP' occurs twice"):
        confusion_matrix(["GP"], ["GP"], ["GP", "D1", "GP"])
