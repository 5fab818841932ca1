"""Section V examples with three stages: one certified by the checker, one honestly not."""

from __future__ import annotations

import numpy as np
import pytest

from mgmpc.proofs import check_file


def test_three_level_runs_to_target(closed_loop) -> None:
    res = closed_loop("robot_three_level.toml")
    assert [s.model.name for s in res.controller.graph.segments] == [
        "robot-detailed", "robot-coarse", "progress"]
    assert all(s["success"] for s in res.steps)
    k = res.steps_to_target()
    assert k is not None and k <= 40
    assert max(res.constraint_violations().values()) <= 1e-6
    assert max(res.prediction_violations().values()) <= 1e-6
    for _, (X1, U1), (X2, U2) in res.predictions:
        np.testing.assert_allclose(X2[0, 0], X1[0, -1], atol=1e-7)  # (4d) between stages 2 and 3
        np.testing.assert_allclose(U2[0, 0], U1[0, -1], atol=1e-7)


@pytest.mark.slow
def test_three_level_is_certified(examples_dir) -> None:
    """Every obligation holds, recursive-feasibility exactly: the planar stage covers every window
    (its 7-step first version is tests/proofs/broken/three_level_hidden_window.toml, rejected)."""
    verdicts = check_file(examples_dir / "robot_three_level.toml", examples=8, seed=0)
    assert len(verdicts) == 8
    assert {v.obligation: v.status for v in verdicts} == {
        v.obligation: "not-applicable" if v.obligation == "tube-feasible" else "holds"
        for v in verdicts}
    rf = verdicts[-1]
    assert rf.kind == "exact" and "for every feasible state and every t >= 0" in rf.message


@pytest.mark.slow
def test_multi_rate_three_stage_is_not_certified_and_says_why(examples_dir) -> None:
    verdicts = {v.obligation: v for v in check_file(examples_dir / "robot_three_stage.toml",
                                                    examples=4, seed=0)}
    rf = verdicts.pop("recursive-feasibility")
    assert all(v.ok for v in verdicts.values()), {
        k: (v.status, v.message) for k, v in verdicts.items()}
    assert rf.status == "violated"
    assert "different sampling times" in str(rf.counterexample)
    # the re-solve of the next OCP still succeeds: the controller stays feasible in practice
    assert rf.counterexample["next_ocp_resolved"] is True
    assert rf.counterexample["candidate_violation"] == pytest.approx(0.75, abs=0.05)
