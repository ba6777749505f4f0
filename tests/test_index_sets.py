"""Index and time-code sets built without np.unique (which imports numpy.ma on the bake's path): sorted, distinct,
and the same as np.unique's on edge cases."""

from __future__ import annotations

import numpy as np
import pytest

from dqtool.animation import with_ancestors
from dqtool.io.usd.values import snap_time_codes


@pytest.mark.parametrize(
    "codes",
    [[], [3.0], [2.0, 1.0000000001, 1.0, -0.0, 3.5, 3.5], [5.25, 5.25, 5.25], list(np.linspace(0, 96, 121) * 1.25)],
)
def test_time_codes_are_sorted_distinct_and_snapped(codes):
    codes = np.asarray(codes, dtype=np.float64)
    nearest = np.round(codes)
    expected = np.unique(np.where(np.abs(codes - nearest) < 1e-6, nearest, np.round(codes, 9))) + 0.0
    got = snap_time_codes(codes)
    assert got.dtype == np.float64 and np.array_equal(got, expected)
    assert not np.signbit(got).any() or (got < 0).any()  # no negative zero


def test_ancestors_of_repeated_and_sibling_nodes():
    #        0
    #      /   \
    #     1     2
    #    / \     \
    #   3   4     5      6 (a second root)
    parents = np.array([-1, 0, 0, 1, 1, 2, -1])
    assert with_ancestors(parents, np.array([3, 4, 4, 3])).tolist() == [0, 1, 3, 4]
    assert with_ancestors(parents, np.array([5, 6])).tolist() == [0, 2, 5, 6]
    assert with_ancestors(parents, np.array([], dtype=np.int64)).tolist() == []
