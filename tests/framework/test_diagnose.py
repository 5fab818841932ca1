"""The diagnosis beside the transcription (mgmpc.diagnose): built once, shared, same text."""

from __future__ import annotations

import numpy as np
import pytest

from mgmpc import diagnose as dg
from mgmpc.build import load
from mgmpc.errors import InfeasibleError
from mgmpc.transcription import Transcription


@pytest.fixture(scope="module")
def infeasible(examples_dir):  # type: ignore[no-untyped-def]
    built = load(examples_dir / "robot.toml")
    ctrl = built.controller("qp")
    r = ctrl.step(built.x0, 0.0)
    x = ctrl.problem.first_model.f(built.x0, r.u)
    x[0], x[1] = 29.9, 3.0  # px near its upper bound at full speed: no input stops it in time
    return ctrl, np.asarray(x, float)


def test_elastic_problem_is_built_once_per_transcription(infeasible) -> None:  # type: ignore[no-untyped-def]
    ctrl, _ = infeasible
    tr: Transcription = ctrl.transcriptions[0]
    first = dg.elastic_problem(tr)
    assert dg.elastic_problem(tr) is first
    other = Transcription(ctrl.graphs[0])
    assert dg.elastic_problem(other) is not first
    assert first.eq.size + first.ineq.size == tr.ng


def test_diagnosis_without_a_controller_matches_the_controllers(infeasible) -> None:  # type: ignore[no-untyped-def]
    ctrl, x = infeasible
    tr = ctrl.transcription_at(0.5)
    text = dg.diagnose(tr, x, 0.5, ctrl.feas_tol)
    assert text == ctrl.diagnose(x, 0.5)
    assert "needs relaxing by" in text
    lines, decided = dg.elastic_problem(tr).solve(x, 0.5, ctrl.feas_tol, top=2)
    assert decided and 1 <= len(lines) <= 2
    assert text.splitlines()[:len(lines)] == lines
    with pytest.raises(InfeasibleError) as info:
        ctrl.step(x, 0.5)
    assert all(line in str(info.value) for line in lines)


def test_a_feasible_state_needs_no_relaxing(infeasible) -> None:  # type: ignore[no-untyped-def]
    ctrl, _ = infeasible
    tr = ctrl.transcriptions[0]
    x0 = np.zeros(tr.nx0)
    lines, decided = dg.elastic_problem(tr).solve(x0, 0.0)
    assert decided and lines == []
    assert dg.diagnose(tr, x0, 0.0) == dg.NO_RELAXATION
