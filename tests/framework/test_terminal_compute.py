"""Computed terminal sets: ``[terminal] compute = "control-invariant" | "mpi" | "equilibrium"``."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomllib
from pydantic import ValidationError
from scipy.optimize import linprog

from mgmpc.build import build_problem, load
from mgmpc.config import ProblemSpec, validation_error_to_config_error
from mgmpc.errors import ConfigError

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _data(file: str) -> dict[str, Any]:
    return tomllib.loads((EXAMPLES / file).read_text())


def _terminal(data: dict[str, Any], **terminal: Any):  # noqa: ANN202
    """The terminal set of ``data`` with ``[terminal]`` replaced (file errors as in the loader)."""
    d = copy.deepcopy(data)
    d["terminal"] = terminal
    try:
        spec = ProblemSpec.model_validate(d)
    except ValidationError as exc:
        raise validation_error_to_config_error(exc, "t", ProblemSpec) from None
    return build_problem(spec, source="t").problem.terminal_set


def _extent(P) -> list[float]:  # noqa: ANN001
    E = np.vstack([np.eye(P.dim), -np.eye(P.dim)])
    return [round(float(P.support(e)), 9) + 0.0 for e in E]


def _control_invariant(P, A, B, U) -> bool:  # noqa: ANN001
    """Every vertex of P has an input in U keeping A v + B u in P (one LP per vertex)."""
    H, h = P.finite_rows()
    Hu, hu = U.finite_rows()
    for v in P.vertices():
        res = linprog(np.zeros(B.shape[1]), A_ub=np.vstack([H @ B, Hu]),
                      b_ub=np.concatenate([h - H @ A @ v + 1e-9, hu]),
                      bounds=[(None, None)] * B.shape[1], method="highs")
        if res.status != 0:
            return False
    return True


def test_robot_example_computes_the_box_it_used_to_type() -> None:
    """For the coarse integrator the maximal control invariant set is the whole state box."""
    computed = load(EXAMPLES / "robot.toml").problem.terminal_set
    assert _extent(computed) == [30.0, 1.0, 0.0, 1.0]


def test_mpi_under_lqr_matches_the_hand_derivation() -> None:
    """Coarse integrator z+ = z + dt v, dt = 0.5, Q = R = I: the scalar Riccati equation gives
    P = (0.25 + sqrt(1.0625)) / 0.5 and K = dt P / (R + dt^2 P) = 0.78078; with the stage's
    tightened |v| <= 1.5 (the velocity bound the optimiser sees, not the declared 3) the MPI set
    about px = 30 is px >= 30 - 1.5 / K = 28.0788 (py: |K py| <= 1.5 is implied by |py| <= 1)."""
    P = (0.25 + np.sqrt(1.0625)) / 0.5
    K = 0.5 * P / (1 + 0.25 * P)
    O = _terminal(_data("robot.toml"), compute="mpi")
    assert _extent(O)[2] == pytest.approx(-(30 - 1.5 / K), abs=1e-6)
    assert _extent(O)[:2] == [30.0, 1.0] and _extent(O)[3] == 1.0


def test_control_invariant_set_of_the_double_integrator_is_larger_and_invariant() -> None:
    """robot_full types 'at rest anywhere in the box'; the computed set also holds the states that
    can still brake inside it, and is control invariant (checked by LPs on its vertices)."""
    data = _data("robot_full.toml")
    built = build_problem(ProblemSpec.model_validate(data), source="t")
    typed = built.problem.terminal_set
    C = _terminal(data, compute="control-invariant")
    stage = built.problem.stages[-1]
    A, B = stage.model.A, stage.model.B  # type: ignore[attr-defined]
    assert _control_invariant(C, A, B, stage.input_set)
    assert all(C.contains(v, 1e-9) for v in typed.vertices())
    assert _extent(C)[1] == 3.0  # vx up to 3 m/s can brake before px = 30


def test_equilibrium_is_the_point() -> None:
    T = _terminal(_data("robot.toml"), compute="equilibrium", about={"px": 20.0, "py": 0.5})
    assert _extent(T) == [20.0, 0.5, -20.0, -0.5]


@pytest.mark.parametrize(("terminal", "match"), [
    ({"compute": "mpi", "about": {"px": 40.0, "py": 0.0}}, "lies outside the stage's state set"),
    ({"about": {"px": 10.0, "py": 0.0}}, "need terminal.compute"),
    ({"compute": "mpi", "gain": [[1.0, 0.0]]}, r"terminal.gain must be 2 x 2 .* found shape \(1, 2\)"),
    ({"compute": "mpl"}, "compute"),
])
def test_bad_terminal_compute_is_a_clear_error(terminal: dict[str, Any], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        _terminal(_data("robot.toml"), **terminal)


def test_unbounded_input_set_is_refused_with_the_fix() -> None:
    data = _data("robot.toml")
    data["stages"][1]["constraints"]["inputs"]["vx"] = [-np.inf, np.inf]
    data["stages"][1].pop("scheme")
    with pytest.raises(ConfigError, match="the last stage's input set is unbounded.*type the "
                       "terminal set"):
        _terminal(data, compute="control-invariant")


def test_no_equilibrium_and_nonlinear_models_are_refused() -> None:
    full = _data("robot_full.toml")
    with pytest.raises(ConfigError, match=r"is no equilibrium of 'robot-detailed' \(no input keeps it"):
        _terminal(full, compute="mpi", about={"px": 10.0, "vx": 1.0, "py": 0.0, "vy": 0.0})
    drag = _data("robot_drag.toml")
    drag["stages"], drag["transitions"] = drag["stages"][:1], []
    drag["stages"][0]["steps"] = 5
    drag["stages"][0].pop("scheme", None)
    with pytest.raises(ConfigError, match="nonlinear; a computed terminal set needs a linear model"):
        _terminal(drag, compute="control-invariant")


def test_a_computed_terminal_set_sees_the_chains_tightening() -> None:
    """Behind a first-stage tube the last stage's sets are tightened by the projected tube
    (e = 0.1229 from each wall); a computed terminal set lies in them, not in the declared
    [0, 30] x [-1, 1], and is control invariant under the stage's tightened V_n."""
    data = _data("robot_tube_first.toml")
    Zf = _terminal(data, compute="control-invariant", about={"px": 29.0, "py": 0.0})
    built_seg = build_problem(ProblemSpec.model_validate(data), source="t").problem.graph()
    last = built_seg.segments[-1]
    ext = _extent(Zf)  # max px, max py, -min px, -min py
    hi_px, hi_py, lo_px, lo_py = ext[0], ext[1], -ext[2], -ext[3]
    zb = last.state_set.base.bounding_box()
    assert hi_px == pytest.approx(zb.ub[0], abs=1e-6) and lo_px == pytest.approx(zb.lb[0], abs=1e-6)
    assert hi_py == pytest.approx(zb.ub[1], abs=1e-6) and lo_py == pytest.approx(zb.lb[1], abs=1e-6)
    assert zb.lb[0] == pytest.approx(0.122921, abs=1e-6)  # not the declared 0
    m = last.model
    assert _control_invariant(Zf, m.A, m.B, last.input_set)  # type: ignore[attr-defined]
