"""Scenario trees (issue 14): the leaf -> coarse link carries the leaf's disturbance, and the
shifted candidate for trees (realised branch, subtree reuse, re-branched last level)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest

import mgmpc.controller as controller_module
from mgmpc import Box, Controller, Problem, QuadraticCost, Stage
from mgmpc.build import BuiltProblem
from mgmpc.errors import ConfigError, DimensionError
from mgmpc.model import Model
from mgmpc.plugins.backends.casadi_nlp import CasadiBackend
from mgmpc.plugins.schemes.scenario_tree import ScenarioTreeScheme
from mgmpc.shift import realised_combination, repair, shifted_candidate

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
FEAS = 1e-6


@pytest.fixture(scope="module")
def solved(example_problem) -> tuple[BuiltProblem, Controller, Any, np.ndarray]:  # noqa: ANN001
    built = example_problem("robot_scenario.toml")
    ctrl = built.controller()
    r = ctrl.step(built.x0, 0.0)
    assert r.success
    x_nom = ctrl.graph.root.model.f(built.x0, r.u)
    return built, ctrl, r, x_nom


def _realisations(ctrl: Controller) -> np.ndarray:
    return np.asarray(ctrl.graph.root.tree.realisations, float)


# ---------------------------------------------------------------- (a) the leaf's disturbance
def test_exact_shift_rows_carry_the_leaf_disturbance(
        solved: tuple[BuiltProblem, Controller, Any, np.ndarray]) -> None:
    """Along a leaf the realisation is held, so the successor of its switch state that the
    exact-shift rows project is ``f(x(N), u(N)) + d``; evaluated at an arbitrary ``w``."""
    _, ctrl, _, _ = solved
    tr, g = ctrl.transcription, ctrl.graph
    w = np.random.default_rng(0).normal(size=tr.nw)
    gv = tr.constraints(w, np.zeros(4))
    trajs = tr.unpack(w)
    checked = 0
    for b in tr.blocks:
        seg = g.segments[b.segment]
        if b.kind != "exact-shift" or seg.link != "project":
            continue
        leaf = g.segments[seg.parent]  # type: ignore[index]
        (Xp, Up), (X, U) = trajs[seg.parent], trajs[b.segment]  # type: ignore[index]
        xs = leaf.model.f(Xp[:, -1], Up[:, -1]) + leaf.disturbance
        z1, v1 = seg.projection(xs, w[tr.layouts[b.segment].W])  # type: ignore[misc]
        expected = np.concatenate([X[:, 1] - z1, U[:, 1] - v1])
        np.testing.assert_allclose(gv[b.start:b.start + b.size], expected, atol=1e-12)
        checked += int(np.any(leaf.disturbance != 0))
    assert checked == 6  # the six leaves whose last realisation is not the zero one


def test_switch_input_absorbs_the_leaf_disturbance(
        solved: tuple[BuiltProblem, Controller, Any, np.ndarray]) -> None:
    """In the solved OCP the detailed successor of every leaf's switch state, with the leaf's
    disturbance, projects onto the coarse copy's second node."""
    _, ctrl, r, _ = solved
    tr, g = ctrl.transcription, ctrl.graph
    trajs = tr.unpack(r.w)
    for i, seg in enumerate(g.segments):
        if seg.link == "project" and seg.exact_shift:
            leaf = g.segments[seg.parent]  # type: ignore[index]
            Xp, Up = trajs[seg.parent]  # type: ignore[index]
            vx_next = leaf.model.f(Xp[:, -1], Up[:, -1])[[1, 3]] + leaf.disturbance[[1, 3]]
            np.testing.assert_allclose(trajs[i][1][:, 1], vx_next, atol=FEAS)


# ---------------------------------------------------------------- (b) the candidate for trees
@pytest.mark.parametrize("lam", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, 0.5, 0], [0, 0.3, 0.7]])
def test_candidate_is_feasible_inside_the_hull_of_the_realisations(
        solved: tuple[BuiltProblem, Controller, Any, np.ndarray], lam: list[float]) -> None:
    _, ctrl, r, x_nom = solved
    tr = ctrl.transcription
    x1 = x_nom + np.asarray(lam) @ _realisations(ctrl)
    cand = shifted_candidate(tr, r.w, 0.0, x_meas=x1)
    assert cand.failures == []
    assert float(tr.violation(cand.w, x1, 0.5).max()) <= FEAS


def test_candidate_reuses_the_subtree_of_the_realised_branch(
        solved: tuple[BuiltProblem, Controller, Any, np.ndarray]) -> None:
    _, ctrl, r, x_nom = solved
    tr, g = ctrl.transcription, ctrl.graph
    D = _realisations(ctrl)
    by_branch = {s.tree.branch: i for i, s in enumerate(g.segments) if s.stage == 0}
    old, new = tr.unpack(r.w), tr.unpack(shifted_candidate(tr, r.w, 0.0, x_meas=x_nom + D[1]).w)
    # the new root is the old node of branch 1: its state is the measurement, its input is reused
    np.testing.assert_allclose(new[0][0][:, 0], x_nom + D[1], atol=1e-7)
    np.testing.assert_allclose(new[0][1][:, 0], old[by_branch[(1,)]][1][:, 0], atol=1e-12)
    for k in range(3):  # the new level-1 nodes are the old level-2 nodes below branch 1
        np.testing.assert_allclose(new[by_branch[(k,)]][0][:, 0], old[by_branch[(1, k)]][0][:, 0],
                                   atol=1e-12)


def test_candidate_outside_the_hull_says_why(
        solved: tuple[BuiltProblem, Controller, Any, np.ndarray]) -> None:
    _, ctrl, r, x_nom = solved
    tr = ctrl.transcription
    x1 = x_nom + 1.2 * _realisations(ctrl)[1]
    cand = shifted_candidate(tr, r.w, 0.0, x_meas=x1)
    assert len(cand.failures) == 1
    assert "is no convex combination of the realisations" in cand.failures[0]
    assert "distance 0.01" in cand.failures[0]
    assert float(tr.violation(cand.w, x1, 0.5).max()) == pytest.approx(0.01, abs=1e-6)


def test_candidate_without_a_measurement_assumes_the_nominal_plant(
        solved: tuple[BuiltProblem, Controller, Any, np.ndarray]) -> None:
    _, ctrl, r, x_nom = solved
    cand = shifted_candidate(ctrl.transcription, r.w, 0.0)
    assert cand.failures == []
    np.testing.assert_allclose(cand.x_next, x_nom, atol=1e-8)
    assert float(ctrl.transcription.violation(cand.w, x_nom, 0.5).max()) <= FEAS


def test_realised_combination(example_problem) -> None:  # noqa: ANN001
    lin = example_problem("robot_scenario.toml").problem.first_model
    D = np.array([[0, 0, 0, 0], [0, 0.05, 0, 0.05], [0, -0.05, 0, -0.05]], float)
    lam, gap = realised_combination(lin, D, 0.25 * D[1] + 0.75 * D[2])
    assert gap <= 1e-12
    np.testing.assert_allclose(lam @ D, 0.25 * D[1] + 0.75 * D[2], atol=1e-12)
    assert np.all(lam >= 0) and lam.sum() == pytest.approx(1.0)
    lam, gap = realised_combination(lin, D, np.array([0, 0.06, 0, 0.06]))
    assert gap == pytest.approx(0.01)
    pend = _pendulum()
    lam, gap = realised_combination(pend, np.array([[0, 0.02], [0, -0.02]]), np.array([0, 0.01]))
    np.testing.assert_allclose(lam, [1, 0])  # nonlinear: the nearest realisation only
    assert gap == pytest.approx(0.01)


def _pendulum() -> Model:
    return Model("pendulum", ("th", "om"), ("tau",), 0.1,
                 lambda x, u: ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * (-ca.sin(x[0]) + u[0])),
                 state_set=Box([-1, -2], [1, 2]), input_set=Box([-1], [1]))


@pytest.mark.parametrize("robust_horizon", [1, 2])
def test_nonlinear_tree_candidate(robust_horizon: int) -> None:
    pend = _pendulum()
    sch = ScenarioTreeScheme([{"om": 0.02}, {"om": -0.02}], robust_horizon=robust_horizon)
    ctrl = Controller(Problem([Stage(pend, 8, QuadraticCost.build(2, 1, [1, 1], [0.1]),
                                     scheme=sch)]), CasadiBackend)
    x = np.array([0.5, 0.0])
    r = ctrl.step(x, 0.0)
    tr = ctrl.transcription
    x1 = pend.f(x, r.u) + np.array([0.0, -0.02])  # the second realisation
    cand = shifted_candidate(tr, r.w, 0.0, x_meas=x1)
    assert cand.failures == []  # re-branched leaves re-rolled with the reused inputs
    assert float(tr.violation(cand.w, x1, 0.1).max()) <= FEAS
    x_mid = pend.f(x, r.u)  # between the two realisations: no single one covers it
    cand = shifted_candidate(tr, r.w, 0.0, x_meas=x_mid)
    assert "is none of the realisations" in cand.failures[0]
    wc, s = repair(tr, cand.w, x_mid, 0.1, np.arange(tr.nw))
    assert s == float("inf") and wc is cand.w  # constraints not affine: no repair LP


# ---------------------------------------------------------------- closed loop, one failure
def _fail_once_at(monkeypatch: pytest.MonkeyPatch, ctrl: Controller, t_fail: float,
                  pass_x: bool) -> None:
    """The back end fails (warm and cold) at ``t_fail`` only; with ``pass_x`` the controller's
    fallback gets the measured state as ``x_meas``."""
    real = ctrl.backend.solve
    seen: dict[str, np.ndarray] = {}

    def flaky(x, t, w0=None, lam=None):  # noqa: ANN001, ANN202
        seen["x"] = np.asarray(x, float)
        res = real(x, t, w0, lam)
        if abs(t - t_fail) < 1e-9:
            res.success, res.status = False, "Maximum_Iterations_Exceeded"
        return res

    monkeypatch.setattr(ctrl.backend, "solve", flaky)
    if pass_x:
        monkeypatch.setattr(controller_module, "shifted_candidate",
                            lambda tr, w, t, **kw: shifted_candidate(
                                tr, w, t, **{"x_meas": seen["x"], **kw}))


@pytest.mark.parametrize(("scale", "pass_x"), [(None, False), (1, True), (0.5, True)])
def test_one_solver_failure_mid_run_falls_back(monkeypatch: pytest.MonkeyPatch, example_problem,
                                               scale: float | None, pass_x: bool) -> None:
    """The plant's disturbance: none, realisation 1 at every step, or half of it."""
    built = example_problem("robot_scenario.toml")
    ctrl = built.controller()
    _fail_once_at(monkeypatch, ctrl, 3.0, pass_x)
    d = None if scale is None else scale * _realisations(ctrl)[1]
    from mgmpc.simulation import simulate

    out = simulate(ctrl, built.x0, 12, disturbance=None if d is None else (lambda k, x: d))
    assert out.failure is None
    assert [s["k"] for s in out.steps if s["fallback"]] == [6]
    assert out.steps[6]["status"].startswith("fallback: shifted candidate")
    assert all(s["success"] for k, s in enumerate(out.steps) if k != 6)
    assert max(out.constraint_violations().values()) <= FEAS


def test_one_solver_failure_outside_the_hull_stops_with_the_reason(
        monkeypatch: pytest.MonkeyPatch, example_problem) -> None:  # noqa: ANN001
    built = example_problem("robot_scenario.toml")
    ctrl = built.controller()
    _fail_once_at(monkeypatch, ctrl, 3.0, True)
    d = 1.2 * _realisations(ctrl)[1]
    from mgmpc.simulation import simulate

    out = simulate(ctrl, built.x0, 12, disturbance=lambda k, x: d, on_infeasible="stop")
    assert out.failure is not None and out.failure["k"] == 6
    assert "shifted candidate" in out.failure["message"]
    assert "no convex combination of the realisations" in out.failure["message"]


def test_tree_on_a_later_stage_reuses_the_first_branch_and_says_so() -> None:
    from mgmpc import Transition
    from mgmpc.plugins.robot.models import coarse_model, detailed_model
    from mgmpc.plugins.robot.projection import RobotProjection

    fine, coarse = detailed_model(), coarse_model()
    proj = RobotProjection.create(RobotProjection.Params(), fine, coarse)
    tree = ScenarioTreeScheme([{"px": 0.01}, {"px": -0.01}])
    stages = [Stage(fine, 3, QuadraticCost.build(4, 2, [1, 0, 1, 0], [0.1, 0.1]),
                    state_set=Box([0, -3, -1, -3], [30, 3, 1, 3]), input_set=Box([-3, -3], [3, 3])),
              Stage(coarse, 4, QuadraticCost.build(2, 2, [1, 1], [1, 1]), scheme=tree,
                    state_set=Box([0, -1], [30, 1]), input_set=Box([-1.5, -1.5], [1.5, 1.5]))]
    ctrl = Controller(Problem(stages, [Transition(proj)]), CasadiBackend)
    r = ctrl.step(np.zeros(4), 0.0)
    cand = shifted_candidate(ctrl.transcription, r.w, 0.0, x_meas=fine.f(np.zeros(4), r.u))
    assert any("the tree does not start at the first stage" in f and "first branch only" in f
               for f in cand.failures)


@pytest.mark.parametrize(("x_meas", "error", "match"), [
    ([0.0, 3.0, 0.0], DimensionError, "expected a vector of length 4 but found shape \\(3,\\)"),
    ([0.0, np.nan, 0.0, 0.0], ConfigError, "x_meas must be finite"),
    ([0.0, np.inf, 0.0, 0.0], ConfigError, "x_meas must be finite"),
])
def test_bad_measured_state_is_refused(solved: tuple[BuiltProblem, Controller, Any, np.ndarray],
                                       x_meas: list[float], error: type[Exception],
                                       match: str) -> None:
    _, ctrl, r, _ = solved
    with pytest.raises(error, match=match):
        shifted_candidate(ctrl.transcription, r.w, 0.0, x_meas=np.array(x_meas))


def test_repair_rows_are_the_scipy_slices_entry_for_entry() -> None:
    """:func:`mgmpc.shift._repair_rows` assembles the repair LP's rows from the Jacobian's
    coordinates: the same stored entries (structural zeros and ``-0.0`` included), in the same
    order, as slicing and stacking with scipy, so HiGHS sees the same LP bit for bit."""
    from scipy import sparse

    from mgmpc.shift import _repair_rows

    rng = np.random.default_rng(3)
    J = sparse.random(40, 30, density=0.2, random_state=4, format="csc")
    J.data[::5] = 0.0  # stored zeros, as a casadi Jacobian has them
    lo = np.where(rng.random(40) < 0.7, -rng.random(40), -np.inf)
    hi = np.where(rng.random(40) < 0.7, rng.random(40), np.inf)
    for columns in (np.array([3, 1, 7, 20, 29, 0]), np.arange(30), np.array([5]), np.zeros(0, int)):
        G = J[:, columns]
        rows = np.unique(G.nonzero()[0])
        Gr = sparse.csr_matrix(G[rows])
        up, dn = np.isfinite(hi[rows]), np.isfinite(lo[rows])
        A = sparse.vstack([Gr[up], -Gr[dn]]).tocsc()
        A.sort_indices()
        r2, Gr2, A2, up2, dn2 = _repair_rows(J, columns, lo, hi)
        assert np.array_equal(rows, r2) and np.array_equal(up, up2) and np.array_equal(dn, dn2)
        for M, M2 in ((Gr, Gr2), (A, A2)):
            assert M.shape == M2.shape
            assert np.array_equal(M.indptr, M2.indptr) and np.array_equal(M.indices, M2.indices)
            assert M.data.tobytes() == M2.data.tobytes()  # -0.0 is not 0.0 here
    A_all = _repair_rows(J, np.arange(30), lo, hi)[2]
    assert (np.signbit(A_all.data) & (A_all.data == 0)).any()  # a -0.0 (a negated stored zero)
    assert (~np.signbit(A_all.data) & (A_all.data == 0)).any()  # and a 0.0


def test_an_lp_of_the_shift_met_again_is_not_solved_again(monkeypatch: pytest.MonkeyPatch) -> None:
    """mgmpc.shift keeps its LPs' outcomes by the LP's exact bytes: the same LP gives the same
    bits without HiGHS, a changed entry is solved, and callers get copies they may edit."""
    import mgmpc.lp as lp
    import mgmpc.shift as sh

    calls: list[int] = []
    real = lp.solve_lp
    monkeypatch.setattr(lp, "solve_lp", lambda *a, **k: calls.append(1) or real(*a, **k))
    sh._LPS.clear()
    A, b = np.array([[1.0, 1.0], [-1.0, 0.0], [0.0, -1.0]]), np.array([1.0, 0.0, 0.0])
    bounds = [(None, None)] * 2
    r1 = sh.solve_lp(np.array([-1.0, -2.0]), A_ub=A, b_ub=b, bounds=bounds)
    r1.x[:] = 99.0  # the caller's copy
    r2 = sh.solve_lp(np.array([-1.0, -2.0]), A_ub=A.copy(), b_ub=b.copy(), bounds=bounds)
    assert len(calls) == 1 and r2.success and r2.x.tolist() == [0.0, 1.0] and r2.fun == -2.0
    b[0] = 2.0  # another LP
    r3 = sh.solve_lp(np.array([-1.0, -2.0]), A_ub=A, b_ub=b, bounds=bounds)
    assert len(calls) == 2 and r3.fun == -4.0
    y1, s1 = sh.feasibility_lp(1, np.array([[1.0]]), np.array([0.5]), hard=[(np.array([[1.0]]), np.array([1.0]))])
    y2, s2 = sh.feasibility_lp(1, np.array([[1.0]]), np.array([0.5]), hard=[(np.array([[1.0]]), np.array([1.0]))])
    assert y1 is not None and y2 is not None and y1 is not y2
    assert y1.tobytes() == y2.tobytes() and s1 == s2 and abs(float(y1[0]) - 0.5) < 1e-9
    y3, _ = sh.feasibility_lp(1, np.array([[1.0]]), np.array([0.25]), hard=[(np.array([[1.0]]), np.array([1.0]))])
    assert y3 is not None and abs(float(y3[0]) - 0.25) < 1e-9
