"""Tightening as methods of the sets: Polytope/Box.tighten and TimeVaryingSet.tighten."""

from __future__ import annotations

import numpy as np
import pytest

from mgmpc.errors import DimensionError, EmptySetError
from mgmpc.invariant import ImplicitTube
from mgmpc.sets import Box, Polytope, TimeVaryingSet, TimeWindow, tightened_rhs


def test_box_minus_mapped_box_by_hand() -> None:
    # U = [-3, 3]^2, K = [[1, 2], [0, -1]], Q = [-0.1, 0.1]^2: |K Q|_i = (0.3, 0.1)
    U = Box([-3.0, -3.0], [3.0, 3.0], name="U")
    out = U.tighten(Box([-0.1, -0.1], [0.1, 0.1]), [[1.0, 2.0], [0.0, -1.0]])
    assert isinstance(out, Box)
    np.testing.assert_allclose(out.ub, [2.7, 2.9])
    np.testing.assert_allclose(out.lb, [-2.7, -2.9])


def test_polytope_tighten_equals_pontryagin_difference() -> None:
    P = Polytope([[1, 1], [-1, 0], [0, -1]], [2.0, 0.0, 0.0])  # triangle
    Q = Box([-0.1, -0.2], [0.1, 0.2])
    T = P.tighten(Q)
    np.testing.assert_allclose(T.h, [2.0 - 0.3, -0.1, -0.2])
    assert T.equals(P.pontryagin_difference(Q))
    assert not isinstance(T, Box)


def test_inactive_rows_stay_inactive_and_empty_results_raise() -> None:
    X = Box([0.0, -np.inf], [1.0, np.inf])
    T = X.tighten(Box([-0.1, -5.0], [0.1, 5.0]))
    np.testing.assert_allclose([T.lb[0], T.ub[0]], [0.1, 0.9])
    assert T.ub[1] == np.inf and T.lb[1] == -np.inf
    with pytest.raises(EmptySetError, match="empty"):
        X.tighten(Box([-0.6, 0.0], [0.6, 0.0]))
    with pytest.raises(EmptySetError, match="empty"):
        Polytope([[1, 0], [-1, 0]], [1.0, 0.0]).tighten(Box([-0.6, 0.0], [0.6, 0.0]))


def test_tightened_rhs_bad_input() -> None:
    H, h = np.eye(2), np.ones(2)
    with pytest.raises(DimensionError, match="R\\^2"):
        tightened_rhs(H, h, Box([-1.0], [1.0]), None, "t")
    with pytest.raises(DimensionError, match="shape"):
        tightened_rhs(H, h, Box([-1.0], [1.0]), np.ones((3, 1)), "t")
    with pytest.raises(EmptySetError, match="non-empty subtrahend"):
        tightened_rhs(H, h, Polytope([[1.0, 0.0], [-1.0, 0.0]], [-1.0, 0.0]), None, "t")


def _corridor() -> TimeVaryingSet:
    X = Box([0.0, -1.0], [10.0, 1.0])
    return TimeVaryingSet(X, [TimeWindow(2.0, 3.0, Box([-np.inf, 0.4], [np.inf, np.inf])),
                              TimeWindow(5.0, 6.0, Polytope([[1.0, 1.0]], [5.0]))], name="X")


def test_time_varying_tighten_base_and_windows_by_hand() -> None:
    Om = Box([-0.1, -0.2], [0.1, 0.2])
    T = _corridor().tighten(Om)
    np.testing.assert_allclose([T.base.lb, T.base.ub], [[0.1, -0.8], [9.9, 0.8]])
    w0, w1 = T.windows
    assert isinstance(w0.set, Box) and w0.set.lb[1] == pytest.approx(0.6)  # obstacle grows
    assert (w0.t_start, w0.t_end, w1.t_start) == (2.0, 3.0, 5.0)
    np.testing.assert_allclose(w1.set.h, [5.0 - 0.3])
    # the same as the Pontryagin difference of each piece
    ref = _corridor().pontryagin_difference(Om)
    for t in (0.0, 2.5, 5.5):
        assert T.at(t).equals(ref.at(t))


def test_time_varying_tighten_by_an_implicit_tube_never_builds_it() -> None:
    AK = np.array([[0.5, 0.1], [0.0, 0.6]])
    tube = ImplicitTube(AK, Box([-0.02, -0.02], [0.02, 0.02]), 0.04, 7)
    T = _corridor().tighten(tube)
    assert not tube.is_built
    assert T.at(2.5).equals(_corridor().pontryagin_difference(tube.explicit()).at(2.5), tol=1e-8)


def test_time_varying_tighten_names_the_emptied_piece() -> None:
    with pytest.raises(EmptySetError, match=r"time window 0 \(\[2, 3\] s\)"):
        _corridor().tighten(Box([-0.1, -0.35], [0.1, 0.35]))  # window 0 left with py >= 0.75 > 0.65
    with pytest.raises(EmptySetError, match="tightened base empty"):
        _corridor().tighten(Box([-6.0, -0.1], [6.0, 0.1]))
