"""The HiGHS wrapper agrees with scipy's linprog and normalises every status."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from mgmpc.lp import FixedLP, solve_lp


def _random_lp(rng: np.random.Generator, m: int, n: int) -> tuple[np.ndarray, ...]:
    A = rng.normal(size=(m, n))
    b = rng.uniform(0.5, 2.0, size=m)  # 0 is strictly feasible
    c = rng.normal(size=n)
    return A, b, c


@pytest.mark.parametrize("seed", range(6))
def test_agrees_with_linprog_on_random_lps(seed: int) -> None:
    rng = np.random.default_rng(seed)
    A, b, c = _random_lp(rng, 12, 4)
    bounds = [(-3.0, 3.0)] * 4
    ref = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs")
    got = solve_lp(c, A, b, bounds=bounds)
    assert got.status == "optimal" and ref.status == 0
    assert got.fun == pytest.approx(ref.fun, abs=1e-8)
    assert np.all(A @ got.x <= b + 1e-8)
    mx = solve_lp(c, A, b, bounds=bounds, maximize=True)
    ref_max = linprog(-c, A_ub=A, b_ub=b, bounds=bounds, method="highs")
    assert mx.fun == pytest.approx(-ref_max.fun, abs=1e-8)
    sparse = solve_lp(c, sp.csr_matrix(A), b, bounds=bounds)
    assert sparse.fun == pytest.approx(ref.fun, abs=1e-8)


def test_statuses_are_normalised() -> None:
    # infeasible: x <= -1 and x >= 1
    inf = solve_lp([1.0], [[1.0], [-1.0]], [-1.0, -1.0], bounds=[(None, None)])
    assert inf.status == "infeasible" and inf.x is None and inf.fun == np.inf and not inf.success
    # unbounded: min -x, x >= 0
    unb = solve_lp([-1.0], None, None, bounds=None)
    assert unb.status == "unbounded" and unb.fun == -np.inf
    # a maximisation reports the signs of its own sense
    assert solve_lp([1.0], None, None, bounds=None, maximize=True).fun == np.inf
    assert solve_lp([1.0], [[1.0], [-1.0]], [-1.0, -1.0], bounds=[(None, None)],
                    maximize=True).fun == -np.inf
    # equalities and the default bound x >= 0 (scipy's convention)
    eq = solve_lp([1.0, 1.0], A_eq=[[1.0, -1.0]], b_eq=[2.0])
    assert eq.status == "optimal" and eq.x == pytest.approx([2.0, 0.0])
    assert isinstance(inf.raw_status, str) and inf.raw_status


def test_an_undecided_or_failed_presolve_is_solved_again_without_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """scipy's status 4 ("unbounded or infeasible" from presolve, or numerical trouble): the
    wrapper solves the LP again with presolve off and reports that answer."""
    import mgmpc.lp as lp_mod

    real = lp_mod._result
    seen: list[str] = []

    def first_fails(h: object, hs: object, maximize: bool) -> lp_mod.LPResult:
        seen.append(h.getOptionValue("presolve")[1] if isinstance(  # type: ignore[attr-defined]
            h.getOptionValue("presolve"), tuple) else str(h.getOptionValue("presolve")))  # type: ignore[attr-defined]
        if len(seen) == 1:
            return lp_mod.LPResult("error", None, float("nan"), "Solve error")
        return real(h, hs, maximize)

    monkeypatch.setattr(lp_mod, "_result", first_fails)
    got = solve_lp([-1.0, 0.0], [[1.0, 0.0]], [5.0], bounds=[(None, None), (0, 1)])
    assert got.status == "optimal" and got.fun == pytest.approx(-5.0)
    assert len(seen) == 2 and "off" in seen[1] and "off" not in seen[0]


def test_fixed_lp_changes_objectives_over_one_polytope() -> None:
    rng = np.random.default_rng(3)
    A, b, _ = _random_lp(rng, 20, 3)
    lp = FixedLP(np.vstack([A, np.eye(3)]), np.r_[np.full(20, -np.inf), -np.ones(3)],
                 np.r_[b, np.ones(3)])
    for _ in range(5):
        c = rng.normal(size=3)
        ref = linprog(-c, A_ub=np.vstack([A, np.eye(3), -np.eye(3)]),
                      b_ub=np.r_[b, np.ones(3), np.ones(3)], bounds=[(None, None)] * 3)
        got = lp.maximise(c)
        assert got.status == "optimal" and got.fun == pytest.approx(-ref.fun, abs=1e-8)
    assert lp.solves == 5
    # an unbounded direction of an unbounded polytope
    half = FixedLP(np.array([[1.0, 0.0]]), np.array([-np.inf]), np.array([1.0]))
    assert half.maximise([0.0, 1.0]).status == "unbounded"
    assert half.maximise([1.0, 0.0]).fun == pytest.approx(1.0)
