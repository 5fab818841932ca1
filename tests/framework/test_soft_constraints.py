"""Soft constraints: slack variables with exact penalties on every back end, reported per step."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from framework_helpers import variant

from mgmpc.build import load
from mgmpc.errors import ConfigError, InfeasibleError

SOFT = 'constraints.soft = { weight = 1000.0, norm = "l1" }\n'


@pytest.mark.parametrize("backend", ["cvxpy", "qp", "casadi"])
def test_start_outside_the_state_set_reaches_the_target_with_soft_constraints(
        closed_loop, backend: str) -> None:  # noqa: ANN001
    res = closed_loop("robot_soft.toml", backend, record_predictions=False)
    assert res.failure is None
    assert res.steps_to_target() == 22
    slack = np.array([s["slack_max"] for s in res.steps])
    # py(1) = py(0) + dt * vy(0) = 1.4 whatever the input: the first OCP needs 0.4 of slack on
    # py <= 1 at node 1, and none once the robot is back inside
    assert slack[0] == pytest.approx(0.4, abs=1e-6)
    # (1e-5, not 0: OSQP stops at eps 1e-7 on the scaled rows; its slacks of later steps are
    # 1e-30 .. 1.5e-6 depending on the warm start, against the 0.4 the first step needs)
    assert np.all(slack[1:] <= 1e-5)
    assert res.steps[0]["slack_sum"] == pytest.approx(0.4, abs=1e-5)  # exact l1: one row only


def test_without_soft_constraints_the_same_start_is_an_infeasible_error(
        tmp_path: Path, examples_dir: Path) -> None:
    path = variant(tmp_path, examples_dir, SOFT, "", name="robot_soft.toml")
    built = load(path)
    with pytest.raises(InfeasibleError, match=r"'py': 1\.4.*outside the state set of stage 1.*py=1\.4"):
        built.simulate(built.controller("cvxpy"), record_predictions=False)


def test_soft_rows_are_labelled_and_their_slack_is_in_the_step_result(examples_dir: Path) -> None:
    built = load(examples_dir / "robot_soft.toml")
    ctrl = built.controller("qp")
    tr = ctrl.transcription
    assert tr.slack_index.size == len(tr.soft_rows) > 0
    assert "(soft: with its slack)" in tr.label(tr.soft_rows[0], 0.0)
    assert tr.features() == {"soft": ["stage 1 ('detailed')"]}
    r = ctrl.step(built.x0, 0.0)
    assert r.slack.shape == tr.slack_index.shape
    assert r.slack.max() == pytest.approx(0.4, abs=1e-6)


def test_soft_selected_states_and_l2_penalty(tmp_path: Path, examples_dir: Path) -> None:
    path = variant(tmp_path, examples_dir, SOFT,
                   'constraints.soft = { weight = 1000.0, norm = "l2", states = ["py"] }\n',
                   name="robot_soft.toml")
    built = load(path)
    tr = built.controller("qp").transcription
    # only the rows on py: 2 per node of the detailed stage (py <= 1, -py <= 1), nodes 1..5, and
    # node 6 (the exact shift's successor of the switch state, which belongs to the stage)
    assert len(tr.soft_rows) == 2 * 6
    r = built.controller("cvxpy").step(built.x0, 0.0)
    # l2 is not exact: a little more slack than the forced 0.4 buys a cheaper trajectory
    assert r.slack.max() >= 0.4 - 1e-6


def test_soft_obstacle_window(tmp_path: Path, examples_dir: Path) -> None:
    path = variant(tmp_path, examples_dir, 'states = { py = [0.4, 1.0] }',
                   'states = { py = [0.4, 1.0] }\nsoft = { weight = 50.0 }')
    built = load(path)
    tr = built.controller("qp").transcription
    assert tr.soft_rows and tr.features() == {"soft": ["stage 1 ('detailed')",
                                                       "stage 2 ('coarse')"]}
    res = built.simulate(built.controller("qp"), record_predictions=False)
    assert res.failure is None and res.steps_to_target() is not None


@pytest.mark.parametrize(("old", "new", "message"), [
    (SOFT, 'constraints.soft = { weight = 0.0 }\n', r"soft\.weight: Input should be greater than 0"),
    (SOFT, 'constraints.soft = { weight = inf }\n', r"soft\.weight"),
    (SOFT, 'constraints.soft = { weight = 1.0, norm = "l3" }\n', r"soft\.norm: Input should be 'l1' or 'l2'"),
    (SOFT, 'constraints.soft = { weight = 1.0, states = ["pz"] }\n',
     r"constraints\.soft\.states: unknown name 'pz'"),
    (SOFT, 'constraints.soft = { weigth = 1.0 }\n', r"unknown key 'weigth'; did you mean 'weight'"),
    (SOFT, 'constraints.soft = 3\n', r"constraints\.soft"),
])
def test_bad_soft_input_is_a_clear_config_error(tmp_path: Path, examples_dir: Path, old: str,
                                                 new: str, message: str) -> None:
    path = variant(tmp_path, examples_dir, old, new, name="robot_soft.toml")
    with pytest.raises(ConfigError, match=message):
        load(path)


def test_bad_soft_window_is_a_clear_config_error(tmp_path: Path, examples_dir: Path) -> None:
    path = variant(tmp_path, examples_dir, 'states = { py = [0.4, 1.0] }',
                   'states = { py = [0.4, 1.0] }\nsoft = { weight = 1.0, states = ["py"] }')
    with pytest.raises(ConfigError, match=r"obstacles\[0\]\.soft\.states: unknown key"):
        load(path)
