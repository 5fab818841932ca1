"""The closed-loop state machine: certified problem passes, the paper's literal one is caught."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis.stateful import run_state_machine_as_test

from mgmpc.build import load
from mgmpc.errors import CheckError, ConfigError
from mgmpc.proofs.machines import closed_loop_machine
from mgmpc.sets import Box

FAST = settings(max_examples=3, stateful_step_count=8, deadline=None, derandomize=True,
                database=None, suppress_health_check=list(HealthCheck))


def test_robot_closed_loop_keeps_candidate_feasible(examples_dir) -> None:
    run_state_machine_as_test(closed_loop_machine(load(examples_dir / "robot.toml"), max_steps=8),
                              settings=FAST)


def test_paper_formulation_is_caught_by_the_candidate_invariant(examples_dir) -> None:
    Machine = closed_loop_machine(load(examples_dir / "robot_paper.toml"), max_steps=8)
    with pytest.raises(CheckError) as exc:
        run_state_machine_as_test(Machine, settings=FAST)
    assert "Proposition 3.2" in str(exc.value) and "step 2" in str(exc.value)
    assert exc.value.counterexample["violation"] > 0.1


def test_tube_first_stage_absorbs_disturbances_from_d(examples_dir) -> None:
    built = load(examples_dir / "robot_tube_first.toml")
    D = Box(-np.full(4, 0.02), np.full(4, 0.02))
    run_state_machine_as_test(closed_loop_machine(built, disturbance=D, max_steps=6), settings=FAST)


def test_nominal_controller_breaks_under_a_large_disturbance(examples_dir) -> None:
    """Without a tube the plant can be pushed outside the obstacle band: the machine finds it."""
    from hypothesis import Phase

    from mgmpc.errors import InfeasibleError

    built = load(examples_dir / "robot.toml")
    D = Box([0, 0, 0.3, 0.3], [0, 0, 0.4, 0.4])  # always pushes up, towards the wall py <= 1
    with pytest.raises((CheckError, InfeasibleError)):
        run_state_machine_as_test(closed_loop_machine(built, disturbance=D, max_steps=12),
                                  settings=settings(FAST, max_examples=2, stateful_step_count=12,
                                                    phases=(Phase.generate,)))


def test_bad_arguments(examples_dir) -> None:
    built = load(examples_dir / "robot.toml")
    with pytest.raises(ConfigError, match="dimension 2, expected 4"):
        closed_loop_machine(built, disturbance=Box([0, 0], [1, 1]))
    with pytest.raises(ConfigError, match="max_steps must be >= 1"):
        closed_loop_machine(built, max_steps=0)
