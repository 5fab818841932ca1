"""Section V, several models: examples/robot_three_stage.toml (detailed -> coarse -> coarser)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mgmpc.simulation import Result

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "robot_three_stage.toml"


@pytest.fixture(scope="module")
def result(closed_loop) -> Result:  # noqa: ANN001
    return closed_loop(EXAMPLE.name)


def test_reaches_the_target_within_40_steps(result: Result) -> None:
    assert len(result.steps) == 40 and all(s["success"] for s in result.steps)
    k = result.steps_to_target()
    assert k is not None and k <= 40
    px, vx, _, vy = result.states[:, k]
    assert abs(px - 30.0) <= 0.05 and abs(vx) <= 0.05 and abs(vy) <= 0.05
    final = result.states[:, -1]
    assert abs(final[0] - 30.0) <= 0.05 and np.all(np.abs(final[[1, 3]]) <= 0.05)


def test_no_constraint_violated(result: Result) -> None:
    viol = result.constraint_violations()
    assert max(viol.values()) <= 1e-6, {k: v for k, v in viol.items() if v > 1e-6}
    assert max(result.prediction_violations().values()) <= 1e-6


def test_predictions_have_three_stages(result: Result) -> None:
    g = result.controller.graph
    assert [s.stage for s in g.segments] == [0, 1, 2]
    assert [s.model.dt for s in g.segments] == [0.5, 0.5, 1.0]
    assert [s.steps for s in g.segments] == [5, 10, 5]
    assert g.segments[2].link == "project" and g.horizon_steps == 20
    for pred in result.predictions:
        assert len(pred) == 3 and pred[2][0].shape == (2, 6)
    stages = result.to_json()["predictions"][0]["stages"]
    assert [s["stage"] for s in stages] == [1, 2, 3]
    # the coarser stage spans 12.5 s of prediction in all: it ends 5 s after the coarse one
    assert stages[2]["time"][-1] == pytest.approx(12.5)
    # its velocity bound is the one given in the file
    np.testing.assert_allclose(g.segments[2].input_set.bounding_box().ub, [1.5, 1.5])
