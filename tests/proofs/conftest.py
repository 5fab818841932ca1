"""Fixtures of the checker's tests: the robot problem files, loaded once."""

from __future__ import annotations

import pytest
from proofs_helpers import ROOT

from mgmpc.build import BuiltProblem, load


@pytest.fixture(scope="session")
def robot() -> BuiltProblem:
    """examples/robot.toml (exact_shift = true)."""
    return load(ROOT / "examples" / "robot.toml")


@pytest.fixture(scope="session")
def robot_paper() -> BuiltProblem:
    """examples/robot_paper.toml (the paper's literal formulation)."""
    return load(ROOT / "examples" / "robot_paper.toml")
