"""The public strategies and properties (``mgmpc.proofs.strategies`` / ``.properties``)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st
from hypothesis.errors import InvalidArgument

from mgmpc.build import BuiltProblem
from mgmpc.errors import CheckError
from mgmpc.proofs import properties, strategies
from mgmpc.proofs.strategies import (
    disturbance_sequences,
    feasible_initial_states,
    points_in,
    times,
)
from mgmpc.sets import Box, Polytope, TimeVaryingSet, TimeWindow


def test_all_is_exported() -> None:
    assert set(strategies.__all__) >= {"points_in", "feasible_initial_states",
                                       "disturbance_sequences", "times"}
    assert "assert_recursively_feasible" in properties.__all__


TRI = Polytope([[-1, 0], [0, -1], [1, 1]], [0, 0, 1])
TV = TimeVaryingSet(Box([0, -1], [30, 1]), [TimeWindow(3.0, 3.5, Box([-np.inf, 0.4],
                                                                   [np.inf, 1.0]))])


@given(points_in(TRI))
def test_points_in_polytope(x: np.ndarray) -> None:
    assert TRI.contains(x)


@given(st.data())
def test_points_in_time_varying_set_with_strategy_arguments(data: st.DataObject) -> None:
    t = data.draw(st.sampled_from([0.0, 3.25]))
    x = data.draw(points_in(st.just(TV), t=st.just(t)))
    assert TV.contains(x, t)
    if t == 3.25:
        assert x[1] >= 0.4 - 1e-12


@given(times(start=1.0, stop=3.0, dt=0.5))
def test_times_on_the_grid(t: float) -> None:
    assert t in {1.0, 1.5, 2.0, 2.5, 3.0}


@given(disturbance_sequences(Box([-0.1, -0.2], [0.1, 0.2]), st.integers(0, 4)))
def test_disturbance_sequences(seq: np.ndarray) -> None:
    assert seq.ndim == 2 and seq.shape[1] == 2 and seq.shape[0] <= 4
    assert np.all(np.abs(seq) <= [0.1, 0.2])


@pytest.mark.parametrize(("call", "needle"), [
    (lambda: points_in([0, 1]), "set_=[0, 1] (type=list)"),
    (lambda: points_in(TRI, t="now"), "t='now' (type=str)"),
    (lambda: points_in(TRI, width=8), "width=8 (type=int)"),
    (lambda: times(dt=0.0), "dt=0.0 (type=float)"),
    (lambda: times(start=2.0, stop=1.0), "stop=1.0 (type=float)"),
    (lambda: disturbance_sequences(TRI, -1), "length=-1 (type=int)"),
    (lambda: disturbance_sequences("D", 2), "D='D' (type=str)"),
    (lambda: feasible_initial_states("robot.toml"), "problem='robot.toml' (type=str)"),
])
def test_invalid_arguments_name_the_value_and_type(call, needle: str) -> None:  # noqa: ANN001
    with pytest.raises(InvalidArgument) as exc:
        call()
    assert needle in str(exc.value)


def test_invalid_argument_inside_a_strategy_value() -> None:
    @given(points_in(st.just("box")))
    @settings(max_examples=1)
    def inner(x: np.ndarray) -> None:
        pass

    with pytest.raises(InvalidArgument, match=r"set_='box' \(type=str\)"):
        inner()


def test_feasible_initial_states_and_shift_property(robot_paper: BuiltProblem,
                                                    robot: BuiltProblem) -> None:
    found: list[str] = []

    @given(feasible_initial_states(robot, t=times(start=0.0, stop=4.0, dt=0.5)))
    @settings(max_examples=3, deadline=None, database=None)
    def exact(s: strategies.InitialState) -> None:
        assert robot.problem.stages[0].state_set.contains(s.x0, s.t)
        properties.assert_shift_feasible(robot, s.x0, s.t)

    exact()

    # no shrinking: every state of robot_paper fails at step 2, so hypothesis's shrinking (about
    # 110 more shift checks, 10 s) would only look for a smaller state with the same failure
    @given(feasible_initial_states(robot_paper))
    @settings(max_examples=3, deadline=None, database=None,
              phases=[Phase.explicit, Phase.reuse, Phase.generate])
    def paper(s: strategies.InitialState) -> None:
        try:
            properties.assert_shift_feasible(robot_paper, s.x0, s.t)
        except CheckError as exc:
            found.append(exc.counterexample["failing_step"])
            raise

    with pytest.raises(CheckError):
        paper()
    assert found and found[-1].startswith("step 2")


def test_properties_raise_check_error_with_counterexample(robot: BuiltProblem) -> None:
    assert properties.assert_model_consistent(robot).status == "holds"
    assert properties.assert_projection_surjective(robot.problem).status == "holds"
    with pytest.raises(CheckError) as exc:
        properties.assert_initially_feasible(robot, x0=[0.0, 0.0, 0.9, 3.0])
    ce = exc.value.counterexample
    assert ce["x0"] == [0.0, 0.0, 0.9, 3.0]
    assert any("py <= 1" in c for c in ce["constraints"])
    with pytest.raises(CheckError, match="unknown obligation"):
        properties.assert_obligation(robot, "nope")
    with pytest.raises(CheckError, match="expected problem to be a Problem"):
        properties.assert_tube_feasible(42)


def test_the_lp_certificate_skips_only_solves_that_cannot_pass(robot: BuiltProblem,
                                                              monkeypatch) -> None:  # noqa: ANN001
    """first_ocp_feasible gives the solver's own answer at every state; the solves it skips are
    those LP phase 1 certifies infeasible by more than the margin (the state far off)."""
    from mgmpc.proofs.feasibility import lp_phase1

    prob = robot.problem
    ctrl = strategies._controller(prob, robot.backend, dict(robot.backend_options), 1e-6)
    solver = ctrl.backend_at(0.0)
    assert solver.stateless
    solves: list[np.ndarray] = []
    real = type(solver).solve
    monkeypatch.setattr(solver, "solve", lambda x0, t, *a: (solves.append(x0), real(
        solver, x0, t, *a))[1])
    X = prob.stages[0].state_set.at(0.0)
    lb, ub = X.bounding_box().lb, X.bounding_box().ub
    grid = [lb + f * (ub - lb) for f in np.linspace(0.02, 0.98, 7)]
    kinds = []
    for x0 in grid:
        before = len(solves)
        got = strategies.first_ocp_feasible(robot, x0, 0.0)
        res = real(solver, x0, 0.0)  # the solver's answer, as without the certificate
        want = bool(res.success) and float(ctrl.transcription.violation(
            res.w, x0, 0.0).max(initial=0.0)) <= 1e-6
        assert got == want, x0
        s, _ = lp_phase1(ctrl.transcription, x0, 0.0)
        skipped = len(solves) == before
        assert skipped == (s > strategies._LP_MARGIN * 2e-6), (x0, s)
        kinds.append((got, skipped))
    assert {(True, False), (False, True)} <= set(kinds), kinds  # both cases were met


def test_points_in_is_built_once_per_set() -> None:
    from mgmpc.proofs.strategies import _points

    assert _points(TRI, 64) is _points(TRI, 64) and _points(TRI, 64) is not _points(TRI, 32)
