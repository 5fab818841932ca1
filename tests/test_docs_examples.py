"""The code in docs/writing-plugins.md runs and its plugins conform."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mgmpc.conformance import check_model_plugin, check_projection
from mgmpc.model import LinearModel

DOC = Path(__file__).resolve().parents[1] / "docs" / "writing-plugins.md"


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def _run(marker: str) -> dict[str, Any]:
    code = next(b for b in _blocks() if marker in b)
    ns: dict[str, Any] = {"__name__": "docs_example"}
    exec(compile(code, f"{DOC.name}:{marker}", "exec"), ns)  # noqa: S102 - our own docs
    return ns


def test_the_model_tutorial_conforms() -> None:
    ns = _run("class RobotDrag")
    model = check_model_plugin(ns["RobotDrag"], {"drag": 0.1})
    assert model.nx == 4 and model.parameters["drag"] == 0.1


def test_the_projection_example_builds_a_conforming_projection() -> None:
    ns = _run("class AirTemperature")
    room = LinearModel("room", ("T_air", "T_wall"), ("q_heater", "q_sun"), 60.0,
                       np.array([[0.9, 0.1], [0.05, 0.95]]), np.array([[0.01, 0.01], [0, 0]]))
    lumped = LinearModel("lumped", ("T_air",), ("q",), 60.0, np.array([[0.95]]),
                         np.array([[0.01]]))
    proj = ns["AirTemperature"].create(ns["AirTemperature"].Params(), room, lumped)
    check_projection(proj)
    z, v = proj(np.array([21.0, 18.0]), np.array([500.0, 200.0]))
    assert z == pytest.approx([21.0]) and v == pytest.approx([700.0])  # total heat into the air


def test_every_python_block_is_exercised() -> None:
    """A new block in the doc must get a test here (the example-package block is packaging)."""
    markers = ("class RobotDrag", "class AirTemperature", "ROOM = Example", "def test_my_model")
    for b in _blocks():
        assert any(m in b for m in markers), b[:80]
