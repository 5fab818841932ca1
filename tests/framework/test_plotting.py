"""Figures are generic: titles and labels come from the problem's own names."""

from __future__ import annotations

import numpy as np
import pytest

import mgmpc.plotting as plotting
from mgmpc.build import build_problem
from mgmpc.config import ProblemSpec
from mgmpc.simulation import simulate

# a two-zone thermal problem with a comfort band that holds in a time window
THERMAL = {
    "name": "two-zone",
    "initial": {"T_room": 18.0, "T_wall": 16.0},
    "stages": [{
        "model": {"plugin": "linear", "params": {
            "name": "zones", "states": ["T_room", "T_wall"], "inputs": ["heat"], "dt": 1.0,
            "A": [[0.8, 0.1], [0.05, 0.9]], "B": [[0.5], [0.0]], "c": [1.0, 0.8]}},
        "steps": 8,
        "constraints": {"states": {"T_room": [10.0, 30.0], "T_wall": [5.0, 30.0]},
                        "inputs": {"heat": [0.0, 10.0]}},
        "cost": {"Q": [1.0, 0.0], "R": [0.01], "x_ref": {"T_room": 21.0}},
    }],
    "windows": [{"name": "occupied", "t": [3.0, 6.0], "states": {"T_room": [20.0, 23.0]}}],
    "simulation": {"steps": 8},
    "backend": {"plugin": "qp"},
}


@pytest.fixture(scope="module")
def texts(tmp_path_factory) -> list[str]:
    built = build_problem(ProblemSpec.model_validate(THERMAL), source="thermal")
    res = simulate(built.controller(), built.x0, 8)
    seen: list[str] = []
    real_close = plotting.plt.close

    def grab(fig=None):  # noqa: ANN001, ANN202
        if fig is not None:
            seen.extend(t.get_text() for t in fig.findobj(lambda o: hasattr(o, "get_text")))
        return real_close(fig)

    out = tmp_path_factory.mktemp("figs")
    plotting.plt.close = grab
    try:
        plotting.plot_closed_loop(res, out / "c.png")
        plotting.plot_predictions(res, out / "p.png")
    finally:
        plotting.plt.close = real_close
    return [t for t in seen if t]


def test_closed_loop_titles_use_the_problems_names(texts: list[str]) -> None:
    assert "closed loop: T_room (grey: excluded while a time window is active)" in texts
    assert "trajectory in the (T_wall, T_room) plane (grey: excluded during each window)" in texts
    assert "closed loop: T_wall" in texts


def test_no_robot_words_in_generic_figures(texts: list[str]) -> None:
    joined = " ".join(texts).lower()
    for word in ("robot", "obstacle", "position", "velocit", "path through"):
        assert word not in joined, word


def test_windowed_states_are_those_a_window_narrows() -> None:
    built = build_problem(ProblemSpec.model_validate(THERMAL), source="thermal")
    S = built.problem.stages[0].state_set
    assert plotting._windowed_states(S) == [0]  # noqa: SLF001
    assert np.isfinite(S.base.support(np.eye(2)[0]))
