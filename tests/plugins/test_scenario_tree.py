"""Scheme ``scenario-tree``: tree shape, weights, non-anticipativity, branch feasibility."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pytest
import tomllib

from mgmpc import Box, Controller, Problem, QuadraticCost, Stage
from mgmpc.build import BuiltProblem, build_problem
from mgmpc.config import ProblemSpec
from mgmpc.errors import SchemeError
from mgmpc.model import Model
from mgmpc.plugins.backends.casadi_nlp import CasadiBackend
from mgmpc.plugins.schemes.scenario_tree import ScenarioTreeScheme

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
REAL = [{}, {"vx": 0.05, "vy": 0.05}, {"vx": -0.05, "vy": -0.05}]


def _built(scheme: dict[str, Any] | None, file: str = "robot.toml") -> BuiltProblem:
    data = tomllib.loads((EXAMPLES / file).read_text())
    if scheme is None:
        data["stages"][0].pop("scheme", None)
    else:
        data["stages"][0]["scheme"] = scheme
    return build_problem(ProblemSpec.model_validate(data), source=file)


def _tree(realisations: list[dict[str, float]], weights: list[float] | None = None,
          robust_horizon: int = 1) -> BuiltProblem:
    params: dict[str, Any] = {"realisations": realisations, "robust_horizon": robust_horizon}
    if weights is not None:
        params["weights"] = weights
    return _built({"plugin": "scenario-tree", "params": params})


@pytest.fixture(scope="module")
def example() -> tuple[BuiltProblem, Controller, Any]:
    built = _tree(REAL, [0.5, 0.25, 0.25], robust_horizon=2)
    ctrl = built.controller()
    r = ctrl.step(built.x0, 0.0)
    return built, ctrl, r


def test_tree_shape_and_weights(example: tuple[BuiltProblem, Controller, Any]) -> None:
    built, ctrl, _ = example
    g = ctrl.graph
    stage1 = [s for s in g.segments if s.stage == 0]
    assert len(stage1) == 1 + 3 + 9 and len(g.segments) == 13 + 9
    assert len(g.leaves()) == 9 and all(g.segments[i].stage == 1 for i in g.leaves())
    root = g.segments[0]
    assert root.steps == 0 and g.children(0) == [1, 2, 3]
    assert [s.steps for s in stage1[1:4]] == [0, 0, 0] and all(s.steps == 3 for s in stage1[4:])
    assert all(s.link == "continue" for s in stage1[1:]) and g.horizon_steps == 20
    for level in (1, 2):
        w = [s.weight for s in stage1 if s.tree.level == level]
        assert sum(w) == pytest.approx(1.0, abs=1e-12)
    eff = ctrl.transcription.weights
    assert sum(eff[i] for i in g.leaves()) == pytest.approx(1.0, abs=1e-12)
    assert eff[g.leaves()[0]] == pytest.approx(0.25)  # branch (0, 0): 0.5 * 0.5
    leaf_d = {s.tree.branch: s.disturbance for s in stage1[4:]}
    np.testing.assert_allclose(leaf_d[(1, 2)], [0, -0.05, 0, -0.05])


def test_non_anticipativity_one_shared_first_input(
        example: tuple[BuiltProblem, Controller, Any]) -> None:
    built, ctrl, r = example
    tr, g = ctrl.transcription, ctrl.graph
    assert tr.layouts[0].U.shape == (2, 1)  # the root owns the only u(0)
    trajs = tr.unpack(r.w)
    X0, U0 = trajs[0]
    np.testing.assert_allclose(r.u, U0[:, 0])
    m = g.root.model
    for c in g.children(0):  # every branch starts from f(x0, u(0)) + d_j with the same u(0)
        Xc = trajs[c][0]
        np.testing.assert_allclose(Xc[:, 0] - m.f(built.x0, U0[:, 0]), g.segments[c].disturbance,
                                   atol=1e-7)
    # the branches do differ: the disturbance realisations make their states different
    assert np.ptp([trajs[c][0][1, 0] for c in g.children(0)]) == pytest.approx(0.1, abs=1e-6)


def test_solved_tree_respects_constraints_in_every_branch(
        example: tuple[BuiltProblem, Controller, Any]) -> None:
    _, ctrl, r = example
    assert r.success
    tr, g = ctrl.transcription, ctrl.graph
    for i, (seg, (X, U)) in enumerate(zip(g.segments, tr.unpack(r.w), strict=True)):
        nodes = range(1 if i == 0 else 0, X.shape[1])
        for j in nodes:
            t = seg.t_offset + seg.dt * j
            assert seg.state_set.violation(X[:, j], t) <= 1e-6, (seg.label, j)
        for j in range(U.shape[1]):
            assert seg.input_set.violation(U[:, j]) <= 1e-6, (seg.label, j)
        if seg.terminal_set is not None and i in g.leaves():
            assert seg.terminal_set.violation(X[:, -1]) <= 1e-6
    assert float(tr.violation(r.w, np.zeros(4), 0.0).max()) <= 1e-6


def test_single_zero_realisation_equals_nominal() -> None:
    # a cold IPOPT start (mu_init 0.1): with the controller's warm-start defaults the nominal OCP
    # stops at "acceptable level", 1e-3 (1e-7 relative) off in the objective
    opts = {"options": {"ipopt.mu_init": 0.1, "ipopt.warm_start_init_point": "no"}}
    nom = _built(None).controller("casadi", **opts).step(np.zeros(4), 0.0)
    tree = _tree([{}]).controller("casadi", **opts).step(np.zeros(4), 0.0)
    assert nom.success and tree.success
    assert tree.objective == pytest.approx(nom.objective, abs=1e-6)
    np.testing.assert_allclose(tree.u, nom.u, atol=1e-6)


def test_scenario_example_closed_loop_is_feasible(closed_loop) -> None:  # noqa: ANN001
    res = closed_loop("robot_scenario.toml")
    assert all(s["success"] for s in res.steps)
    assert res.summary()["max_violation"] <= 1e-6 and res.steps_to_target() is not None


def test_nonlinear_model_is_accepted() -> None:
    pend = Model("pendulum", ("th", "om"), ("tau",), 0.1,
                 lambda x, u: ca.vertcat(x[0] + 0.1 * x[1], x[1] + 0.1 * (-ca.sin(x[0]) + u[0])),
                 state_set=Box([-1, -2], [1, 2]), input_set=Box([-1], [1]))
    sch = ScenarioTreeScheme([{"om": 0.02}, {"om": -0.02}], robust_horizon=2)
    prob = Problem([Stage(pend, 8, QuadraticCost.build(2, 1, [1, 1], [0.1]), scheme=sch)])
    ctrl = Controller(prob, CasadiBackend)
    r = ctrl.step(np.array([0.5, 0.0]), 0.0)
    assert r.success and len(ctrl.graph.leaves()) == 4
    assert float(ctrl.transcription.violation(r.w, np.array([0.5, 0.0]), 0.0).max()) <= 1e-6


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(SchemeError, match="did you mean 'vx'"):
        _tree([{"vxx": 0.1}]).problem.graph()
    with pytest.raises(SchemeError, match="robust_horizon = 9 exceeds"):
        _tree([{}], robust_horizon=9).problem.graph()
    with pytest.raises(SchemeError, match="one weight per realisation"):
        ScenarioTreeScheme([{}, {}], [1.0])
    with pytest.raises(SchemeError, match="positive"):
        ScenarioTreeScheme([{}, {}], [1.0, 0.0])
