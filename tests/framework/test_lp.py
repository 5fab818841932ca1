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


def _random_polytope(rng: np.random.Generator, m: int, n: int) -> tuple[np.ndarray, ...]:
    A = rng.normal(size=(m, n))
    lo = -rng.uniform(0.5, 2.0, size=m)  # 0 is strictly inside
    hi = rng.uniform(0.5, 2.0, size=m)
    lo[rng.random(m) < 0.3] = -np.inf  # some one-sided rows
    return A, lo, hi


@pytest.mark.parametrize("seed", range(5))
def test_the_implied_box_contains_every_vertex(seed: int) -> None:
    from mgmpc.lp import implied_box

    rng = np.random.default_rng(seed)
    A, lo, hi = _random_polytope(rng, 14, 4)
    A = np.vstack([A, np.eye(4)[:2]])  # two variables boxed directly, the others by rows
    lo, hi = np.r_[lo, -1.0, -2.0], np.r_[hi, 1.0, 2.0]
    ylo, yhi = implied_box(A, lo, hi)
    lp = FixedLP(A, lo, hi)
    for k in range(4):
        for sgn in (1.0, -1.0):
            r = lp.maximise(sgn * np.eye(4)[k])
            assert r.status == "optimal"
            assert ylo[k] - 1e-9 <= r.x[k] <= yhi[k] + 1e-9  # the extreme points lie inside
    assert np.all(ylo[:2] >= [-1.0, -2.0]) and np.all(yhi[:2] <= [1.0, 2.0])  # the direct box
    assert np.all(np.isfinite(ylo)) and np.all(np.isfinite(yhi))


def test_a_coupled_system_of_equalities_is_bounded_through_its_inverse() -> None:
    """y1 = y0 + y1' ... : no row bounds y0 or y1 alone; the two equalities together do."""
    from mgmpc.lp import implied_box

    # y0 + y1 - y2 = 0, y0 - y1 - y3 = 0, |y2| <= 1, |y3| <= 3  =>  |y0| <= 2, |y1| <= 2
    A = np.array([[1.0, 1.0, -1.0, 0.0], [1.0, -1.0, 0.0, -1.0],
                  [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    lo, hi = np.array([0.0, 0.0, -1.0, -3.0]), np.array([0.0, 0.0, 1.0, 3.0])
    ylo, yhi = implied_box(A, lo, hi)
    assert np.all(yhi[:2] >= 2.0) and np.all(ylo[:2] <= -2.0)  # contains the true box
    assert np.all(yhi[:2] <= 4.0 + 1e-6) and np.all(ylo[:2] >= -4.0 - 1e-6)  # |pinv| |r|
    # a free direction stays unbounded: y0 - y1 alone is not pinned
    ylo2, yhi2 = implied_box(A[[0, 2, 3]], lo[[0, 2, 3]], hi[[0, 2, 3]])
    assert ylo2[0] == -np.inf and yhi2[1] == np.inf


@pytest.mark.parametrize("seed", range(5))
def test_dual_bounds_bound_the_maximum_at_other_bounds(seed: int) -> None:
    """Multipliers found at one set of row bounds give an upper bound of the maximum at any
    other (equal to it where the basis stays optimal), without an LP."""
    from mgmpc.lp import DualBounds, implied_box

    rng = np.random.default_rng(seed)
    A, lo, hi = _random_polytope(rng, 16, 4)
    C = rng.normal(size=(5, 4))
    lp = FixedLP(A, lo, hi)
    L = []
    for c in C:
        assert lp.maximise(c).status == "optimal"
        L.append(lp.row_duals())
    big = implied_box(A, lo - 1.0, hi + 1.0)  # contains every polytope below
    db = DualBounds(A, C, np.vstack(L), big)
    assert db.upper(lo, hi) == pytest.approx([lp.maximise(c).fun for c in C], abs=1e-7)
    for _ in range(4):
        lo2 = np.where(np.isfinite(lo), lo - rng.uniform(0, 1, size=lo.size), -np.inf)
        hi2 = hi + rng.uniform(-0.4, 1.0, size=hi.size)
        other = FixedLP(A, lo2, hi2)
        ub = db.upper(lo2, hi2)
        for c, u in zip(C, ub, strict=True):
            r = other.maximise(c)
            assert r.status == "optimal" and r.fun <= u + 1e-9
    # a multiplier on a bound that becomes infinite: no bound
    hi3 = hi.copy()
    j = int(np.argmax(np.vstack(L)[0]))  # an active upper bound of the first objective
    assert L[0][j] > 0
    hi3[j] = np.inf
    assert np.isinf(db.upper(lo, hi3)[0])


def test_a_dual_residual_on_an_unbounded_variable_gives_no_bound() -> None:
    from mgmpc.lp import DualBounds

    A = np.array([[1.0, 0.0], [0.0, 1.0]])
    lam = np.array([[1.0, 0.0]])  # c = (1, 1e-3): y2's part is left over (mu = 1e-3)
    box = (np.array([-1.0, -np.inf]), np.array([1.0, np.inf]))
    db = DualBounds(A, np.array([[1.0, 1e-3]]), lam, box)
    assert db.upper(np.array([-1.0, -5.0]), np.array([1.0, 5.0]))[0] == np.inf
    tight = (np.array([-1.0, -5.0]), np.array([1.0, 5.0]))  # a box for these bounds
    got = db.upper(np.array([-1.0, -5.0]), np.array([1.0, 5.0]), tight)[0]
    assert got == pytest.approx(1.0 + 5e-3, rel=1e-6) and got >= 1.0 + 5e-3


def test_a_restarted_fixed_lp_answers_as_a_new_one() -> None:
    rng = np.random.default_rng(7)
    A, lo, hi = _random_polytope(rng, 12, 4)
    C = rng.normal(size=(6, 4))
    lp = FixedLP(A, lo, hi)
    first = [lp.maximise(c) for c in C]
    lp.maximise(np.zeros(4))
    lp.restart()
    again = [lp.maximise(c) for c in C]
    for a, b in zip(first, again, strict=True):
        assert (a.status, a.fun) == (b.status, b.fun) and np.array_equal(a.x, b.x)
