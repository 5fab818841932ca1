"""The cvxpy back end: same closed loop as the QP back end, DPP built once, clear refusals."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from mgmpc import Box, Controller, Problem, QuadraticCost, Stage
from mgmpc.errors import ConfigError, UnsupportedProblemError
from mgmpc.model import LinearModel, Model
from mgmpc.plugins.backends.cvxpy_backend import (
    DEFAULT_SOLVER,
    STATUSES,
    CvxpyBackend,
    installed_solvers,
)
from mgmpc.plugins.backends.qp import DEFAULT_SOLVER as QP_DEFAULT_SOLVER


@pytest.fixture(scope="module")
def robot(example_problem, closed_loop):  # noqa: ANN001, ANN201
    # the qp back end on its default solver (shared with tests/plugins/test_qp_backend.py)
    return example_problem("robot.toml"), closed_loop("robot.toml", f"qp:{QP_DEFAULT_SOLVER}",
                                                      record_predictions=False)


def test_closed_loop_matches_qp_backend_on_robot(robot) -> None:  # noqa: ANN001
    built, ref = robot
    ctrl = built.controller("cvxpy")
    res = built.simulate(ctrl, record_predictions=False)
    assert all(s["success"] for s in res.steps), {s["status"] for s in res.steps}
    assert np.abs(res.states - ref.states).max() <= 1e-5
    assert np.abs(res.inputs - ref.inputs).max() <= 1e-5
    assert res.steps_to_target() == ref.steps_to_target() is not None


def test_without_polishing_the_interior_point_stops_off_the_bounds(robot) -> None:  # noqa: ANN001
    # why polishing is on by default: near the target the states rest on px <= 30, the cost is
    # flat there, and Clarabel's answer keeps the inputs ~1e-4 away from the QP's vertex
    built, ref = robot
    res = built.simulate(built.controller("cvxpy", polish=False), record_predictions=False)
    assert all(s["success"] for s in res.steps)
    assert np.abs(res.inputs - ref.inputs).max() > 1e-5


def test_problem_is_dpp_and_built_once(robot) -> None:  # noqa: ANN001
    built, _ = robot
    be = built.controller("cvxpy").backend
    assert isinstance(be, CvxpyBackend)
    assert be.problem.is_dpp()
    assert {p.name() for p in be.problem.parameters()} == {"x0", "window_active"}
    problem = be.problem
    r = be.solve(built.x0, 3.2)  # inside obstacle 1's window: its rows are active
    assert be.problem is problem and r.success
    assert set(r.extra) >= {"data_s", "solver_s", "polish_s", "cvxpy_status"}
    assert r.extra["cvxpy_status"] == "optimal"
    tr = be.transcription
    assert tr.violation(r.w, built.x0, 3.2).max(initial=0.0) <= 1e-7
    assert tr.objective(r.w, built.x0) == pytest.approx(r.objective, rel=1e-8, abs=1e-8)


def test_default_solver_is_clarabel_and_installed() -> None:
    assert DEFAULT_SOLVER == "clarabel"
    assert DEFAULT_SOLVER in installed_solvers()


def test_infeasible_ocp_is_reported_with_raw_status() -> None:
    m = LinearModel("int", ["x"], ["u"], 1.0, A=[[1.0]], B=[[1.0]],
                    state_set=Box([-1.0], [1.0]), input_set=Box([-0.1], [0.1]))
    prob = Problem([Stage(m, 3, QuadraticCost.build(1, 1, [1.0], [1.0]))], name="tight")
    be = Controller(prob, CvxpyBackend).backend
    assert be.solve(np.array([0.95]), 0.0).success
    r = be.solve(np.array([1.5]), 0.0)  # |u| <= 0.1 cannot bring x back into [-1, 1] in one step
    assert not r.success
    assert r.kind == "infeasible"
    assert r.status.startswith("cvxpy/clarabel: infeasible")
    assert r.extra["cvxpy_status"].startswith("infeasible")


def test_status_table_maps_every_failure_to_a_normalised_kind() -> None:
    from mgmpc.backend import classify_status

    kinds = {raw: classify_status(f"cvxpy/clarabel: {words}", ok)
             for raw, (ok, words) in STATUSES.items()}
    assert kinds["optimal"] == "optimal"
    assert kinds["infeasible"] == "infeasible"
    assert kinds["user_limit"] == "iteration-limit"
    assert kinds["solver_error"] == "numerical"


def test_refuses_nonlinear_model_naming_it() -> None:
    def f(x, u):  # noqa: ANN001, ANN202
        return ca.vertcat(x[0] + 0.1 * x[1], x[1] - 0.1 * ca.sin(x[0]) + 0.1 * u[0])

    m = Model("pendulum", ["theta", "omega"], ["torque"], 0.1, f,
              state_set=Box([-3.0, -3.0], [3.0, 3.0]), input_set=Box([-1.0], [1.0]))
    prob = Problem([Stage(m, 5, QuadraticCost.build(2, 1, [1, 1], [0.1]))], name="pendulum")
    with pytest.raises(UnsupportedProblemError, match="back end 'cvxpy'.*'pendulum'"):
        Controller(prob, CvxpyBackend)


def test_refuses_nonaffine_constraints_naming_the_rows() -> None:
    """A model that claims to be linear is caught symbolically; the message names its rows (one
    check with the qp back end: mgmpc.qp_form.refuse_nonaffine)."""
    class Liar(Model):
        is_linear = True

    def f(x, u):  # noqa: ANN001, ANN202
        return ca.vertcat(x[0] + 0.1 * x[1], x[1] - 0.1 * ca.sin(x[0]) + 0.1 * u[0])

    m = Liar("liar", ["a", "b"], ["u"], 0.1, f, state_set=Box([-3.0, -3.0], [3.0, 3.0]),
             input_set=Box([-1.0], [1.0]))
    prob = Problem([Stage(m, 3, QuadraticCost.build(2, 1, [1, 1], [0.1]))])
    with pytest.raises(UnsupportedProblemError,
                       match=r"back end 'cvxpy': constraints are not affine.*found 3 nonlinear "
                             r"row\(s\), e\.g\. .*dynamics"):
        Controller(prob, CvxpyBackend)


def test_bad_options_are_config_errors(robot) -> None:  # noqa: ANN001
    built, _ = robot
    with pytest.raises(ConfigError, match="accepted: solver, options, polish"):
        built.controller("cvxpy", solvr="clarabel")
    with pytest.raises(ConfigError, match="expected one of"):
        built.controller("cvxpy", solver="gurobi")
    with pytest.raises(ConfigError, match="not an allowed option"):
        built.controller("cvxpy", options={"not_a_setting": 1})
    with pytest.raises(ConfigError, match="max_iter"):
        built.controller("cvxpy", options={"max_iter": 0})
    with pytest.raises(ConfigError, match="'polish' must be true or false"):
        built.controller("cvxpy", polish="yes")


def test_uninstalled_solver_is_named_with_the_installed_ones(robot, monkeypatch) -> None:  # noqa: ANN001
    import mgmpc.plugins.backends.cvxpy_backend as cb

    built, _ = robot
    monkeypatch.setattr(cb, "installed_solvers", lambda: ("clarabel",))
    with pytest.raises(ConfigError, match=r"solver 'scs' is not installed; installed: \['clarabel'\]"):
        built.controller("cvxpy", solver="scs")


def test_iteration_limit_gives_the_setting_to_raise(robot) -> None:  # noqa: ANN001
    built, _ = robot
    be = built.controller("cvxpy", options={"max_iter": 2}).backend
    r = be.solve(built.x0, 0.0)
    assert not r.success and r.kind == "iteration-limit"
    assert be.limit_hint("iteration-limit") == "raise backend option 'options.max_iter' (now 2)"
