"""The QP back end against the CasADi (IPOPT) back end: same closed loop, same optima, clear refusals."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mgmpc import Box, Controller, Problem, QuadraticCost, Stage, Transition
from mgmpc.build import load
from mgmpc.errors import ConfigError, UnsupportedProblemError
from mgmpc.model import LinearModel, Model
from mgmpc.plugins.backends.casadi_nlp import CasadiBackend
from mgmpc.plugins.backends.qp import DEFAULT_SOLVER, SOLVERS, QPBackend
from mgmpc.plugins.linear import select_projection

# The reference IPOPT solves with exact bounds: by default IPOPT relaxes every bound by a relative
# 1e-8 (bound_relax_factor), which on the robot's degenerate rows moves its optimum by ~1e-4 in the
# first input (measured: 1.0e-4 closed-loop state difference with the relaxation, 1.9e-5 without),
# while the QP solvers enforce the constraints exactly. So the comparison below measures the QP
# back end, not IPOPT's bound relaxation. The cold first solve starts at mu_init = 1e-3: from IPOPT's
# default 0.1 with exact bounds it stops 1.1e-3 above the optimum's objective (1e-4 in the first
# input) and still reports Solve_Succeeded (measured; closed-loop states 1.0e-4 from DAQP's, against
# 3.0e-5 with mu_init = 1e-3).
IPOPT_TIGHT = {"ipopt.bound_relax_factor": 0.0, "ipopt.mu_init": 1e-3}


@pytest.fixture(scope="module")
def robot(examples_dir: Path):  # noqa: ANN201
    built = load(examples_dir / "robot.toml")
    ref = built.simulate(built.controller("casadi", options=IPOPT_TIGHT), record_predictions=False)
    return built, ref


# DAQP (active set) and OSQP (polished) land on the vertex IPOPT converges to; PIQP (interior
# point) stops 1e-9 away from it, which over 40 closed-loop steps moves the states by ~4e-4.
TOL = {"daqp": 1e-4, "osqp": 1e-4, "piqp": 1e-3}


@pytest.mark.parametrize("solver", sorted(SOLVERS))
def test_closed_loop_matches_casadi_on_robot(robot, closed_loop, solver: str) -> None:  # noqa: ANN001
    _, ref = robot
    res = closed_loop("robot.toml", f"qp:{solver}", record_predictions=False)
    assert all(s["success"] for s in res.steps), {s["status"] for s in res.steps}
    assert np.abs(res.states - ref.states).max() <= TOL[solver]
    assert res.steps_to_target() == ref.steps_to_target() is not None


def test_default_solver_is_offered() -> None:
    assert DEFAULT_SOLVER in SOLVERS


# ------------------------------------------------------------------ random linear problems
def _stable(draw: st.DrawFn, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    entries = st.integers(-20, 20).map(lambda k: k / 20)  # no subnormal coefficients
    A = np.array(draw(st.lists(entries, min_size=n * n, max_size=n * n))).reshape(n, n)
    A *= 0.9 / max(np.linalg.norm(A, 2), 0.9)  # ||A||_2 <= 0.9: u = 0 keeps x inside the box
    B = np.array(draw(st.lists(entries, min_size=n * m, max_size=n * m))).reshape(n, m)
    return A, B


@st.composite
def linear_problems(draw: st.DrawFn) -> tuple[Problem, np.ndarray]:
    n, m = draw(st.integers(1, 3)), draw(st.integers(1, 2))
    A, B = _stable(draw, n, m)
    xs, us = [f"x{i}" for i in range(n)], [f"u{j}" for j in range(m)]
    umax = draw(st.floats(0.05, 1.0))
    fine = LinearModel("fine", xs, us, 0.1, A, B, state_set=Box(-5 * np.ones(n), 5 * np.ones(n)),
                       input_set=Box(-umax * np.ones(m), umax * np.ones(m)))
    q = draw(st.lists(st.floats(0.1, 10.0), min_size=n, max_size=n))
    r = draw(st.lists(st.floats(0.01, 1.0), min_size=m, max_size=m))
    ref = draw(st.lists(st.floats(-3.0, 3.0), min_size=n, max_size=n))
    stages = [Stage(fine, draw(st.integers(2, 6)), QuadraticCost.build(n, m, q, r, x_ref=ref))]
    transitions = []
    if draw(st.booleans()):  # a coarse second stage: the first state, driven by the first input
        a2 = draw(st.floats(0.0, 0.95))
        coarse = LinearModel("coarse", ["z"], ["v"], 0.2, [[a2]], [[draw(st.floats(0.1, 1.0))]],
                             state_set=Box([-5.0], [5.0]), input_set=Box([-umax], [umax]))
        stages.append(Stage(coarse, draw(st.integers(2, 6)),
                            QuadraticCost.build(1, 1, [q[0]], [r[0]], x_ref=[ref[0]])))
        transitions.append(Transition(select_projection("sel", fine, coarse, ["x0"], ["u0"])))
    x0 = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=n, max_size=n))) / np.sqrt(n)
    return Problem(stages, transitions, name="random"), x0


@settings(max_examples=10, deadline=None)
@given(linear_problems(), st.sampled_from(sorted(SOLVERS)))
def test_qp_optimum_matches_ipopt_on_random_linear_problems(case, solver: str) -> None:  # noqa: ANN001
    problem, x0 = case
    ipopt = Controller(problem, CasadiBackend, {"options": {"ipopt.tol": 1e-10, **IPOPT_TIGHT}})
    qp = Controller(problem, QPBackend, {"solver": solver})
    r_ip, r_qp = ipopt.step(x0, 0.0), qp.step(x0, 0.0)
    assert r_qp.success, r_qp.status
    assert r_qp.objective == pytest.approx(r_ip.objective, rel=1e-5, abs=1e-6)
    tr = qp.transcription
    assert tr.violation(r_qp.w, x0, 0.0).max(initial=0.0) <= 1e-6
    assert tr.objective(r_qp.w, x0) == pytest.approx(r_qp.objective, rel=1e-9, abs=1e-9)


# ------------------------------------------------------------------ refusals
def _pendulum_problem() -> Problem:
    def f(x, u):  # noqa: ANN001, ANN202
        return ca.vertcat(x[0] + 0.1 * x[1], x[1] - 0.1 * ca.sin(x[0]) + 0.1 * u[0])

    m = Model("pendulum", ["theta", "omega"], ["torque"], 0.1, f,
              state_set=Box([-3.0, -3.0], [3.0, 3.0]), input_set=Box([-1.0], [1.0]))
    return Problem([Stage(m, 5, QuadraticCost.build(2, 1, [1, 1], [0.1]))], name="pendulum")


def test_refuses_nonlinear_model_naming_it() -> None:
    with pytest.raises(UnsupportedProblemError, match="pendulum"):
        Controller(_pendulum_problem(), QPBackend)


def test_refuses_nonaffine_constraints_even_if_model_claims_linear() -> None:
    class Liar(Model):
        is_linear = True

    def f(x, u):  # noqa: ANN001, ANN202
        return ca.vertcat(x[0] + 0.1 * x[1] ** 2, x[1] + 0.1 * u[0])

    m = Liar("liar", ["a", "b"], ["u"], 0.1, f, state_set=Box([-3.0, -3.0], [3.0, 3.0]),
             input_set=Box([-1.0], [1.0]))
    with pytest.raises(UnsupportedProblemError, match="dynamics"):
        Controller(Problem([Stage(m, 3, QuadraticCost.build(2, 1, [1, 1], [0.1]))]), QPBackend)


def test_unknown_option_is_a_config_error(examples_dir: Path) -> None:
    built = load(examples_dir / "robot.toml")
    with pytest.raises(ConfigError, match="accepted: solver, options"):
        built.controller("qp", solvr="osqp")
    with pytest.raises(ConfigError, match="expected one of"):
        built.controller("qp", solver="gurobi")
    with pytest.raises(ConfigError, match="not an allowed option"):
        built.controller("qp", solver="osqp", options={"not_a_setting": 1})


def test_fallback_solver_answers_when_osqp_fails(examples_dir: Path) -> None:
    """OSQP stops at its iteration limit on the degenerate first OCP of the tube example; the
    default fallback (DAQP) answers and the status says so."""
    from mgmpc.errors import SolverError

    built = load(examples_dir / "robot_tube_first.toml")
    r = built.controller("qp", solver="osqp").step(built.x0, 0.0)
    assert r.success and r.outcome == "fallback solver"
    assert r.status == "daqp: optimal (fallback solver) [rejected: osqp: maximum iterations reached]"
    ref = built.controller("qp", solver="daqp").step(built.x0, 0.0)
    np.testing.assert_allclose(r.u, ref.u, atol=1e-9)
    # no fallback: the OCP is feasible (phase 1 says so), so the error is the iteration limit with
    # the setting to raise, not infeasibility advice
    with pytest.raises(SolverError, match=r"iteration limit: raise backend option "
                       r"'options.max_iter' \(now 4000\)") as err:
        built.controller("qp", solver="osqp", fallback=None).step(built.x0, 0.0)
    assert "Relax these bounds" not in str(err.value)
    with pytest.raises(ConfigError, match="unknown fallback solver 'gurobi'"):
        built.controller("qp", fallback="gurobi")
