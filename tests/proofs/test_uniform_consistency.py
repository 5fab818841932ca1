"""Obligation ``uniform-consistency``: every detailed switch state, not just one (issue 7)."""

from __future__ import annotations

from pathlib import Path

import pytest
from proofs_helpers import BROKEN, ROOT

from mgmpc.build import BuiltProblem, load
from mgmpc.cli.check_cmd import exit_code
from mgmpc.examples.linear_models import RC_AIR_HEAT_BOUND, rc_air_chain_toml
from mgmpc.proofs import check_problem

EXAMPLES = ROOT / "examples"


def _check(src: BuiltProblem | Path, *names: str, examples: int = 4) -> dict:  # type: ignore[type-arg]
    built = src if isinstance(src, BuiltProblem) else load(src)
    return {v.obligation: v for v in check_problem(built, only=list(names), examples=examples)}


def _rc(tmp_path: Path, bound: float, scheme: str = "") -> Path:
    f = tmp_path / f"rc_{bound}.toml"
    f.write_text(rc_air_chain_toml(bound, scheme))
    return f


@pytest.mark.parametrize("bound", [2.3, 2.25])
def test_rc_heat_bound_slightly_too_loose_is_rejected_while_existential_holds(
        tmp_path: Path, bound: float) -> None:
    """The hand-over to h' = -b from the coldest air node Ta+ = 18 + b with a hot wall and slab
    (hm(x+) = 0.15 (4 - b), its largest) needs |q'| = 2 (0.85 b + 0.6) > 5 for b > 1.9 / 0.85 =
    2.2353 (test_consistency.py derives it): 5.11 for b = 2.3, the 0.11 of the exact recursive
    feasibility check. The paper's existential 2.5 picks a cooler wall and slab and holds."""
    vs = _check(_rc(tmp_path, bound), "model-consistency", "uniform-consistency")
    assert vs["model-consistency"].status == "holds"
    assert "existential; Tw, Ts hidden by the projection" in vs["model-consistency"].message
    u = vs["uniform-consistency"]
    assert u.status == "violated" and u.kind == "exact", u.message
    ce = u.counterexample
    # the LP residual at the worst vertex: q' misses by 2 * 0.85 (b - 2.2353) in units of q,
    # the residual spreads it over the state row and the projection equality (0.5 q' = ...)
    excess = 0.85 * (bound - RC_AIR_HEAT_BOUND)
    assert 0.3 * excess < ce["residual"] <= excess + 1e-9
    assert ce["input_excess"] == [pytest.approx(1.7 * bound - 3.8, abs=1e-6)]  # q' beyond 5
    assert ce["x"] == [pytest.approx(22.0)] * 3 and ce["v_next"] == [pytest.approx(-bound)]
    assert sorted(ce["hidden_state_bounds"]) == ["Ts", "Tw"]
    assert abs(ce["v_next"][0]) == pytest.approx(bound)
    assert "hidden detailed states Tw in [18, 22], Ts in [18, 22]" in u.message
    assert "existential" in u.message


@pytest.mark.parametrize("bound", [2.2, RC_AIR_HEAT_BOUND])
def test_rc_derived_and_safe_bounds_pass(tmp_path: Path, bound: float) -> None:
    u = _check(_rc(tmp_path, bound), "uniform-consistency")["uniform-consistency"]
    assert u.status == "holds" and u.kind == "exact", u.message
    assert "for every switch state and every t >= 0" in u.message


def test_rc_with_the_consistency_scheme_is_certified(tmp_path: Path) -> None:
    vs = _check(_rc(tmp_path, 5.0, '{ plugin = "consistency" }'), "uniform-consistency",
                "constraint-projection", "recursive-feasibility", examples=2)
    assert vs["uniform-consistency"].status == "holds"
    assert vs["recursive-feasibility"].status == "holds", vs["recursive-feasibility"].message
    assert vs["recursive-feasibility"].kind == "exact"


@pytest.mark.slow
def test_robot_and_multi_rate_three_stage_hold_exactly(robot: BuiltProblem) -> None:
    vs = _check(robot, "uniform-consistency", "model-consistency")
    u = vs["uniform-consistency"]
    assert u.status == "holds" and u.kind == "exact"
    assert "existential" not in vs["model-consistency"].message  # nothing hidden: (E) <=> (U)
    assert "no hidden detailed state" in u.message
    u3 = _check(EXAMPLES / "robot_three_stage.toml", "uniform-consistency")["uniform-consistency"]
    assert u3.status == "holds" and u3.kind == "exact", u3.message
    assert "transition 2" in u3.message and "over r = 2 fine steps" in u3.message


def test_three_level_hidden_window_fails_by_0_65(tmp_path: Path) -> None:
    """Transition 2 of the 7-step planar stage: py is hidden from the progress stage; at the
    switch py can be 1, and obstacle 2 (py <= -0.4 after the 0.1 margin) is active one step
    later, so with |vy| <= 1.5 the detailed py+ >= 1 - 0.75 = 0.25 misses by 0.65."""
    u = _check(BROKEN / "three_level_hidden_window.toml", "uniform-consistency")[
        "uniform-consistency"]
    assert u.status == "violated" and u.kind == "exact"
    ce = u.counterexample
    assert ce["transition"] == 2
    assert ce["residual"] == pytest.approx(0.65, abs=1e-6)
    assert ce["x"][1] == pytest.approx(1.0)  # py at the top of its hidden range
    assert ce["hidden_state_bounds"] == {"py": [-1.0, 1.0]}
    assert ce["input_excess"] == [pytest.approx(1.3, abs=1e-6)]  # vy = -2.8 to reach -0.4
    assert exit_code([u]) == 1


def test_loose_robot_velocity_bound_is_rejected(tmp_path: Path) -> None:
    """|v| <= 1.6 given explicitly: the hand-over from v = -1.6 to v' = 1.6 needs F = 3.2."""
    text = (EXAMPLES / "robot.toml").read_text().replace(
        "params = { obstacle_margin = 0.1 }",
        "params = { obstacle_margin = 0.1, velocity_bound = { vx = 1.6, vy = 1.6 } }", 1)
    f = tmp_path / "loose.toml"
    f.write_text(text)
    u = _check(f, "uniform-consistency")["uniform-consistency"]
    assert u.status == "violated"
    assert u.counterexample["residual"] == pytest.approx(0.2, abs=1e-6)  # 3.2 - 3 in m/s
    assert u.counterexample["input_excess"] == [pytest.approx(0.2, abs=1e-6)]  # F = 3.2 N


def test_nonlinear_detailed_model_is_sampled() -> None:
    u = _check(EXAMPLES / "robot_drag.toml", "uniform-consistency")["uniform-consistency"]
    assert u.kind == "sampled" and u.status == "holds", u.message
    assert "seed 0" in u.method


def test_single_stage_is_not_applicable() -> None:
    u = _check(EXAMPLES / "robot_full.toml", "uniform-consistency")["uniform-consistency"]
    assert u.status == "not-applicable" and u.reason == "no transition"
