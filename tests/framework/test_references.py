"""References by time: tables in problem files, functions of t in Python, on every back end."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from framework_helpers import variant

from mgmpc import Box, Controller, Problem, QuadraticCost, Stage
from mgmpc.build import load
from mgmpc.errors import ConfigError
from mgmpc.model import LinearModel
from mgmpc.plugins.backends.cvxpy_backend import CvxpyBackend
from mgmpc.plugins.backends.qp import QPBackend
from mgmpc.transcription import Transcription

TABLE = "x_ref_table = { t = [0.0, 4.0, 8.0, 12.0, 16.0], states = { px = [0.0, 6.0, 12.0, 18.0, 24.0], " \
        "py = [0.0, 0.5, -0.5, 0.5, 0.0] } }\n"


@pytest.fixture(scope="module")
def tracking(example_problem, closed_loop):  # noqa: ANN001, ANN201
    return example_problem("robot_tracking.toml"), {
        b: closed_loop("robot_tracking.toml", b, record_predictions=False)
        for b in ("qp", "cvxpy", "casadi")}


def test_moving_target_is_tracked_on_every_back_end(tracking) -> None:  # noqa: ANN001
    built, runs = tracking
    ref = built.problem.stages[0].cost.x_ref_t
    for name, res in runs.items():
        assert res.failure is None, name
        assert res.steps_to_target() == 33, name
        r = ref(res.time)
        # it follows the weave in py and stays within a step's travel behind in px
        assert np.abs(res.states[2] - r[:, 2]).max() <= 0.07, name
        assert np.abs(res.states[0] - r[:, 0]).max() <= 0.76, name
        assert res.states[2, 8] == pytest.approx(0.49, abs=0.02)  # t = 4 s: the target's py 0.5
    assert np.abs(runs["qp"].states - runs["cvxpy"].states).max() <= 1e-5
    assert np.abs(runs["qp"].states - runs["casadi"].states).max() <= 1e-2


def _integrator(x_ref_t=None) -> Problem:  # noqa: ANN001
    m = LinearModel("int2", ["a", "b"], ["u"], 0.5, A=[[1.0, 0.5], [0.0, 1.0]], B=[[0.0], [0.5]],
                    state_set=Box([-10.0, -5.0], [10.0, 5.0]), input_set=Box([-1.0], [1.0]))
    cost = QuadraticCost.build(2, 1, [2.0, 0.5], [0.1], P=[[3.0, 0.2], [0.2, 1.0]], x_ref=[1.0, 0.0])
    return Problem([Stage(m, 6, replace(cost, x_ref_t=x_ref_t))], name="int2")


def test_reference_terms_equal_the_cost_with_that_reference() -> None:
    target = np.array([3.0, -0.5])
    moving = Transcription(_integrator(lambda t: np.tile(target, (np.size(t), 1))).graph())
    fixed_prob = _integrator()
    c0 = fixed_prob.stages[0].cost
    fixed_prob.stages[0].cost = replace(c0, x_ref=target)
    fixed = Transcription(fixed_prob.graph())
    rng = np.random.default_rng(1)
    for _ in range(5):
        w, x0 = rng.standard_normal(moving.nw), rng.standard_normal(2)
        assert moving.objective_at(w, x0, 2.0) == pytest.approx(fixed.objective(w, x0), rel=1e-12)


def test_function_of_t_on_qp_and_cvxpy() -> None:
    prob = _integrator(lambda t: np.column_stack([np.sin(0.3 * np.asarray(t)), np.zeros(np.size(t))]))
    qp, cv = Controller(prob, QPBackend), Controller(prob, CvxpyBackend)
    x = np.array([0.0, 0.0])
    for k in range(6):
        a, b = qp.step(x, 0.5 * k), cv.step(x, 0.5 * k)
        assert np.abs(a.u - b.u).max() <= 1e-6
        assert a.objective == pytest.approx(b.objective, rel=1e-6, abs=1e-9)
        x = np.array([[1.0, 0.5], [0.0, 1.0]]) @ x + np.array([0.0, 0.5]) * a.u
    assert x[0] > 0.3  # it followed sin(0.3 t) upwards


@pytest.mark.parametrize(("new", "message"), [
    ("x_ref_table = { t = [0.0, 0.0], states = { px = [1.0, 2.0] } }\n", r"t must be strictly increasing"),
    ("x_ref_table = { t = [0.0, 1.0], states = { px = [1.0] } }\n",
     r"states\.px has 1 values for 2 times"),
    ("x_ref_table = { t = [0.0], states = { px = [1.0] } }\n", r"x_ref_table\.t"),
    ("x_ref_table = { t = [0.0, 1.0], states = { pz = [1.0, 2.0] } }\n",
     r"x_ref_table\.states: unknown name 'pz'"),
    ("x_ref_table = { t = [0.0, inf], states = { px = [1.0, 2.0] } }\n", r"x_ref_table\.t"),
    ("x_ref_table = { t = [0.0, 1.0], states = {} }\n", r"x_ref_table\.states"),
    ("x_ref_table = { t = [0.0, 1.0], state = { px = [0.0, 1.0] } }\n", r"unknown key 'state'"),
])
def test_bad_reference_table(tmp_path: Path, examples_dir: Path, new: str, message: str) -> None:
    path = variant(tmp_path, examples_dir, TABLE, new, name="robot_tracking.toml")
    with pytest.raises(ConfigError, match=message):
        load(path)
