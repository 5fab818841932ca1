"""No silent passes: verdict statuses, the summary line, exit codes, error verdicts, sampled
nonlinear projections, the plant disturbance against D, initial feasibility by LP phase 1."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from proofs_helpers import BROKEN, ROOT

from mgmpc.build import BuiltProblem, load
from mgmpc.cli.check_cmd import exit_code, summary_line
from mgmpc.errors import CheckError
from mgmpc.problem import Problem, Transition
from mgmpc.projection import Projection
from mgmpc.proofs import check_problem
from mgmpc.proofs._common import TOLERANCES, CheckContext
from mgmpc.proofs.feasibility import ShiftOutcome
from mgmpc.proofs.verdict import Verdict

ROBOT = ROOT / "examples" / "robot.toml"


def _v(status: str, error_kind: str = "") -> Verdict:
    return Verdict("x", "ref", "none", status, 0.0, "", error_kind=error_kind)  # type: ignore[arg-type]


@pytest.fixture
def _cli(mgmpc_cli):  # noqa: ANN001, ANN202
    """``mgmpc check ARGS`` in process (see ``mgmpc_cli`` in tests/conftest.py)."""
    return lambda *args: mgmpc_cli("check", *args, cwd=ROOT)


def _by_name(vs: list[Verdict]) -> dict[str, Verdict]:
    return {v.obligation: v for v in vs}


# ---------------------------------------------------------------------------- summary, exit codes
def test_summary_line_counts_each_status_separately() -> None:
    vs = [_v("holds"), _v("holds"), _v("not-applicable"), _v("unchecked"),
          _v("error", "internal"), _v("violated")]
    assert summary_line(vs) == ("6 obligations: 2 hold, 1 violated, 1 not applicable, "
                                "1 unchecked, 1 error")
    assert summary_line([_v("holds")]) == "1 obligation: 1 hold"


@pytest.mark.parametrize(("statuses", "allow", "code"), [
    (["holds", "not-applicable"], False, 0),
    (["holds", "unchecked"], False, 4),
    (["holds", "unchecked"], True, 0),
    (["holds", "violated", "unchecked"], True, 1),
    (["violated", ("error", "input")], False, 2),
    (["violated", ("error", "input"), ("error", "internal")], True, 3),
    ([("error", "internal")], True, 3),
])
def test_exit_code(statuses: list, allow: bool, code: int) -> None:
    vs = [_v(*s) if isinstance(s, tuple) else _v(s) for s in statuses]
    assert exit_code(vs, allow) == code


def test_only_holds_and_not_applicable_are_ok() -> None:
    assert [_v(s).ok for s in ("holds", "not-applicable", "unchecked", "error", "violated")] == \
        [True, True, False, False, False]


def test_no_terminal_set_is_unchecked_exit_4_and_allowed(_cli, tmp_path: Path) -> None:
    text = ROBOT.read_text()
    f = tmp_path / "no_terminal.toml"
    f.write_text(text[:text.index("[terminal]")] + text[text.index("[simulation]"):])
    p = _cli(str(f), "--only", "terminal-invariance")
    assert p.returncode == 4, p.stdout + p.stderr
    assert "UNCHECKED (no terminal set)" in p.stdout and "1 obligation: 1 unchecked" in p.stdout
    p = _cli(str(f), "--only", "terminal-invariance", "--allow-unchecked")
    assert p.returncode == 0, p.stdout + p.stderr


# ---------------------------------------------------------------------------- errors are not passes
def test_assertion_error_in_dynamics_is_an_error_verdict_and_exit_3(_cli, monkeypatch) -> None:
    from mgmpc import model as m

    orig = m.LinearModel.f

    def f(self, x, u):  # noqa: ANN001, ANN202
        if not isinstance(x, (ca.SX, ca.MX)) and self.name == "robot-detailed":
            raise AssertionError("a user's assert inside the dynamics")
        return orig(self, x, u)

    monkeypatch.setattr(m.LinearModel, "f", f)
    p = _cli("examples/robot.toml", "--examples", "2")
    assert p.returncode == 3, p.stdout + p.stderr
    assert "recursive-feasibility (Proposition 3.2) error (internal)" in p.stdout
    assert "AssertionError" in p.stdout and "a user's assert inside the dynamics" in p.stdout
    assert "holds" in p.stdout  # the exact obligations still ran
    assert "error" in p.stdout.splitlines()[-1] and "hold" in p.stdout.splitlines()[-1]


def test_check_error_inside_a_sampled_check_is_an_error_not_a_pass(monkeypatch) -> None:
    """CheckError subclasses AssertionError: the sampled check must not read it as its own signal."""
    from mgmpc.proofs import consistency_sampled

    def boom(self, *a, **k):  # noqa: ANN001, ANN002, ANN003
        raise CheckError("raised inside the consistency NLP", {})

    monkeypatch.setattr(consistency_sampled.ConsistencyNLP, "residual", boom)
    monkeypatch.setattr(consistency_sampled.ConsistencyNLP, "depth", boom)  # the margin's solve
    (v,) = check_problem(load(ROOT / "examples" / "robot_drag.toml"), only=["model-consistency"],
                         examples=3)
    assert v.status == "error" and v.error_kind == "internal"
    assert "CheckError" in v.message and "transition 1" in v.message


def _unbounded_coarse_inputs(tmp_path: Path) -> Path:
    text = ROBOT.read_text()
    old_v = "constraints.inputs = { vx = [-3.0, 3.0], vy = [-3.0, 3.0] }"
    old_s = 'scheme = { plugin = "robot-granularity", params = { obstacle_margin = 0.1 } }'
    assert old_v in text and old_s in text
    f = tmp_path / "unbounded.toml"
    old_t = 'compute = "control-invariant"'
    assert old_t in text
    f.write_text(text.replace(old_v, "constraints.inputs = { vx = [-inf, inf], vy = [-3.0, 3.0] }")
                 .replace(old_s, "")  # a typed terminal set: a computed one needs a bounded V
                 .replace(old_t, "states = { px = [0.0, 30.0], py = [-1.0, 1.0] }"))
    return f


def test_unbounded_coarse_input_set_is_an_error_naming_the_set(tmp_path: Path) -> None:
    vs = _by_name(check_problem(load(_unbounded_coarse_inputs(tmp_path)), examples=2))
    assert len(vs) == 8  # every obligation ran
    for name in ("projection-surjective", "constraint-projection", "model-consistency"):
        v = vs[name]
        assert v.status == "error" and v.error_kind == "input", (name, v.status, v.message)
        assert "unbounded: stage 2 ('coarse') input set V" in v.message
        assert v.counterexample["exception"] == "UnboundedSetError"
    assert vs["terminal-invariance"].status == "holds"
    assert vs["initial-feasibility"].status == "holds"
    assert exit_code(list(vs.values())) == 2


# ---------------------------------------------------------------------------- tolerances
def test_candidate_ok_uses_the_tolerance_passed_in() -> None:
    out = ShiftOutcome(np.zeros(1), 0.0, True, candidate_violation=5e-5, tol=1e-4)
    assert out.candidate_ok
    out.tol = 1e-5
    assert not out.candidate_ok


def test_one_tolerance_table_reaches_the_lp_certificates(robot: BuiltProblem) -> None:
    """A huge LP tolerance lets the loose velocity bound through: the table is really used."""
    ctx = CheckContext.from_built(load(BROKEN / "loose_velocity.toml"))
    assert ctx.tol == TOLERANCES and ctx.feas_tol == TOLERANCES.feasibility
    (v,) = check_problem(ctx, only=["model-consistency"])
    assert v.status == "violated"
    ctx.tol = type(TOLERANCES)(lp=10.0)
    (v,) = check_problem(ctx, only=["model-consistency"])
    assert v.status == "holds"


# ---------------------------------------------------------------------------- nonlinear projections
def _with_projection(built: BuiltProblem, name: str, fn) -> CheckContext:  # noqa: ANN001
    pr = built.problem
    P = Projection(name, pr.stages[0].model, pr.stages[1].model, fn)
    ctx = CheckContext.from_built(built)
    ctx.problem = Problem(list(pr.stages), [Transition(P, pr.transitions[0].exact_shift)],
                          pr.terminal_set, name=name)
    return ctx


def test_nonlinear_projection_is_sampled_for_2_1_and_2_3(robot: BuiltProblem) -> None:
    ctx = _with_projection(robot, "cubic", lambda x, u: (ca.vertcat(x[0], x[2]),
                                                         ca.vertcat(x[1] + 0.1 * x[1] ** 3, x[3])))
    vs = _by_name(check_problem(ctx, only=["projection-surjective", "constraint-projection"],
                                examples=8))
    for v in vs.values():
        assert v.status == "holds", v.message
        assert v.kind == "sampled" and "seed 0" in v.method
        assert "no counterexample in" in v.message


def test_broken_nonlinear_projection_is_violated(robot: BuiltProblem) -> None:
    """v_x = tanh(vx) never reaches the coarse bound 1.5: no preimage of v_x = 1.5."""
    ctx = _with_projection(robot, "tanh", lambda x, u: (ca.vertcat(x[0], x[2]),
                                                        ca.vertcat(ca.tanh(x[1]), x[3])))
    vs = _by_name(check_problem(ctx, only=["projection-surjective", "constraint-projection"],
                                examples=8))
    v = vs["constraint-projection"]
    assert v.status == "violated" and v.kind == "sampled"
    assert abs(v.counterexample["v"][0]) == pytest.approx(1.5)
    assert v.counterexample["residual"] == pytest.approx(1.5 - 1.0, abs=0.01)
    s = vs["projection-surjective"]
    assert s.status == "violated"
    assert s.counterexample["residual"] == pytest.approx(3.0 - np.tanh(3.0), abs=1e-3)


# ---------------------------------------------------------------------------- plant disturbance
def _tube_first(tmp_path: Path, half: float) -> Path:
    text = (ROOT / "examples" / "robot_tube_first.toml").read_text()
    old = "disturbance = { states = { px = 0.02, vx = 0.02, py = 0.02, vy = 0.02 }, seed = 1 }"
    assert old in text
    f = tmp_path / f"tube_{half}.toml"
    f.write_text(text.replace(old, f"disturbance = {{ states = {{ px = 0.02, vx = {half}, "
                                   f"py = 0.02, vy = 0.02 }}, seed = 1 }}"))
    return f


def test_plant_disturbance_inside_d_holds(tmp_path: Path) -> None:
    (v,) = check_problem(load(_tube_first(tmp_path, 0.02)), only=["tube-feasible"])
    assert v.status == "holds" and "plant disturbance" in v.message


def test_plant_disturbance_three_times_d_is_violated_naming_the_direction(tmp_path: Path) -> None:
    (v,) = check_problem(load(_tube_first(tmp_path, 0.06)), only=["tube-feasible"])
    assert v.status == "violated"
    ce = v.counterexample
    assert ce["direction"] == "+vx" and ce["excess"] == pytest.approx(0.04)
    assert ce["d"] == [0.0, 0.06, 0.0, 0.0]
    assert "+vx" in v.message


def test_plant_disturbance_with_a_nominal_first_stage_is_violated(tmp_path: Path) -> None:
    f = tmp_path / "nominal_disturbed.toml"
    f.write_text(ROBOT.read_text() + "\n[simulation.disturbance]\nstates = { vy = 0.01 }\n")
    (v,) = check_problem(load(f), only=["tube-feasible"])
    assert v.status == "violated"
    assert v.counterexample["direction"] == "vy" and "D = {0}" in v.message


# ---------------------------------------------------------------------------- initial feasibility
def test_initial_feasibility_of_a_linear_problem_is_certified_by_lp(robot: BuiltProblem) -> None:
    (v,) = check_problem(robot, only=["initial-feasibility"])
    assert v.status == "holds" and v.method.startswith("exact: LP phase 1 (HiGHS")
    assert "status 'Solve_Succeeded'" in v.message and "largest violation" in v.message


def test_initial_feasibility_lp_phase1_certifies_infeasibility() -> None:
    (v,) = check_problem(load(BROKEN / "infeasible_initial_state.toml"),
                         only=["initial-feasibility"])
    assert v.status == "violated" and v.kind == "exact"


def test_initial_feasibility_of_a_nonlinear_problem_is_numerical() -> None:
    (v,) = check_problem(load(ROOT / "examples" / "robot_drag.toml"), only=["initial-feasibility"])
    assert v.status == "holds" and v.kind == "numerical"
    assert "feasible up to 1e-06" in v.message


# ---------------------------------------------------------------------------- scenario trees
def test_tree_recursive_feasibility_is_re_solve_only() -> None:
    ctx = CheckContext.from_built(load(ROOT / "examples" / "robot_scenario.toml"))
    ctx.sim_steps = 3
    (v,) = check_problem(ctx, only=["recursive-feasibility"], examples=2)
    assert v.status == "holds" and v.kind == "re-solve only"
    assert "shifted candidate of the proof was feasible" not in v.message
    assert "not the proof's step" in v.message


@pytest.mark.parametrize(("image_inside", "declared_inside", "words"), [
    (True, True, "equal the image"), (True, False, "larger than the image"),
    (False, True, "lie inside the image"), (False, False, "neither contain nor lie inside")])
def test_equal_image_note_tests_both_inclusions(image_inside: bool, declared_inside: bool,
                                                words: str) -> None:
    from mgmpc.proofs.projection import _image_relation

    assert words in _image_relation(image_inside, declared_inside)


# ---------------------------------------------------------------------------- every window pattern
def test_a_window_after_the_simulated_span_is_examined(tmp_path: Path) -> None:
    """robot.toml (40 steps = 20 s) plus a wall px <= 5 at t in [60, 60.5]: the terminal node meets
    it at t = 59.5 s, outside the simulated span; the exact check must still see it."""
    text = ROBOT.read_text()
    f = tmp_path / "late_window.toml"
    f.write_text(text.replace("[terminal]", '[[obstacles]]\nname = "late wall"\nt = [60.0, 60.5]\n'
                              'states = { px = [0.0, 5.0] }\n\n[terminal]', 1))
    built = load(f)
    ctx = CheckContext.from_built(built)
    assert ctx.sim_times()[-1] == pytest.approx(20.0) and ctx.ocp_times()[-1] >= 60.5
    (v,) = check_problem(ctx, only=["terminal-invariance"])
    assert v.status == "violated" and v.kind == "exact"
    assert v.counterexample["t"] == pytest.approx(59.5)
    assert v.counterexample["violation"] == pytest.approx(24.4, abs=0.1)


def test_an_internal_error_outside_the_obligations_exits_3(_cli, monkeypatch) -> None:
    from mgmpc.proofs import _common

    def boom(*a, **k):  # noqa: ANN002, ANN003, ANN202
        raise ZeroDivisionError("a bug outside every obligation")

    monkeypatch.setattr(_common.CheckContext, "from_built", classmethod(boom))
    p = _cli("examples/robot.toml")
    assert p.returncode == 3, p.stdout + p.stderr
    assert "internal error: ZeroDivisionError" in p.stderr


def test_recursive_feasibility_names_a_plant_disturbance_outside_d(tmp_path: Path) -> None:
    f = tmp_path / "nominal_disturbed.toml"
    f.write_text(ROBOT.read_text() + "\n[simulation.disturbance]\nstates = { vy = 0.05 }\n")
    ctx = CheckContext.from_built(load(f))
    ctx.sim_steps = 4
    (v,) = check_problem(ctx, only=["recursive-feasibility"], examples=1)
    assert v.status == "violated"
    assert "plant disturbance" in v.message and "direction vy" in v.message
    assert v.counterexample["plant_disturbance"]["direction"] == "vy"
