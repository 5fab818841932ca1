"""The paper's Section IV end to end: the numbers the foundations issue asks for."""

from __future__ import annotations

import numpy as np
import pytest

from mgmpc.simulation import Result


@pytest.fixture(scope="module")
def robot(closed_loop) -> Result:
    return closed_loop("robot.toml")


@pytest.fixture(scope="module")
def robot_full(closed_loop) -> Result:
    return closed_loop("robot_full.toml")


@pytest.fixture(scope="module")
def robot_paper(closed_loop) -> Result:
    return closed_loop("robot_paper.toml")


def _target_ok(res: Result) -> int:
    k = res.steps_to_target()
    assert k is not None and k <= 40
    x = res.states[:, k]
    names = res.state_names
    assert abs(x[names.index("px")] - 30) <= 0.05
    assert abs(x[names.index("vx")]) <= 0.05 and abs(x[names.index("vy")]) <= 0.05
    return k


@pytest.mark.parametrize("which", ["robot", "robot_full", "robot_paper"])
def test_every_step_solved_and_target_reached(which, request) -> None:
    res: Result = request.getfixturevalue(which)
    assert all(s["success"] for s in res.steps), [s["status"] for s in res.steps]
    assert not any(s["fallback"] for s in res.steps)
    _target_ok(res)


@pytest.mark.parametrize("which", ["robot", "robot_full", "robot_paper"])
def test_no_bound_or_obstacle_violated(which, request) -> None:
    res: Result = request.getfixturevalue(which)
    viol = res.constraint_violations()
    # every bound and both obstacle windows are among the checked constraints
    assert "py >= 0.4 for 3 s <= t <= 3.5 s" in viol
    assert "py <= -0.3 for 7 s <= t <= 7.5 s" in viol
    assert "Fx <= 3" in viol and "vx >= -3" in viol
    assert max(viol.values()) <= 1e-6, viol


def test_obstacles_are_actually_active(robot: Result) -> None:
    """The robot must move to py >= 0.4 at t = 3, 3.5 s and to py <= -0.3 at t = 7, 7.5 s."""
    py = robot.states[robot.state_names.index("py")]
    t = robot.time
    for tt in (3.0, 3.5):
        assert py[np.isclose(t, tt)][0] >= 0.4 - 1e-6
    for tt in (7.0, 7.5):
        assert py[np.isclose(t, tt)][0] <= -0.3 + 1e-6
    # and it is not hugging the wall: between the obstacles it returns towards py = 0
    assert abs(py[np.isclose(t, 5.5)][0]) < 0.1


def test_coarse_predictions_satisfy_tightened_sets(robot: Result) -> None:
    worst = robot.prediction_violations()
    assert set(worst) == {0, 1}
    assert max(worst.values()) <= 1e-6, worst
    # and the tightening is the paper's: |v| <= 1.5 in the coarse inputs, enlarged obstacles
    seg = robot.controller.graph.segments[1]
    bb = seg.input_set.bounding_box()
    np.testing.assert_allclose(bb.ub, [1.5, 1.5])
    np.testing.assert_allclose(bb.lb, [-1.5, -1.5])
    vmax = max(np.abs(U).max() for _, U in (p[1] for p in robot.predictions))
    assert vmax <= 1.5 + 1e-6
    S = seg.state_set.at(3.2)
    assert not S.contains(np.array([10.0, 0.45]))  # 0.45 < 0.4 + 0.1: enlarged obstacle
    assert S.contains(np.array([10.0, 0.55]))
    S2 = seg.state_set.at(7.2)
    assert not S2.contains(np.array([10.0, -0.35]))
    assert S2.contains(np.array([10.0, -0.45]))
    assert S2.contains(np.array([10.0, -0.95]))  # the wall row py >= -1 is not moved


def test_predictions_cover_both_models_every_step(robot: Result) -> None:
    assert len(robot.predictions) == 40
    for pred in robot.predictions:
        (Xd, Ud), (Xc, Uc) = pred
        assert Xd.shape == (4, 6) and Ud.shape == (2, 6)  # x(0..5), u(0..5) incl. u(ks)
        assert Xc.shape == (2, 16) and Uc.shape == (2, 15)
        # constraint (4d): the coarse stage starts at the projection of the detailed switch state
        np.testing.assert_allclose(Xc[:, 0], Xd[[0, 2], 5], atol=1e-7)
        np.testing.assert_allclose(Uc[:, 0], Xd[[1, 3], 5], atol=1e-7)


def test_multi_granularity_has_fewer_variables(robot: Result, robot_full: Result) -> None:
    mg = robot.controller.transcription.sizes()["variables"]
    full = robot_full.controller.transcription.sizes()["variables"]
    # detailed 6 states*4 + 6 inputs*2 + coarse 16*2 + 15*2 + exact-shift aux 2 = 100; full 21*4+20*2
    assert mg == 6 * 4 + 6 * 2 + 16 * 2 + 15 * 2 + 2
    assert full == 21 * 4 + 20 * 2
    assert mg < full


def test_same_target_as_baseline_and_similar_cost(robot: Result, robot_full: Result) -> None:
    k_mg, k_full = _target_ok(robot), _target_ok(robot_full)
    assert abs(k_mg - k_full) <= 4
    # the paper: the conservativeness of the coarse prediction does not show in the closed loop
    assert robot.closed_loop_cost() <= 1.05 * robot_full.closed_loop_cost()


def test_exact_shift_does_not_change_the_closed_loop(robot: Result, robot_paper: Result) -> None:
    # the extra rows only pin the free switch input u(ks); IPOPT's tolerance leaves ~1e-4 noise
    np.testing.assert_allclose(robot.states, robot_paper.states, atol=1e-3)
    assert robot.closed_loop_cost() == pytest.approx(robot_paper.closed_loop_cost(), rel=1e-5)


def test_json_has_documented_fields(robot: Result) -> None:
    js = robot.to_json()
    assert len(js["time"]) == 41 and js["time"][1] == pytest.approx(0.5)
    assert set(js["states"]) == {"px", "vx", "py", "vy"} and set(js["inputs"]) == {"Fx", "Fy"}
    assert len(js["steps"]) == 40 and {"status", "solve_time_s"} <= set(js["steps"][0])
    p = js["predictions"][3]
    assert p["t"] == pytest.approx(1.5)
    assert [s["model"] for s in p["stages"]] == ["robot-detailed", "robot-coarse"]
    assert p["stages"][1]["time"][0] == pytest.approx(1.5 + 2.5)
    assert len(p["stages"][1]["states"]["py"]) == 16
