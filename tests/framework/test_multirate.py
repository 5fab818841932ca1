"""Aligned multi-rate chains (mgmpc.multirate): phases, node times, the candidate across phases,
the closed loop on every back end, and the refused configurations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from framework_helpers import variant

from mgmpc.build import BuiltProblem, load
from mgmpc.errors import ConfigError
from mgmpc.multirate import phase_of, stage_moves, warm_start_index
from mgmpc.shift import shifted_candidate

NAME = "robot_multirate.toml"


@pytest.fixture(scope="module")
def multirate(examples_dir: Path) -> BuiltProblem:
    return load(examples_dir / NAME)


def test_phase_of_rounds_to_the_nearest_step() -> None:
    assert [phase_of(t, 0.5, 2) for t in (0.0, 0.24, 0.25, 0.5, 0.74, 0.75, 1.0, 7.5)] == [
        0, 0, 1, 1, 1, 0, 0, 1]
    assert phase_of(3.7, 0.5, 1) == 0


def test_the_coarse_stage_length_cycles_with_the_phase(multirate: BuiltProblem) -> None:
    ctrl = multirate.controller()
    assert ctrl.plan is not None and ctrl.plan.period == 2
    assert ctrl.plan.steps == ((5, 11, 5), (5, 12, 5))
    assert [[s.t_offset for s in g.segments] for g in ctrl.graphs] == [[0.0, 2.5, 8.0],
                                                                     [0.0, 2.5, 8.5]]
    # the single-rate examples keep one phase and their one OCP
    assert load(Path(multirate.source).with_name("robot.toml")).controller().plan is None


def test_coarser_nodes_lie_on_whole_seconds_at_every_step(multirate: BuiltProblem) -> None:
    ctrl = multirate.controller()
    for k in range(12):
        t = 0.5 * k
        g = ctrl.graph_at(t)
        coarser = t + g.segments[2].node_times()
        np.testing.assert_allclose(coarser, np.round(coarser), atol=1e-12)
        # the coarse stage ends where the coarser one starts
        coarse = g.segments[1]
        assert t + coarse.t_offset + coarse.dt * coarse.steps == pytest.approx(coarser[0])
        assert ctrl.transcription_at(t) is ctrl.transcriptions[k % 2]


def test_stage_moves_and_warm_start_follow_absolute_time(multirate: BuiltProblem) -> None:
    ctrl = multirate.controller()
    tr0, tr1 = ctrl.transcriptions
    # 0 -> 1: the coarser stage moves by one of its steps; 1 -> 0: it stays (same whole seconds)
    assert stage_moves(tr0, tr1, 0.5) == [1, 1, 1]
    assert stage_moves(tr1, tr0, 0.5) == [1, 1, 0]
    idx = warm_start_index(tr0, tr1, 0.5)
    w = np.arange(tr0.nw, dtype=float)
    X_new = tr1.unpack(w[idx])[2][0]
    X_old = tr0.unpack(w)[2][0]
    np.testing.assert_array_equal(X_new[:, :-1], X_old[:, 1:])  # same absolute times
    np.testing.assert_array_equal(X_new[:, -1], X_old[:, -1])  # past the end: the last node


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["casadi", "qp:osqp", "qp:daqp"])
def test_closed_loop_reaches_the_target_on_every_back_end(closed_loop, backend: str) -> None:  # noqa: ANN001
    res = closed_loop(NAME, backend)
    assert all(s["outcome"] == "solved" for s in res.steps)
    assert res.steps_to_target() == 22
    assert max(res.constraint_violations().values()) <= 1e-6
    assert max(res.prediction_violations().values()) <= 1e-6
    stages = res.to_json()["predictions"][1]["stages"]  # t = 0.5 s: phase 1
    assert stages[2]["time"] == pytest.approx([9.0, 10.0, 11.0, 12.0, 13.0, 14.0])


def test_the_candidate_across_phases_is_feasible_along_the_closed_loop(
        multirate: BuiltProblem) -> None:
    ctrl = multirate.controller()
    x, t = multirate.x0.copy(), 0.0
    worst, refined = 0.0, 0
    for _ in range(30):
        r = ctrl.step(x, t)
        tr0, tr1 = ctrl.transcription_at(t), ctrl.transcription_at(t + 0.5)
        cand = shifted_candidate(tr0, r.w, t, tr_next=tr1)
        assert cand.failures == []
        worst = max(worst, float(tr1.violation(cand.w, cand.x_next, t + 0.5).max()))
        if stage_moves(tr0, tr1, 0.5)[2] == 1:
            # the coarser stage's first step of 1 s, refined into two steps of 0.5 s: the robot
            # coarse model applies the same velocity twice, and its switch input is the new node
            (X1, U1), (X2, U2) = tr0.unpack(r.w)[1:]
            (Y1, V1), (Y2, V2) = tr1.unpack(cand.w)[1:]
            np.testing.assert_allclose(V1[:, -3:-1], np.column_stack([U2[:, 0], U2[:, 0]]),
                                       atol=1e-7)
            np.testing.assert_allclose(Y1[:, -1], X2[:, 1], atol=1e-7)
            np.testing.assert_allclose(V1[:, -1], U2[:, 1], atol=1e-7)
            refined += 1
        x = multirate.problem.first_model.f(x, r.u)
        t += 0.5
    assert refined == 15
    assert worst <= 1e-6


def test_without_aligned_the_candidate_says_why(examples_dir: Path) -> None:
    built = load(examples_dir / "robot_three_stage.toml")
    ctrl = built.controller()
    r = ctrl.step(built.x0, 0.0)
    cand = shifted_candidate(ctrl.transcription, r.w, 0.0)
    assert ctrl.plan is None and "aligned = true" in cand.failures[0]


@pytest.mark.parametrize(("old", "new", "expected"), [
    ("params = { dt = 1.0 } }", "params = { dt = 0.75 } }",
     "integer multiple of the first stage's dt = 0.5 s, found dt = 0.75 s"),
    ("params = { dt = 1.0 } }", "params = { dt = 1.5 } }", None),  # r = 3: accepted
    ("aligned = true ", "aligned = true\nexact_shift = true ",
     "exact_shift = true relates one step of the finer model to one step"),
    ("steps = 12 ", "steps = 2 ", "exact_shift needs stage 2 ('coarse') to have at least 2 "
                                  "steps, but in phase 0 the aligned transition after it shortens "
                                  "it to 1"),
])
def test_aligned_configurations(tmp_path: Path, examples_dir: Path, old: str, new: str,
                                expected: str | None) -> None:
    path = variant(tmp_path, examples_dir, old, new, NAME)
    if expected is None:
        plan = load(path).controller().plan
        assert plan is not None and plan.period == 3
        assert {row[1] for row in plan.steps} == {10, 11, 12}
        return
    with pytest.raises(ConfigError) as err:
        load(path)
    assert expected in str(err.value) and str(path) in str(err.value)


def test_the_finer_stage_needs_r_steps(tmp_path: Path, examples_dir: Path) -> None:
    text = (examples_dir / NAME).read_text().replace("steps = 12 ", "steps = 1 ", 1)
    path = tmp_path / "short.toml"
    path.write_text(text.replace("exact_shift = true", "exact_shift = false", 1))
    with pytest.raises(ConfigError, match=r"needs steps >= r = 2, found 1"):
        load(path)


def test_a_finer_later_stage_cannot_be_aligned(tmp_path: Path, examples_dir: Path) -> None:
    path = variant(tmp_path, examples_dir, 'params = { dt = 1.0 } }', 'params = { dt = 0.25 } }',
                   NAME)
    with pytest.raises(ConfigError, match="integer multiple"):
        load(path)
