"""One reused HiGHS instance and LP families solve each LP as a new instance would: the same
status, value and point, bit for bit."""

from __future__ import annotations

from typing import Any

import highspy
import numpy as np
import pytest

import mgmpc.lp as lp
from mgmpc.lp import FeasibilityLP, LPResult, feasibility_lp, solve_lp


def _fresh(c: np.ndarray, A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray,
           maximize: bool = False) -> LPResult:
    """The reference: a new Highs instance per LP, the model passed as a HighsLp."""
    h = lp.quiet_highs()
    m = highspy.HighsLp()
    m.num_col_, m.num_row_ = c.shape[0], b.shape[0]
    m.col_cost_, m.col_lower_, m.col_upper_ = c, lo, hi
    m.row_lower_, m.row_upper_ = np.full(b.shape, -np.inf), b
    cols, rows = np.nonzero(A.T)
    m.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    m.a_matrix_.start_ = np.searchsorted(cols, np.arange(c.shape[0] + 1)).astype(np.int32)
    m.a_matrix_.index_ = rows.astype(np.int32)
    m.a_matrix_.value_ = A[rows, cols]
    m.sense_ = highspy.ObjSense.kMaximize if maximize else highspy.ObjSense.kMinimize
    h.passModel(m)
    h.run()
    res = lp._result(h, highspy, maximize)
    if res.status == "error" or h.getModelStatus() == highspy.HighsModelStatus.kUnboundedOrInfeasible:
        h.setOptionValue("presolve", "off")
        h.clearSolver()
        h.run()
        res = lp._result(h, highspy, maximize)
    return res


def _same(a: LPResult, b: LPResult) -> bool:
    return (a.status == b.status and a.raw_status == b.raw_status
            and (a.fun == b.fun or (np.isnan(a.fun) and np.isnan(b.fun)))
            and ((a.x is None and b.x is None)
                 or (a.x is not None and b.x is not None and np.array_equal(a.x, b.x))))


def _lps(seed: int, count: int) -> list[tuple[np.ndarray, ...]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        n, m = int(rng.integers(1, 6)), int(rng.integers(1, 10))
        A = rng.standard_normal((m, n))
        b = rng.standard_normal(m) * rng.choice([0.1, 1.0, 10.0])
        lo = np.where(rng.random(n) < 0.5, -np.inf, -rng.random(n))
        hi = np.where(rng.random(n) < 0.5, np.inf, rng.random(n))
        out.append((rng.standard_normal(n), A, b, lo, hi))
    return out


def test_the_reused_instance_answers_as_a_new_one_for_every_status() -> None:
    statuses = set()
    for k, (c, A, b, lo, hi) in enumerate(_lps(0, 300)):
        maximize = k % 2 == 1
        got = solve_lp(c, A, b, bounds=list(zip(lo, hi, strict=True)), maximize=maximize)
        assert _same(got, _fresh(c, A, b, lo, hi, maximize)), k
        statuses.add(got.status)
    assert statuses == {"optimal", "infeasible", "unbounded"}


def test_after_the_retry_without_presolve_the_next_lp_is_solved_with_presolve(monkeypatch) -> None:
    """The retry of an LP that presolve cannot decide turns presolve off on the shared instance;
    it must be on again for the next LP (forced here: the first answer reads as an error)."""
    calls = {"n": 0}
    real = lp._result

    def first_is_an_error(h, hs, maximize):  # noqa: ANN001, ANN202
        calls["n"] += 1
        if calls["n"] == 1:
            assert h.getOptionValue("presolve")[1] == "choose"
            return LPResult("error", None, float("nan"), "forced")
        assert h.getOptionValue("presolve")[1] == "off"  # the retry runs without presolve
        return real(h, hs, maximize)

    c, A, b, lo, hi = _lps(1, 1)[0]
    monkeypatch.setattr(lp, "_result", first_is_an_error)
    res = solve_lp(c, A, b, bounds=list(zip(lo, hi, strict=True)))
    monkeypatch.setattr(lp, "_result", real)
    assert calls["n"] == 2 and res.status != "error"
    assert lp._shared_highs().getOptionValue("presolve")[1] == "choose"
    c2, A2, b2, lo2, hi2 = _lps(2, 1)[0]
    assert _same(solve_lp(c2, A2, b2, bounds=list(zip(lo2, hi2, strict=True))),
                 _fresh(c2, A2, b2, lo2, hi2))


def _feasibility_family(seed: int) -> tuple[Any, ...]:
    """A random FeasibilityLP with its rows, and the generator for its right-hand sides."""
    rng = np.random.default_rng(seed)
    n = 4
    E = rng.standard_normal((2, n))
    soft = [(rng.standard_normal((5, n)), rng.uniform(0.5, 1.0, 5))]
    hard = [(np.vstack([np.eye(n), -np.eye(n)]), np.ones(2 * n))]
    return rng, n, E, soft, hard, FeasibilityLP(n, E, soft=soft, hard=hard)


@pytest.mark.parametrize("interleave", [False, True])
def test_a_feasibility_family_gives_the_single_lps_answers(interleave: bool) -> None:
    rng, n, E, soft, hard, fam = _feasibility_family(3)
    residuals = []
    for k in range(12):
        e = rng.standard_normal(2) * (0.1 if k % 3 else 10.0)
        y, r = fam.solve(e)
        y_ref, r_ref = feasibility_lp(n, E, e, soft=soft, hard=hard)
        assert r == r_ref and y is not None and y_ref is not None and np.array_equal(y, y_ref)
        residuals.append(r)
        if interleave:  # another LP on the shared instance between two of the family
            solve_lp([1.0], [[1.0]], [2.0], bounds=[(-1.0, None)])
    assert min(residuals) == 0.0 and max(residuals) > 0.1  # both outcomes were met


def test_a_family_with_contradicting_hard_rows_has_no_point() -> None:
    fam = FeasibilityLP(1, np.array([[1.0]]), hard=[(np.array([[1.0], [-1.0]]), np.array([-1.0, -1.0]))])
    for e in (0.0, 3.0):
        assert fam.solve(np.array([e])) == (None, float("inf"))


def test_a_warm_started_feasibility_family_gives_the_same_residuals() -> None:
    """warm=True starts from the previous solve's basis: the optimal residual is that of a new
    LP (the point may be another optimal one, but it has that residual)."""
    rng, n, E, soft, hard, fam = _feasibility_family(4)
    residuals = []
    for k in range(12):
        e = rng.standard_normal(2) * (0.1 if k % 3 else 10.0)
        y, r = fam.solve(e, warm=True)
        _, r_ref = feasibility_lp(n, E, e, soft=soft, hard=hard)
        assert r == pytest.approx(r_ref, abs=1e-9) and y is not None
        resid = max(np.max(np.abs(E @ y - e)), np.max(soft[0][0] @ y - soft[0][1]), 0.0)
        assert resid == pytest.approx(r, abs=1e-9)  # y attains the residual
        assert np.all(hard[0][0] @ y <= hard[0][1] + 1e-9)
        residuals.append(r)
    assert min(residuals) == 0.0 and max(residuals) > 0.1
