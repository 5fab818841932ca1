"""The window-activity rule has one owner: the time-varying set (issue 12, deliverable 3)."""

from __future__ import annotations

import numpy as np

from mgmpc.build import load
from mgmpc.sets import Box, TimeVaryingSet, TimeWindow
from mgmpc.sets.timevarying import within
from mgmpc.transcription import Transcription


def _set() -> TimeVaryingSet:
    return TimeVaryingSet(Box([-1.0], [1.0]), [TimeWindow(1.0, 2.0, Box([0.5], [1.0])),
                                              TimeWindow(3.0, np.inf, Box([-1.0], [0.0]))])


def test_row_intervals_are_the_windows_widened_by_the_tolerance() -> None:
    lo, hi = _set().row_intervals(0.1)
    assert lo.tolist() == [-np.inf, -np.inf, 0.9, 0.9, 2.9, 2.9]
    assert hi.tolist() == [np.inf, np.inf, 2.1, 2.1, np.inf, np.inf]


def test_rhs_active_and_intervals_agree_at_the_ends() -> None:
    S = _set()
    times = np.array([0.0, 1.0 - 2e-9, 1.0 - 5e-10, 2.0 + 5e-10, 2.0 + 2e-9, 3.0, 10.0])
    lo, hi = S.row_intervals()
    rhs = S.rhs(times)
    for k, t in enumerate(times):
        act = within(t, lo, hi)
        assert np.array_equal(np.isfinite(rhs[k]), act)
        assert [bool(w.active(t)) for w in S.windows] == [bool(act[2]), bool(act[4])]
    assert np.isfinite(rhs[:, 2]).tolist() == [False, False, True, True, False, False, False]


def test_transcription_rows_read_the_sets_intervals() -> None:
    """The flat rows of a transcription with windows carry the sets' own intervals."""
    tr = Transcription(load("robot").problem.graph())
    win = np.isfinite(tr.tv.t_lo)
    assert win.any()
    starts = {w.interval()[0] for s in tr.graph.segments for w in s.state_set.windows}
    assert set(tr.tv.t_lo[win].tolist()) <= starts
