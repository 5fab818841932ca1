"""What the checker builds once and reuses: phase problems and their graphs, one controller per
problem (reset where a new one was built), the exact check's set-up, and one solve per OCP of
the closed loop. Reuse must not change an answer."""

from __future__ import annotations

import numpy as np
from proofs_helpers import ROOT

from mgmpc.build import BuiltProblem, load
from mgmpc.controller import Controller
from mgmpc.multirate import phase_plan, phase_problem
from mgmpc.proofs import check_problem
from mgmpc.proofs import feasibility_exact as fe
from mgmpc.proofs._common import CheckContext
from mgmpc.proofs.feasibility import _closed_loop, _families, _plant_set, affine_rows
from mgmpc.proofs.strategies import _controller

EXAMPLES = ROOT / "examples"


def test_phase_problems_and_their_graphs_are_built_once() -> None:
    built = load(EXAMPLES / "robot_multirate.toml")
    prob = built.problem
    plan = phase_plan(prob)
    assert plan is not None and plan.steps == ((5, 11, 5), (5, 12, 5))
    assert phase_problem(prob, plan, 0) is phase_problem(prob, plan, 0)
    assert phase_problem(prob, plan, 0).name == f"{prob.name} (phase 0)"
    # phase 1 has the file's own stage lengths: once the problem's graph is built (the checker
    # builds it first), it is that phase's graph too
    g = prob.graph()
    assert phase_problem(prob, plan, 1).graph() is g
    a = Controller(prob, built.backend, built.backend_options)
    b = Controller(prob, built.backend, built.backend_options)
    assert all(ga is gb for ga, gb in zip(a.graphs, b.graphs, strict=True))
    assert [s.steps for s in a.graphs[0].segments] == [5, 11, 5]


def test_one_controller_per_problem_that_behaves_as_new_when_fresh(robot: BuiltProblem) -> None:
    ctx1, ctx2 = CheckContext.from_built(robot), CheckContext.from_built(robot)
    ctrl = ctx1.controller()
    assert ctx2.controller() is ctrl and ctx1.controller(fresh=True) is ctrl
    # the hypothesis strategies solve on a controller of their own (no shared warm starts)
    assert _controller(robot.problem, robot.backend, dict(robot.backend_options),
                       ctx1.feas_tol) is not ctrl
    x0 = np.asarray(robot.x0, float)
    new = Controller(robot.problem, robot.backend, robot.backend_options, ctx1.feas_tol)
    first = [new.step(x0, 0.0).u]
    r = new.step(new.problem.first_model.f(x0, first[0]), robot.problem.dt)
    first.append(r.u)
    for _ in range(2):  # twice: the second run starts from the state the first one left
        c = ctx1.controller(fresh=True)
        u0 = c.step(x0, 0.0).u
        u1 = c.step(c.problem.first_model.f(x0, u0), robot.problem.dt).u
        assert np.array_equal(u0, first[0]) and np.array_equal(u1, first[1])


def test_the_closed_loop_solves_each_ocp_once(robot: BuiltProblem, monkeypatch) -> None:
    ctx = CheckContext.from_built(robot, examples=1)
    ctx.sim_steps = 6
    calls = {"n": 0}
    be = type(ctx.controller().backend)
    real = be.solve

    def counted(self, *a, **k):  # noqa: ANN001, ANN002, ANN003, ANN202
        calls["n"] += 1
        return real(self, *a, **k)

    monkeypatch.setattr(be, "solve", counted)
    n, fail, _ = _closed_loop(ctx)
    assert (n, fail) == (6, None)
    assert calls["n"] == 6  # one per step; the step is the re-solve of the previous candidate


def test_the_exact_set_up_is_reused_with_the_same_answers(robot_paper: BuiltProblem,
                                                          monkeypatch) -> None:
    ctx = CheckContext.from_built(robot_paper)
    ctrl = ctx.controller()
    D, _ = _plant_set(ctx)
    fams = _families(ctrl, D)
    assert _families(ctrl, D) is fams
    assert affine_rows(ctrl.transcription) is affine_rows(ctrl.transcription)
    times = fe.pattern_times(ctrl.transcription, ctx.problem.dt, start=0.0)
    whole = fams.check("proof", times, ctx.tol.lp)
    models = {"n": 0}
    real = fe.FixedLP

    def counted(*a, **k):  # noqa: ANN002, ANN003, ANN202
        models["n"] += 1
        return real(*a, **k)

    monkeypatch.setattr(fe, "FixedLP", counted)
    again = fams.check("proof", times, ctx.tol.lp)
    one_by_one = fe.merge_results([fams.check("proof", [t], ctx.tol.lp) for t in times])
    assert models["n"] == 0  # every pattern time's LPs were kept, none is solved again
    fams.check("proof", times, 10 * ctx.tol.lp)  # another tolerance: solved anew
    # 708 LPs of the 1300 rows in docs/proof.md; the family fails at every pattern, so every
    # pattern is solved in full (no row decided by a dual certificate)
    assert models["n"] == len(times) == 29 and (whole.lps, whole.rows_dual) == (708, 0)
    key = lambda r: (r.row, r.side, r.t, r.excess)  # noqa: E731
    for other in (again, one_by_one):
        assert (other.lps, other.rows_implied, other.rows_dual) == (
            whole.lps, whole.rows_implied, whole.rows_dual)
        assert key(other.worst) == key(whole.worst)
        assert [key(r) for r in other.violations] == [key(r) for r in whole.violations]
    assert not whole.holds(ctx.tol.lp)  # robot_paper's proof candidate fails: a real worst case
    # the verdict of a second check of the same problem is the first one's
    v1, v2 = (check_problem(robot_paper, only=["recursive-feasibility"], examples=1)[0]
              for _ in range(2))
    assert (v1.status, v1.method, v1.message, v1.counterexample) == (
        v2.status, v2.method, v2.message, v2.counterexample)
