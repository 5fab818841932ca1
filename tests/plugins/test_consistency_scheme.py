"""Scheme ``consistency`` and its thin use ``robot-granularity``: the tightened sets asserted."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mgmpc.build import load
from mgmpc.errors import ConfigError, MgmpcError, SchemeError
from mgmpc.examples.linear_models import RC_AIR_HEAT_BOUND, rc_air_chain_toml

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def _file(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    f = tmp_path / name
    f.write_text(text)
    return f


def test_rc_air_stage_gets_the_closed_form_heat_bound_and_reports_hidden_states(tmp_path) -> None:
    f = _file(tmp_path, rc_air_chain_toml(5.0, '{ plugin = "consistency" }'))
    seg = load(f).problem.graph().segments[1]
    bb = seg.input_set.bounding_box()
    assert bb.ub[0] == pytest.approx(RC_AIR_HEAT_BOUND, abs=1e-6)
    assert bb.lb[0] == pytest.approx(-RC_AIR_HEAT_BOUND, abs=1e-6)
    assert seg.scheme == "consistency"
    assert seg.report["input_bounds"]["h"] == [pytest.approx(-1.9 / 0.85, abs=1e-6),
                                             pytest.approx(1.9 / 0.85, abs=1e-6)]
    assert seg.report["hidden_state_bounds"] == {"Tw": [pytest.approx(18.0), pytest.approx(22.0)],
                                               "Ts": [pytest.approx(18.0), pytest.approx(22.0)]}
    assert seg.tightening.input_set.bounding_box().ub[0] == 5.0
    # a declared bound already inside the consistent one is kept (scale 1)
    g = _file(tmp_path, rc_air_chain_toml(2.0, '{ plugin = "consistency" }'), "q.toml")
    seg2 = load(g).problem.graph().segments[1]
    assert seg2.report["scale"] == 1.0 and seg2.input_set.bounding_box().ub[0] == 2.0


def test_consistency_scheme_with_a_window_margin_equals_robot_granularity(tmp_path) -> None:
    text = (EXAMPLES / "robot.toml").read_text()
    old = 'scheme = { plugin = "robot-granularity", params = { obstacle_margin = 0.1 } }'
    assert old in text
    f = _file(tmp_path, text.replace(
        old, 'scheme = { plugin = "consistency", params = { window_margin = 0.1 } }'))
    a = load(f).problem.graph().segments[1]
    b = load(EXAMPLES / "robot.toml").problem.graph().segments[1]
    assert a.input_set.equals(b.input_set)
    np.testing.assert_allclose(a.input_set.bounding_box().ub, [1.5, 1.5])
    for t in (0.0, 3.2, 7.2):
        assert a.state_set.at(t).equals(b.state_set.at(t))
    assert b.report["velocity_bound"] == {"vx": 1.5, "vy": 1.5}
    assert b.report["scale"] == 0.5 and b.report["hidden_state_bounds"] == {}


def test_robot_outputs_unchanged_in_every_shipped_example() -> None:
    """The velocity bounds the examples had before the bound was computed (1.5 m/s; the tube
    example declares the physical |v| <= 3 and gets dt F_n / (2 m) = 1.4744 with the tube's
    F_n = 2.9488)."""
    # F_n = 3 - h_{K Omega} = 2.9487627 (derived by hand in tests/framework/test_chain_robustness.py)
    b_tube = 0.5 * 2.9487627 / 0.5 / 2
    expected = {"robot": [[1.5, 1.5]], "robot_paper": [[1.5, 1.5]],
                "robot_scenario": [[1.5, 1.5]], "robot_tube_first": [[b_tube, b_tube]],
                "robot_three_level": [[1.5, 1.5], [1.5]],
                "robot_three_stage": [[1.5, 1.5], [1.5, 1.5]]}
    for name, ubs in expected.items():
        g = load(EXAMPLES / f"{name}.toml").problem.graph()
        later = [s for s in g.segments if s.stage > 0]
        firsts = {s.stage: s for s in reversed(later)}
        got = [firsts[k].input_set.bounding_box().ub.tolist() for k in sorted(firsts)]
        assert len(got) == len(ubs), name
        for g_k, u_k in zip(got, ubs, strict=True):
            assert g_k == pytest.approx(u_k, abs=1e-6), name


def test_three_stage_types_no_velocity_bound_and_computes_stage_3_over_two_fine_steps() -> None:
    text = (EXAMPLES / "robot_three_stage.toml").read_text()
    assert "velocity_bound" not in text
    g = load(EXAMPLES / "robot_three_stage.toml").problem.graph()
    s3 = g.segments[2]
    assert s3.tightening.input_set.bounding_box().ub.tolist() == [3.0, 3.0]
    assert s3.input_set.bounding_box().ub.tolist() == [1.5, 1.5]  # = stage 2's tightened V_n
    assert s3.report["scale"] == 0.5


def test_the_finer_stage_is_seen_as_its_scheme_tightened_it(tmp_path) -> None:
    """robot_tube_first declares the coarse |v| <= 3: the computation uses the tube's
    U_n = |F| <= 2.9488 (not the declared 3), so b = 0.5 * 2.9488 / 0.5 / 2 = 1.4744."""
    text = (EXAMPLES / "robot_tube_first.toml").read_text()
    assert "constraints.inputs = { vx = [-3.0, 3.0], vy = [-3.0, 3.0] }" in text
    g = load(EXAMPLES / "robot_tube_first.toml").problem.graph()
    u_n = g.segments[0].input_set.bounding_box().ub[0]
    b = g.segments[1].input_set.bounding_box().ub[0]
    assert u_n == pytest.approx(2.9488, abs=1e-4)
    assert b == pytest.approx(0.5 * u_n / 0.5 / 2, rel=1e-6)


def test_bad_parameters_and_positions_are_refused(tmp_path) -> None:
    base = rc_air_chain_toml(5.0, '{ plugin = "consistency", params = { centre = { q = 0.0 } } }')
    with pytest.raises(SchemeError, match=r"centre names \['q'\] are not inputs"):
        load(_file(tmp_path, base)).problem.graph()
    with pytest.raises(ConfigError):
        load(_file(tmp_path, rc_air_chain_toml(
            5.0, '{ plugin = "consistency", params = { margin = 0.1 } }'), "b.toml"))
    with pytest.raises((ConfigError, MgmpcError)):
        load(_file(tmp_path, rc_air_chain_toml(
            5.0, '{ plugin = "consistency", params = { window_margin = -1.0 } }'), "c.toml"))
    first = rc_air_chain_toml(5.0).replace(
        'cost = { Q = [1.0, 0.0, 0.0]', 'scheme = { plugin = "consistency" }\ncost = { Q = [1.0, 0.0, 0.0]')
    with pytest.raises(SchemeError, match="only supports the later stage position"):
        load(_file(tmp_path, first, "d.toml")).problem.graph()
    # sampling times that are not integer multiples: the framework's ModelError, as a SchemeError
    slow = rc_air_chain_toml(5.0, '{ plugin = "consistency" }').replace(
        'inputs = ["h"], dt = 1.0', 'inputs = ["h"], dt = 1.5')
    with pytest.raises(SchemeError, match="integer multiple"):
        load(_file(tmp_path, slow, "e.toml")).problem.graph()


def test_a_centre_moves_the_scaling(tmp_path) -> None:
    """Centre h = 1: V_n = 1 + lam ([-5, 5] - 1); the upper end may reach the closed-form bound."""
    f = _file(tmp_path, rc_air_chain_toml(
        5.0, '{ plugin = "consistency", params = { centre = { h = 1.0 } } }'))
    bb = load(f).problem.graph().segments[1].input_set.bounding_box()
    assert bb.ub[0] == pytest.approx(RC_AIR_HEAT_BOUND, abs=1e-6)
    lam = (RC_AIR_HEAT_BOUND - 1.0) / 4.0
    assert bb.lb[0] == pytest.approx(1.0 - 6.0 * lam, abs=1e-6)


def test_nonlinear_finer_model_needs_the_bound_given() -> None:
    """robot_drag gives the bound explicitly; the consistency scheme refuses a nonlinear model."""
    g = load(EXAMPLES / "robot_drag.toml").problem.graph()
    np.testing.assert_allclose(g.segments[1].input_set.bounding_box().ub, [1.4, 1.4])


def test_a_state_set_reaching_past_the_tubes_x_n_is_cut_to_it(tmp_path) -> None:
    """robot_tube_first with m = 0.6: the tube's X_n has px >= 0.13027 > 0.13, the declared
    coarse bound. A coarse step onto px = 0.13 stands for no detailed state, so without cutting Z
    only V_n = {0} would be consistent; cut to Proj_z(X_n x U_n), the velocity bound is again
    dt F_n / (2 m) with the tube's F_n."""
    text = (EXAMPLES / "robot_tube_first.toml").read_text().replace(
        "params = { m = 0.5, dt = 0.5 }", "params = { m = 0.6, dt = 0.5 }")
    g = load(_file(tmp_path, text)).problem.graph()
    xn = g.segments[0].state_set.base.bounding_box()
    f_n = g.segments[0].input_set.bounding_box().ub[0]
    seg = g.segments[1]
    assert seg.report["state_set_tightened"] is True
    zb = seg.state_set.base.bounding_box()
    assert zb.lb[0] == pytest.approx(xn.lb[0]) and zb.lb[0] > 0.13
    assert zb.ub[1] == pytest.approx(xn.ub[2]) and zb.ub[1] < 0.87
    assert seg.input_set.bounding_box().ub[0] == pytest.approx(0.5 * f_n / 0.6 / 2, rel=1e-6)
    # the shipped file (m = 0.5) declares the physical [0, 30] x [-1, 1], which reaches past
    # X_n's projection too: cut to it, the tube's 0.1229 from each wall
    shipped = load(EXAMPLES / "robot_tube_first.toml").problem.graph().segments
    assert shipped[1].report["state_set_tightened"] is True
    sb = shipped[1].state_set.base.bounding_box()
    xb = shipped[0].state_set.base.bounding_box()
    assert sb.lb[0] == pytest.approx(xb.lb[0]) and sb.ub[1] == pytest.approx(xb.ub[2])
