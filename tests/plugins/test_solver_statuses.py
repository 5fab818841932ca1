"""Every solver adapter maps its solver's statuses to normalised ones and keeps the raw one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mgmpc.backend import NORMALISED_STATUSES, classify_status
from mgmpc.build import load
from mgmpc.plugins.backends.qp import QPBackend
from mgmpc.plugins.backends.qp_solvers import ADAPTERS, DAQPSolver, OSQPSolver, PIQPSolver


def test_every_status_of_every_solver_is_mapped() -> None:
    import osqp
    import piqp

    for cls in ADAPTERS.values():
        assert set(cls.status_map.values()) <= set(NORMALISED_STATUSES), cls.name
    assert {s.name for s in osqp.SolverStatus} == set(OSQPSolver.status_map)
    assert {n for n in dir(piqp) if n.startswith("PIQP_")} == set(PIQPSolver.status_map)
    assert set(range(-6, 3)) - {0} == set(DAQPSolver.status_map)


@pytest.fixture(scope="module")
def robot_tr(examples_dir: Path):  # noqa: ANN201
    built = load(examples_dir / "robot.toml")
    return built, built.controller("qp").backend.transcription


@pytest.mark.parametrize("solver", sorted(ADAPTERS))
def test_optimal_and_infeasible_answers(robot_tr, solver: str) -> None:  # noqa: ANN001
    built, tr = robot_tr
    be = QPBackend(tr, solver=solver, fallback=None)
    ok = be.solve(built.x0, 0.0)
    assert ok.normalised == "optimal" and ok.success and ok.kind == "optimal"
    assert ok.status.startswith(f"{solver}: ")  # the raw status, named by its solver
    # a measured state outside every admissible set: the initial-state equality meets px >= 0
    bad = be.solve(np.array([-5.0, 0.0, 0.0, 0.0]), 0.0)
    assert not bad.success and bad.normalised in ("infeasible", "error", "max_iter")
    assert bad.kind == classify_status(bad.status, False, bad.normalised)


def test_an_iteration_limit_is_normalised_and_named(robot_tr) -> None:  # noqa: ANN001
    built, tr = robot_tr
    be = QPBackend(tr, solver="osqp", options={"max_iter": 2, "polishing": False},
                   fallback=None)
    r = be.solve(built.x0, 0.0)
    assert r.normalised == "max_iter" and not r.success
    assert "maximum iterations" in r.status and r.kind == "iteration-limit"
    assert be.limit_hint(r.kind) == "raise backend option 'options.max_iter' (now 2)"
    d = QPBackend(tr, solver="daqp", options={"iter_limit": 1}, fallback=None).solve(built.x0, 0.0)
    assert d.normalised == "max_iter" and d.status == "daqp: iteration limit"


def test_the_normalised_status_decides_the_kind() -> None:
    """A raw status text that reads like another kind does not override the adapter's map."""
    assert classify_status("osqp: solved inaccurate", False, "optimal_inaccurate") == "numerical"
    assert classify_status("weird text", False, "time_limit") == "time-limit"
    assert classify_status("Maximum_Iterations_Exceeded", False) == "iteration-limit"  # no map


def test_ipopt_statuses_are_normalised(robot_tr) -> None:  # noqa: ANN001
    from mgmpc.plugins.backends.casadi_nlp import STATUS_MAP, CasadiBackend

    assert set(STATUS_MAP.values()) <= set(NORMALISED_STATUSES)
    built, tr = robot_tr
    ok = CasadiBackend(tr).solve(built.x0, 0.0)
    assert ok.normalised == "optimal" and ok.status == "Solve_Succeeded"
    lim = CasadiBackend(tr, options={"ipopt.max_iter": 2}).solve(built.x0, 0.0)
    assert lim.normalised == "max_iter" and lim.status == "Maximum_Iterations_Exceeded"
    assert lim.kind == "iteration-limit"
