"""The SQP back end (plugins/backends/sqp.py): one iteration is the QP back end's answer on a linear
problem; full SQP follows IPOPT's closed loop on the nonlinear examples; RTI reaches the goal with
every applied answer verified; the line search; the restoration; bad options refused."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

import mgmpc
from mgmpc.errors import ConfigError
from mgmpc.plugins.backends.sqp import SQPBackend
from mgmpc.registry import registry

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
#: The 3 s quadrotor the restoration and line-search tests were measured on (its header says why).
QUADROTOR_3S = Path(__file__).resolve().parents[1] / "fixtures" / "quadrotor_3s.toml"


@pytest.fixture(scope="module")
def quadrotor_3s() -> mgmpc.build.BuiltProblem:
    """The 3 s quadrotor, loaded once for the module (its tests build controllers on it and
    change nothing of it)."""
    return mgmpc.load(QUADROTOR_3S)


def _loop(built: mgmpc.build.BuiltProblem, backend: str, steps: int | None = None,
          **options: object) -> tuple[np.ndarray, Counter[str], float, list[object]]:
    """Closed loop: ``(states, outcomes, largest verified violation, step results)``."""
    c = built.controller(backend, **options)
    m = built.problem.first_model
    x = np.array(built.x0, float)
    xs, outcomes, viol, results = [x], Counter[str](), 0.0, []
    for k in range(steps or built.spec.simulation.steps):
        r = c.step(x, built.spec.simulation.t0 + k * m.dt)
        outcomes[r.outcome] += 1
        viol = max(viol, r.max_violation)
        results.append(r)
        x = m.f(x, r.u)
        xs.append(x)
    return np.array(xs), outcomes, viol, results


def _reached(built: mgmpc.build.BuiltProblem, xs: np.ndarray) -> bool:
    """Some state of the closed loop is within the file's target tolerance."""
    tgt = built.spec.simulation.target
    assert tgt is not None
    names = built.problem.first_model.states
    return any(all(abs(x[names.index(k)] - v) <= tgt.tol for k, v in tgt.states.items())
               for x in xs)


def test_registered_through_the_entry_point() -> None:
    assert registry.get("backend", "sqp") is SQPBackend


# --------------------------------------------------------------------------- linear problem
@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_one_sqp_iteration_is_the_qp_back_ends_solution_on_a_linear_problem(solver: str, example_problem) -> None:
    built = example_problem("robot.toml")
    qp = built.controller(f"qp:{solver}").backend
    # the QP back end's OSQP tolerances (the SQP back end's own default is 1e-5, polished)
    same = {"options": {"eps_abs": 1e-7, "eps_rel": 1e-7}} if solver == "osqp" else {}
    sqp = built.controller(f"sqp:{solver}:rti", **same).backend
    x0 = np.array(built.x0, float)
    ref = qp.solve(x0, 0.0)
    assert ref.success
    # one QP from any linearisation point is the optimum of a QP: start far from it
    w_start = ref.w + np.random.default_rng(1).normal(0.0, 1.0, ref.w.size)
    got = sqp.solve(x0, 0.0, w_start)
    assert got.success and got.normalised == "optimal"
    assert got.iterations == 1 and got.extra["sqp_iterations"] == 1
    # variables in no equality and not in the cost (the last input, only bounded) keep their
    # start: any value in their bounds is optimal (the condensed QP picks 0, the SQP step its
    # minimal norm, dw = 0)
    A, P = qp.qp.A, qp.qp.P
    used = (np.abs(A[qp.qp.eq]).sum(axis=0).A1 + np.abs(P).sum(axis=0).A1) > 0
    assert used.sum() >= used.size - 4
    np.testing.assert_allclose(got.w[used], ref.w[used], atol=1e-6)
    lbw, ubw, _, _ = sqp._bounds(0.0)
    np.testing.assert_allclose(got.w[~used], np.clip(w_start, lbw, ubw)[~used], atol=1e-9)
    assert got.objective == pytest.approx(ref.objective, rel=1e-8, abs=1e-8)


def test_closed_loops_match_the_qp_back_end_on_a_linear_problem(example_problem) -> None:
    built = example_problem("robot.toml")
    refs = {s: _loop(built, f"qp:{s}", steps=25)[0] for s in ("daqp", "osqp")}
    same = {"options": {"eps_abs": 1e-7, "eps_rel": 1e-7}}  # the QP back end's OSQP tolerances
    for backend, opts in (("sqp:daqp:rti", {}), ("sqp:daqp:sqp", {}), ("sqp:osqp:rti", same)):
        xs, outcomes, viol, _ = _loop(built, backend, steps=25, **opts)
        np.testing.assert_allclose(xs, refs[backend.split(":")[1]], atol=1e-6, err_msg=backend)
        assert outcomes == Counter({"solved": 25}), backend
        assert viol <= 1e-6


# --------------------------------------------------------------------------- nonlinear problems
#: Full SQP and IPOPT both stop at the same KKT point up to their tolerances (IPOPT 1e-9, SQP
#: steps 1e-8, DAQP primal 1e-9): each applied input agrees to ~1e-7, and the differences carried
#: through the closed loop measured 3.2e-5 (robot_drag), 2.7e-7 (vehicle), 3.0e-7 (quadrotor).
STATE_TOL = 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("name", ["robot_drag", "vehicle", "quadrotor"])
def test_full_sqp_follows_ipopts_closed_loop_and_rti_reaches_the_goal(name: str,
                                                                      closed_loop, example_problem) -> None:  # noqa: ANN001
    built = example_problem(f"{name}.toml")
    # IPOPT's closed loop: the file's, shared by the worker's tests (tests/conftest.py); the
    # file's back end is plain "casadi", no disturbance, so it is _loop(built, "casadi") bit for bit
    ref = closed_loop(f"{name}.toml").states.T
    xs, outcomes, viol, results = _loop(built, "sqp:daqp:sqp")
    np.testing.assert_allclose(xs, ref, atol=STATE_TOL)
    assert viol <= 1e-9  # restored: the equalities hold to 1e-11, not O(|dw|^2)
    assert outcomes["shifted candidate"] == 0
    assert sum(outcomes.values()) == len(xs) - 1
    # RTI: one QP per step after the first, every applied input a verified solver answer
    xs_rti, out_rti, viol_rti, res_rti = _loop(built, "sqp:daqp:rti")
    assert _reached(built, xs_rti) and _reached(built, ref)
    assert out_rti == Counter({"solved": len(xs_rti) - 1})
    assert viol_rti <= 1e-9
    assert all(r.iterations == 1 for r in res_rti[1:])
    # and its closed loop stays near full MPC's (one Newton-type step per step)
    assert np.max(np.abs(xs_rti - ref)) <= 0.05


def test_restoration_makes_the_rti_answer_feasible(quadrotor_3s) -> None:
    """Without the restoration an RTI answer leaves O(|dw|^2) in the nonlinear dynamics, which the
    controller's verification rejects; with it the rows hold to 1e-9."""
    built = quadrotor_3s
    _, out_raw, _, res_raw = _loop(built, "sqp:daqp:rti", steps=12, restore=0)
    rejected = [s for r in res_raw for s in r.rejected]  # type: ignore[attr-defined]
    assert rejected and all("violated" in s for s in rejected)
    assert out_raw["solved"] < 12
    _, out, viol, res = _loop(built, "sqp:daqp:rti", steps=12)
    assert out == Counter({"solved": 12}) and viol <= 1e-9
    # one RTI step at the backend: the projections moved the QP's point and closed the rows
    be = built.controller("sqp:daqp:rti").backend
    x0 = np.array(built.x0, float)
    w = be.solve(x0, 0.0).w
    x1 = built.problem.first_model.f(x0, res[0].u)
    r = be.solve(x1, 0.1, w)
    assert r.success and r.extra["restoration_projections"] >= 1
    assert r.extra["restoration_residual"] <= 1e-11 and r.extra["restoration_shift"] > 0
    bare = built.controller("sqp:daqp:rti", restore=0).backend.solve(x1, 0.1, w)
    assert np.max(be.transcription.violation(bare.w, x1, 0.1)) > 1e-6  # one OCP for all three
    assert np.max(be.transcription.violation(r.w, x1, 0.1)) <= 1e-9


# --------------------------------------------------------------------------- globalisation
#: A far start: the quadrotor tilted, climbing and spinning near the ceiling.
FAR = np.array([0.0, 3.5, -0.4, -2.0, 2.0, -2.0])


def test_line_search_decreases_the_merit_and_converges_where_full_steps_do_not(quadrotor_3s) -> None:
    built = quadrotor_3s
    damped = built.controller("sqp:daqp:sqp", max_iter=60).backend
    undamped = built.controller("sqp:daqp:sqp", max_iter=60, globalisation="none").backend
    r = damped.solve(FAR, 0.0)
    assert r.success and r.normalised == "optimal"
    merit = np.asarray(r.extra["merit"])
    assert merit.size >= 3
    assert np.all(np.diff(merit) <= 1e-12 * (1.0 + np.abs(merit[:-1])))  # monotone
    assert min(r.extra["steps"]) < 1.0  # the line search did cut steps
    assert r.iterations < 60
    u = undamped.solve(FAR, 0.0)
    assert not u.success and u.normalised == "max_iter"
    assert u.iterations == 60


def test_exact_hessian_reaches_the_gauss_newton_solution(example_problem) -> None:
    built = example_problem("robot_drag.toml")
    x0 = np.array(built.x0, float)
    gn = built.controller("sqp:daqp:sqp").backend.solve(x0, 0.0)
    ex = built.controller("sqp:daqp:sqp", hessian="exact").backend.solve(x0, 0.0)
    assert gn.success and ex.success
    np.testing.assert_allclose(ex.w, gn.w, atol=1e-5)
    assert ex.objective == pytest.approx(gn.objective, rel=1e-8)


def test_statuses_are_normalised_and_the_fallback_is_full_sqp(example_problem) -> None:
    built = example_problem("quadrotor.toml")
    be = built.controller("sqp:daqp", max_iter=2).backend
    x0 = np.array(built.x0, float)
    r = be.solve(x0, 0.0)  # a cold solve is full SQP: two iterations are not enough
    assert r.normalised == "max_iter" and not r.success and r.kind == "iteration-limit"
    assert "max_iter" in be.limit_hint("iteration-limit")
    assert be.fallback_solve(x0, 0.0) is None  # no warm start yet
    ok = built.controller("sqp:daqp").backend
    first = ok.solve(x0, 0.0)
    assert first.success and first.normalised == "optimal" and first.iterations > 1
    warm = ok.solve(x0, 0.0, first.w)
    assert warm.iterations == 1 and warm.extra["mode"] == "rti"
    fb = ok.fallback_solve(x0, 0.0)
    assert fb is not None and fb.success and fb.extra["mode"] == "sqp, fallback"
    np.testing.assert_allclose(fb.w, first.w, atol=1e-6)


# --------------------------------------------------------------------------- bad options
@pytest.mark.parametrize(("options", "words"), [
    ({"mode": "fast"}, ["'mode'", "'fast'", "['rti', 'sqp']"]),
    ({"solver": "daqp:fast"}, ["'mode'", "'fast'", "['rti', 'sqp']"]),
    ({"solver": "daqp:rti", "mode": "sqp"}, ["disagree", "mode"]),
    ({"hessian": "bfgs"}, ["'hessian'", "['gauss-newton', 'exact']"]),
    ({"globalisation": "filter"}, ["'globalisation'", "['merit', 'none']"]),
    ({"max_iter": 0}, ["'max_iter'", "integer >= 1"]),
    ({"max_iter": 2.5}, ["'max_iter'", "integer >= 1"]),
    ({"tol": -1.0}, ["'tol'", "finite number"]),
    ({"tol": float("nan")}, ["'tol'", "finite number"]),
    ({"restore": -1}, ["'restore'", "integer >= 0"]),
    ({"regularisation": 0.0}, ["'regularisation'", "finite number"]),
    ({"solver": "piqp"}, ["piqp", "daqp", "osqp"]),
    ({"options": {"no_such_setting": 1}}, ["no_such_setting"]),
    ({"step": 1}, ["unknown option", "step", "accepted"]),
])
def test_bad_options_are_refused_naming_the_option(options: dict[str, object],
                                                   words: list[str], example_problem) -> None:
    built = example_problem("robot_drag.toml")
    with pytest.raises(ConfigError) as exc:
        built.controller("sqp", **options)
    for w in words:
        assert w in str(exc.value), (w, str(exc.value))


def test_scenario_trees_are_refused(example_problem) -> None:
    from mgmpc.errors import UnsupportedProblemError

    built = example_problem("robot_scenario.toml")
    with pytest.raises(UnsupportedProblemError, match="chains of stages"):
        built.controller("sqp")


def _with_backend(tmp_path: Path, options: str) -> Path:
    text = (EXAMPLES / "vehicle.toml").read_text()
    assert '[backend]\nplugin = "casadi"' in text
    out = tmp_path / "vehicle_sqp.toml"
    out.write_text(text.replace('[backend]\nplugin = "casadi"',
                                f'[backend]\nplugin = "sqp"\noptions = {options}', 1))
    return out


def test_a_problem_file_selects_the_back_end_and_its_options(tmp_path: Path) -> None:
    built = mgmpc.load(_with_backend(tmp_path, '{ mode = "sqp", options = { primal_tol = 1e-9 } }'))
    c = built.controller()
    assert isinstance(c.backend, SQPBackend) and c.backend.mode == "sqp"
    assert c.backend.settings["primal_tol"] == 1e-9
    r = c.step(np.array(built.x0, float), 0.0)
    assert r.outcome == "solved" and "sqp (sqp, cold): converged" in r.status


def test_a_problem_files_bad_option_names_the_file_and_the_option(tmp_path: Path) -> None:
    built = mgmpc.load(_with_backend(tmp_path, '{ mode = "fast" }'))
    with pytest.raises(ConfigError, match=r"vehicle_sqp.toml: backend.options: back end 'sqp': "
                                          r"option 'mode' = 'fast' is not allowed; expected one of "
                                          r"\['rti', 'sqp'\]"):
        built.controller()


@pytest.mark.parametrize("condensed", [False, True])
def test_full_sqp_on_a_linear_problem_stops_after_the_confirming_qp(condensed: bool, example_problem) -> None:
    """The second QP sits at the first one's solution, a degenerate QP (many active rows) that
    DAQP on the regularised uncondensed QP calls infeasible; the retry with its proximal
    iterations (kept from then on, until reset) solves it, so the linear full problem converges
    in two QPs, not in the elastic QP. The condensed QP (the equalities eliminated) is solved
    at once, without the proximal iterations."""
    built = example_problem("robot_full.toml")
    be = built.controller("sqp:daqp:sqp").backend
    assert be._elim is not None
    if not condensed:
        be._elim = None
    r = be.solve(np.array(built.x0, float), 0.0)
    assert r.success and r.normalised == "optimal"
    assert r.iterations == 2 and r.extra["elastic_qps"] == 0
    assert be._daqp_prox is not condensed
    be.reset()
    assert not be._daqp_prox
    ref = built.controller("qp:daqp").backend.solve(np.array(built.x0, float), 0.0)
    assert r.objective == pytest.approx(ref.objective, rel=1e-7)


@pytest.mark.parametrize("example, what", [
    ("robot_tracking.toml", "references by time"),
    ("robot_soft.toml", "soft constraints"),
    ("robot_norm.toml", "Euclidean norm bounds"),
])
def test_features_the_sqp_iteration_does_not_take_are_refused(example: str, what: str, example_problem) -> None:
    """Never solved without them: a reference ignored would track the wrong target silently."""
    from mgmpc.errors import ConfigError

    built = example_problem(example)
    with pytest.raises(ConfigError, match=rf"back end 'sqp' cannot take {what}"):
        built.controller("sqp")
