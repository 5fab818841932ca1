"""Each obligation holds for the robot and fails, with a counterexample, on a broken variant."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from proofs_helpers import BROKEN, ROOT, LooseningScheme, ThinTubeScheme, with_coarse_scheme

from mgmpc.build import BuiltProblem, build_problem, load
from mgmpc.config import ProblemSpec
from mgmpc.proofs import check_problem
from mgmpc.proofs._common import CheckContext
from mgmpc.proofs.verdict import Verdict


def _by_name(vs: list[Verdict]) -> dict[str, Verdict]:
    return {v.obligation: v for v in vs}


def _ctx(built: BuiltProblem, problem: object = None) -> CheckContext:
    ctx = CheckContext.from_built(built)
    if problem is not None:
        ctx.problem = problem  # type: ignore[assignment]
    return ctx


def test_robot_every_obligation_holds(robot: BuiltProblem) -> None:
    vs = _by_name(check_problem(robot, examples=6, seed=1))
    assert list(vs) == ["projection-surjective", "constraint-projection", "tube-feasible",
                        "model-consistency", "uniform-consistency", "terminal-invariance",
                        "initial-feasibility", "recursive-feasibility"]
    for v in vs.values():
        expected = "not-applicable" if v.obligation == "tube-feasible" else "holds"
        assert v.status == expected, (v.obligation, v.message)
        assert v.counterexample == {}
    assert vs["tube-feasible"].reason == "no tube"  # robot-granularity tightens without a tube
    assert vs["model-consistency"].method.startswith("exact")
    assert vs["uniform-consistency"].method.startswith("exact: LP per vertex")
    assert "for every switch state and every t >= 0" in vs["uniform-consistency"].message
    assert vs["recursive-feasibility"].method.startswith("exact: LP per row of the next OCP")
    assert "second opinion sampled: 6 examples, seed 1" in vs["recursive-feasibility"].method
    assert "closed loop: 40 steps" in vs["recursive-feasibility"].method
    assert "for every feasible state and every t >= 0" in vs["recursive-feasibility"].message


def test_robot_paper_proof_candidate_fails_at_step_2(robot_paper: BuiltProblem) -> None:
    """The sampled second opinion: the proof's LP-built candidate from the solver's solution."""
    from mgmpc.proofs.feasibility import shift_outcome

    ctx = _ctx(robot_paper)
    out = shift_outcome(ctx.controller(fresh=True), np.zeros(4), 0.0, tol=ctx.feas_tol)
    ce = out.counterexample()
    assert ce["failing_step"].startswith("step 2 (new detailed piece at the switch)")
    # the origin at t = 0: the detailed successor velocity vy = 0.717 differs from the coarse
    # v(ks+1) = 0 (u(ks) is free), the next OCP is still solvable
    assert ce["candidate_violation"] == pytest.approx(0.717143, abs=1e-3)
    assert any("link equality on vy" in r for r in ce["candidate_violated_constraints"])
    assert ce["next_ocp_resolved"] is True
    vs = _by_name(check_problem(robot_paper, examples=4, seed=0))
    assert all(v.ok for v in vs.values())  # exact: the re-chosen switch input is certified


def _variant(path: str) -> BuiltProblem:
    return load(BROKEN / path)


def test_loose_velocity_bound_fails_model_consistency() -> None:
    v = _by_name(check_problem(_variant("loose_velocity.toml"),
                               only=["model-consistency", "tube-feasible"]))
    mc = v["model-consistency"]
    assert mc.status == "violated" and mc.method.startswith("exact: LP per vertex")
    ce = mc.counterexample
    # a jump between consecutive coarse velocities larger than the 3 m/s per step the force
    # allows (dt F_max / m); the LP splits the excess between the two equalities
    jump = max(abs(a - b) for a, b in zip(ce["v_next"], ce["v"], strict=True))
    assert jump > 3.0 + 1e-6
    assert ce["residual"] == pytest.approx((jump - 3.0) / 2, abs=1e-6)
    assert v["tube-feasible"].status == "not-applicable"


def test_velocity_bound_just_right_holds_and_just_above_fails(robot: BuiltProblem) -> None:
    """1.5 m/s is the paper's bound; 1.6 m/s (nominal scheme, explicit bound) must fail."""
    spec: ProblemSpec = robot.spec
    st = spec.stages[1]
    for bound, expected in ((1.5, "holds"), (1.6, "violated")):
        cons = st.constraints.model_copy(update={"inputs": {"vx": (-bound, bound),
                                                             "vy": (-bound, bound)}})
        st2 = st.model_copy(update={"constraints": cons,
                                    "scheme": st.scheme.model_copy(update={"plugin": "nominal",
                                                                           "params": {}})})
        b = build_problem(spec.model_copy(update={"stages": [spec.stages[0], st2]}))
        v = check_problem(b, only=["model-consistency"])[0]
        assert v.status == expected, (bound, v.message)
        if expected == "violated":
            assert v.counterexample["residual"] == pytest.approx(0.1, abs=1e-6)


def test_projection_dropping_a_state_fails_surjectivity_and_constraint_projection() -> None:
    v = _by_name(check_problem(_variant("projection_drops_state.toml"),
                               only=["projection-surjective", "constraint-projection"]))
    ps = v["projection-surjective"]
    assert ps.status == "violated"
    ce = ps.counterexample
    assert (ce["rank"], ce["expected_rank"]) == (3, 4)
    assert ce["residual"] > 1.0  # the vertex with z = (px, py), px != py has no preimage
    assert ce["z"][0] != ce["z"][1]
    np.testing.assert_allclose(np.abs(ce["unreachable_direction"]), [0.5**0.5, 0.5**0.5, 0, 0],
                               atol=1e-9)
    assert v["constraint-projection"].status == "violated"


def test_obstacles_loosened_fail_tightening_and_constraint_projection(robot: BuiltProblem) -> None:
    broken = with_coarse_scheme(robot.problem, LooseningScheme())
    ctx = _ctx(robot, broken)
    v = _by_name(check_problem(ctx, only=["tube-feasible", "constraint-projection"]))
    tf = v["tube-feasible"]
    assert tf.status == "violated"
    ce = tf.counterexample
    assert ce["step"] == "states: tightened X_n(t) ⊆ X(t)"
    assert 3.0 <= ce["t"] <= 3.5 or 7.0 <= ce["t"] <= 7.5
    assert ce["excess"] == pytest.approx(0.1)
    cp = v["constraint-projection"]
    assert cp.status == "violated"
    assert cp.counterexample["residual"] == pytest.approx(0.1)


def test_terminal_set_not_invariant_fails() -> None:
    v = check_problem(_variant("terminal_not_invariant.toml"), only=["terminal-invariance"])[0]
    assert v.status == "violated"
    ce = v.counterexample
    assert ce["z"][0] == pytest.approx(30.0) and ce["z"][1] == pytest.approx(1.0)
    assert ce["violation"] == pytest.approx(0.5)  # px(+) = 30 + 0.5 * 1 > 30


def test_terminal_set_outside_state_set_fails(robot: BuiltProblem) -> None:
    spec = robot.spec
    term = spec.terminal.model_copy(update={"states": {"px": (0.0, 35.0), "py": (-1.0, 1.0)},
                                            "compute": None})  # typed, not computed
    b = build_problem(spec.model_copy(update={"terminal": term}))
    v = check_problem(b, only=["terminal-invariance"])[0]
    assert v.status == "violated" and v.counterexample["step"] == "Z_f ⊆ Z_n"
    assert v.counterexample["excess"] == pytest.approx(5.0)


def test_infeasible_initial_state_names_the_constraints() -> None:
    vs = _by_name(check_problem(_variant("infeasible_initial_state.toml"), examples=2,
                                only=["initial-feasibility", "recursive-feasibility"]))
    v = vs["initial-feasibility"]
    assert v.status == "violated"
    ce = v.counterexample
    assert ce["x0"] == [0.0, 0.0, 0.9, 3.0]
    assert any("step 1" in c and "py <= 1" in c for c in ce["constraints"])
    # Prop. 3.2 presupposes Assumption 3.1: the closed loop is not run
    assert "not run" in vs["recursive-feasibility"].method


def test_thin_tube_fails_tube_feasible(robot: BuiltProblem) -> None:
    broken = with_coarse_scheme(robot.problem, ThinTubeScheme(0.1, 0.5))
    v = check_problem(_ctx(robot, broken), only=["tube-feasible"])[0]
    assert v.status == "violated"
    ce = v.counterexample
    assert ce["step"].startswith("tube invariance")
    assert ce["bound"] == pytest.approx(0.05) and ce["excess"] == pytest.approx(0.05)
    assert max(abs(d) for d in ce["d"]) == pytest.approx(0.1)
    # the right tube (Omega = D for the dead-beat gain) holds
    good = with_coarse_scheme(robot.problem, ThinTubeScheme(0.1, 1.0))
    assert check_problem(_ctx(robot, good), only=["tube-feasible"])[0].status == "holds"


def test_third_party_tube_gets_the_built_in_verdict(robot: BuiltProblem) -> None:
    """The typed contract: a tube under another scheme name is checked exactly like the built-in one.

    With the dead-beat gain of the single integrator the mRPI set is D itself, so the built-in
    tube and the third-party scheme's Omega = D coincide; both get the exact verdict, and both
    fail alike when D is declared twice as large.
    """
    from mgmpc.plugins.schemes.tube import TubeScheme

    third = with_coarse_scheme(robot.problem, ThinTubeScheme(0.1, 1.0))
    builtin = with_coarse_scheme(robot.problem,
                                 TubeScheme({"px": 0.1, "py": 0.1}, K="deadbeat"))
    assert third.graph().segments[1].scheme == "thin-tube"
    v3, vb = (check_problem(_ctx(robot, p), only=["tube-feasible"])[0] for p in (third, builtin))
    assert v3.status == vb.status == "holds"
    assert v3.method.startswith("exact") and vb.method.startswith("exact")
    for p in (third, builtin):
        seg = p.graph().segments[1]
        assert seg.tube is not None and seg.tightening is not None
        seg.tube = dataclasses.replace(seg.tube, D=seg.tube.D.scaled(2.0))
    v3, vb = (check_problem(_ctx(robot, p), only=["tube-feasible"])[0] for p in (third, builtin))
    assert v3.status == vb.status == "violated"
    assert v3.counterexample["step"] == vb.counterexample["step"]
    assert v3.counterexample["excess"] == pytest.approx(vb.counterexample["excess"])


def test_real_tube_scheme_with_larger_declared_disturbance(robot: BuiltProblem) -> None:
    tube = pytest.importorskip("mgmpc.plugins.schemes.tube")
    try:
        scheme = tube.TubeScheme({"px": 0.05, "py": 0.05}, K="deadbeat")
        prob = with_coarse_scheme(robot.problem, scheme)
        seg = prob.graph().segments[1]
    except Exception as exc:  # the plugin is still being written by another engineer
        pytest.skip(f"tube scheme not usable yet: {exc}")
    assert check_problem(_ctx(robot, prob), only=["tube-feasible"])[0].status == "holds"
    assert seg.tube is not None
    # declare twice the disturbance the tube was computed for
    seg.tube = dataclasses.replace(seg.tube, D=seg.tube.D.scaled(2.0))
    v = check_problem(_ctx(robot, prob), only=["tube-feasible"])[0]
    assert v.status == "violated" and v.counterexample["step"].startswith("tube invariance")


def test_verdicts_are_plain_json(robot_paper: BuiltProblem) -> None:
    import json

    v = check_problem(load(BROKEN / "three_level_hidden_window.toml"),
                      only=["recursive-feasibility"], examples=2)[0]
    d = json.loads(json.dumps(v.to_dict()))
    assert d["status"] == "violated" and isinstance(d["counterexample"]["x0"], list)
    assert dataclasses.asdict(v)["obligation"] == "recursive-feasibility"


def test_unknown_obligation_and_bad_examples(robot: BuiltProblem) -> None:
    from mgmpc.errors import ConfigError

    with pytest.raises(ConfigError, match="did you mean 'model-consistency'"):
        check_problem(robot, only=["model-consistency2"])
    with pytest.raises(ConfigError, match="expected an integer >= 1"):
        check_problem(robot, examples=0)
    assert ROOT.is_dir()
