"""N-stage chains built through the Python API: N = 1 (plain MPC), N = 2, N = 3."""

from __future__ import annotations

import numpy as np
import pytest

from mgmpc import Box, Controller, Problem, QuadraticCost, Stage, Transition, simulate
from mgmpc.errors import DimensionError, ModelError
from mgmpc.plugins.backends.casadi_nlp import CasadiBackend
from mgmpc.plugins.linear import select_projection
from mgmpc.plugins.robot.models import coarse_model, detailed_model
from mgmpc.shift import shifted_candidate


def _robot_stage(steps: int) -> Stage:
    m = detailed_model().with_sets(Box([0, -3, -1, -3], [30, 3, 1, 3]), Box([-3, -3], [3, 3]))
    return Stage(m, steps, QuadraticCost.build(4, 2, [1, 0, 10, 0], [0.1, 0.1], x_ref=[30, 0, 0, 0]))


def _coarse_stage(steps: int, dt: float = 0.5) -> Stage:
    m = coarse_model(dt).with_sets(Box([0, -1], [30, 1]), Box([-1.5, -1.5], [1.5, 1.5]))
    return Stage(m, steps, QuadraticCost.build(2, 2, [1, 1], [1, 1], x_ref=[30, 0]))


def test_single_stage_is_plain_mpc() -> None:
    prob = Problem([_robot_stage(10)], terminal_set=Box([0, 0, -1, 0], [30, 0, 1, 0]))
    g = prob.graph()
    assert len(g.segments) == 1 and g.horizon_steps == 10
    ctrl = Controller(prob, CasadiBackend)
    res = simulate(ctrl, np.zeros(4), 30)
    assert all(s["success"] for s in res.steps)
    px = res.states[0]
    assert np.all(np.diff(px) >= -1e-4) and px[-1] == pytest.approx(30, abs=0.05)
    assert ctrl.transcription.sizes()["variables"] == 11 * 4 + 10 * 2


def test_three_stage_chain_runs_and_links() -> None:
    d, c1, c2 = _robot_stage(5), _coarse_stage(6), _coarse_stage(4, dt=1.0)
    tr1 = Transition(select_projection("p1", d.model, c1.model, ["px", "py"], ["vx", "vy"]))
    tr2 = Transition(select_projection("p2", c1.model, c2.model, ["px", "py"], ["vx", "vy"]))
    prob = Problem([d, c1, c2], [tr1, tr2], terminal_set=Box([0, -1], [30, 1]), name="three")
    g = prob.graph()
    assert [s.link for s in g.segments] == ["initial", "project", "project"]
    # time offsets: stage 2 starts at 5 * 0.5 s, stage 3 at 2.5 + 6 * 0.5 s
    assert [s.t_offset for s in g.segments] == [0.0, 2.5, 5.5]
    ctrl = Controller(prob, CasadiBackend)
    res = simulate(ctrl, np.zeros(4), 45)
    assert all(s["success"] for s in res.steps)
    assert res.states[0, -1] == pytest.approx(30, abs=0.05)
    for pred in res.predictions:
        (Xd, Ud), (X1, U1), (X2, U2) = pred
        np.testing.assert_allclose(X1[:, 0], Xd[[0, 2], -1], atol=1e-7)
        np.testing.assert_allclose(X2[:, 0], X1[:, -1], atol=1e-7)
        np.testing.assert_allclose(U2[:, 0], U1[:, -1], atol=1e-7)
        # the dt = 1 s stage moves twice as far per step for the same velocity
        np.testing.assert_allclose(X2[:, 1], X2[:, 0] + 1.0 * U2[:, 0], atol=1e-7)


def test_chain_validation_errors() -> None:
    d, c1 = _robot_stage(5), _coarse_stage(6)
    with pytest.raises(ModelError, match="2 stages need 1 transitions, found 0"):
        Problem([d, c1])
    wrong = select_projection("p", c1.model, c1.model, ["px", "py"], ["vx", "vy"])
    with pytest.raises(DimensionError, match="projection 'p' maps R\\^2xR\\^2"):
        Problem([d, c1], [Transition(wrong)])
    with pytest.raises(DimensionError, match="terminal set has dimension 4, expected 2"):
        Problem([d, c1], [Transition(select_projection("q", d.model, c1.model, ["px", "py"],
                                                       ["vx", "vy"]))],
                terminal_set=Box([0] * 4, [1] * 4))
    with pytest.raises(ModelError, match="steps must be an integer >= 1"):
        Stage(d.model, 0, d.cost)


def _robot_two_stage(exact: bool) -> tuple[Problem, Controller]:
    d, c = _robot_stage(5), _coarse_stage(15)
    tr = Transition(select_projection("robot", d.model, c.model, ["px", "py"], ["vx", "vy"]), exact)
    prob = Problem([d, c], [tr], terminal_set=Box([0, -1], [30, 1]))
    return prob, Controller(prob, CasadiBackend)


def test_shifted_candidate_is_feasible_with_exact_shift() -> None:
    """Prop. 3.2's construction, applied to a real solution, gives a feasible next OCP point."""
    _, ctrl = _robot_two_stage(exact=True)
    x, t = np.zeros(4), 0.0
    for _ in range(6):
        r = ctrl.step(x, t)
        cand = shifted_candidate(ctrl.transcription, r.w, t)
        assert cand.constructed, cand.failures
        x_next = ctrl.problem.first_model.f(x, r.u)
        np.testing.assert_allclose(cand.x_next, x_next, atol=1e-9)
        viol = ctrl.transcription.violation(cand.w, x_next, t + 0.5)
        assert viol.max() <= 1e-6, ctrl.transcription.label(int(viol.argmax()), t + 0.5)
        x, t = x_next, t + 0.5


def test_shifted_candidate_reports_step_2_without_exact_shift(examples_dir) -> None:
    """Without obstacles u(ks) = 0 happens to realise v(ks+1); with the paper's obstacles the
    coarse velocity changes between nodes and the free u(ks) does not follow it."""
    from mgmpc.build import load

    _, ctrl = _robot_two_stage(exact=False)
    x, t = np.zeros(4), 0.0
    for _ in range(4):
        r = ctrl.step(x, t)
        assert shifted_candidate(ctrl.transcription, r.w, t).constructed
        x, t = ctrl.problem.first_model.f(x, r.u), t + 0.5
    paper = load(examples_dir / "robot_paper.toml")
    ctrl = paper.controller()
    failures = []
    x, t = paper.x0, 0.0
    for _ in range(8):
        r = ctrl.step(x, t)
        failures += shifted_candidate(ctrl.transcription, r.w, t).failures
        x, t = ctrl.problem.first_model.f(x, r.u), t + 0.5
    assert failures and all("step 2" in f for f in failures)
    assert "exact_shift = true" in failures[0]


def _one_step_then_failing_solves(monkeypatch, **fields: object):  # noqa: ANN202
    """A controller after one good step whose back end from now on reports failure."""
    _, ctrl = _robot_two_stage(exact=True)
    r0 = ctrl.step(np.zeros(4), 0.0)
    x1 = ctrl.problem.first_model.f(np.zeros(4), r0.u)
    real = ctrl.backend.solve

    def failing(*a, **k):  # noqa: ANN002, ANN003, ANN202
        res = real(*a, **k)
        res.success = False
        for name, value in fields.items():
            setattr(res, name, value)
        return res

    monkeypatch.setattr(ctrl.backend, "solve", failing)
    return ctrl, r0, x1


def test_controller_falls_back_to_candidate_when_solver_fails(monkeypatch) -> None:
    ctrl, r0, x1 = _one_step_then_failing_solves(monkeypatch, status="Maximum_Iterations_Exceeded")
    r1 = ctrl.step(x1, 0.5)
    assert r1.fallback and r1.status.startswith("fallback: shifted candidate")
    # the applied input is the previous plan's second input (u(1|0) reused, as in the proof)
    np.testing.assert_allclose(r1.u, r0.w[ctrl.transcription.layouts[0].U[:, 1]], atol=1e-9)


def test_failed_warm_start_is_retried_cold(monkeypatch) -> None:
    _, ctrl = _robot_two_stage(exact=True)
    r0 = ctrl.step(np.zeros(4), 0.0)
    x1 = ctrl.problem.first_model.f(np.zeros(4), r0.u)
    real = ctrl.backend.solve
    calls = []

    def flaky(x, t, w0=None, lam=None):  # noqa: ANN001, ANN202
        calls.append(w0 is None)
        res = real(x, t, w0, lam)
        if w0 is not None:
            res.success, res.status = False, "Error_In_Step_Computation"
        return res

    monkeypatch.setattr(ctrl.backend, "solve", flaky)
    r1 = ctrl.step(x1, 0.5)
    assert calls == [False, True]  # warm, then cold
    assert r1.success and not r1.fallback
    assert r1.outcome == "solved after a cold retry"
    assert r1.status == "Solve_Succeeded (after a cold retry) [rejected: Error_In_Step_Computation]"
    assert r1.rejected == ["Error_In_Step_Computation"]


def test_exact_shift_rows_are_labelled_at_the_finer_stage(examples_dir) -> None:
    """The rows on f(x(ks), u(ks)) belong to stage 1, step ks + 1, at t + (ks + 1) dt."""
    from mgmpc.build import load

    tr = load(examples_dir / "robot.toml").controller().transcription
    _, ubg = tr.bounds(0.0)
    labels = [tr.label(r, 0.0, ubg) for b in tr.blocks if b.kind == "exact-shift"
              for r in range(b.start, b.start + b.size)]
    assert "stage 1 ('detailed'), step 6, t=3 s: exact-shift constraint py >= 0.4" in labels
    assert "stage 1 ('detailed'), step 6, t=3 s: exact-shift constraint Fx <= 3" in labels
    assert "stage 2 ('coarse'), step 1, t=3 s: exact-shift equality on vx" in labels


def test_fallback_reports_the_candidate_objective(monkeypatch) -> None:
    ctrl, _, x1 = _one_step_then_failing_solves(monkeypatch, objective=-1.0)
    r1 = ctrl.step(x1, 0.5)
    assert r1.fallback
    assert r1.objective == pytest.approx(ctrl.transcription.objective(r1.w, x1))
    assert r1.objective > 0
