"""What the CasADi back end hands IPOPT: variable bounds, cold vs warm solves, the solver's own
time, and the rows it gives the controller to verify."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mgmpc.build import BuiltProblem, load
from mgmpc.plugins.backends.casadi_nlp import CasadiBackend
from mgmpc.transcription import Transcription


@pytest.fixture(scope="module")
def robot(examples_dir: Path) -> BuiltProblem:
    return load(examples_dir / "robot.toml")


def _backend(built: BuiltProblem, **options: object) -> CasadiBackend:
    return CasadiBackend(Transcription(built.problem.graph()), **options)  # type: ignore[arg-type]


def test_ipopt_sees_bounds_and_the_remaining_rows(robot: BuiltProblem) -> None:
    be = _backend(robot)
    nlp = be._nlp
    assert nlp["g"].shape[0] == 66  # of 354 transcription rows
    assert nlp["x"].shape[0] == be.transcription.nw


def test_cold_solve_ignores_the_warm_start_defaults(robot: BuiltProblem) -> None:
    # a cold solve with mgmpc's defaults equals one with IPOPT's own warm-start defaults given
    # explicitly; with the warm-start options (mu_init 1e-8, ...) it would take another path
    x0 = robot.x0
    a = _backend(robot).solve(x0, 0.0)
    b = _backend(robot, options={"ipopt.warm_start_init_point": "no",
                                 "ipopt.mu_init": 0.1}).solve(x0, 0.0)
    assert a.iterations == b.iterations
    assert np.array_equal(a.w, b.w)


def test_a_user_warm_start_option_applies_to_cold_solves_too(robot: BuiltProblem) -> None:
    x0 = robot.x0
    a = _backend(robot).solve(x0, 0.0)
    b = _backend(robot, options={"ipopt.mu_init": 1e-3}).solve(x0, 0.0)
    assert a.iterations != b.iterations


def test_warm_solve_uses_the_multipliers(robot: BuiltProblem) -> None:
    be = _backend(robot)
    x0 = robot.x0
    cold = be.solve(x0, 0.0)
    assert cold.lam_g is not None
    assert cold.lam_g.shape == (66 + be.transcription.nw,)  # solver rows, then the bounds
    warm = be.solve(x0, 0.0, cold.w, cold.lam_g)
    assert warm.success and warm.iterations <= 3 < cold.iterations
    assert np.max(np.abs(warm.w - cold.w)) < 1e-6
    # multipliers of another length (another back end's) give a cold solve, not an error
    again = be.solve(x0, 0.0, None, np.zeros(3))
    assert again.iterations == cold.iterations


def test_solve_time_is_the_solvers_own(robot: BuiltProblem) -> None:
    be = _backend(robot)
    r = be.solve(robot.x0, 0.0)
    assert r.solve_time_s == be._solver.stats()["t_wall_total"]
    assert r.solve_time_s > 0


@pytest.mark.parametrize("name", ["robot.toml", "robot_full.toml", "robot_drag.toml",
                                  "robot_tube_first.toml"])
def test_rows_given_to_the_controller_equal_the_transcription(examples_dir: Path,
                                                              name: str) -> None:
    built = load(examples_dir / name)
    be = _backend(built)
    tr = be.transcription
    x = built.x0
    for k in range(4):
        r = be.solve(x, 0.5 * k)
        assert r.g is not None
        g = tr.constraints(r.w, x)
        assert np.allclose(r.g, g, rtol=1e-14, atol=1e-14)
        x = built.problem.first_model.f(x, r.w[tr.layouts[0].U[:, 0]])


def test_a_bound_row_violation_is_still_caught(robot: BuiltProblem) -> None:
    # the rows that became variable bounds are still verified: an answer outside a bound fails
    from mgmpc.verification import check_solution

    be = _backend(robot)
    tr = be.transcription
    r = be.solve(robot.x0, 0.0)
    w = r.w.copy()
    aux = tr.layouts[1].W
    assert aux is not None
    w[aux[0]] = 3.5  # the exact-shift input Fx <= 3: a variable bound for IPOPT, in no other row
    chk = check_solution(tr, w, robot.x0, 0.0, 1e-6)
    assert not chk.ok and "exact-shift constraint Fx <= 3" in chk.reason
    assert chk.max_violation == pytest.approx(0.5)
