"""Exact recursive feasibility for linear chains (issue 7, deliverable 1): LPs over P(t) x D per
row of the next OCP, one time per activity pattern of (t, t + dt), candidate families."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from proofs_helpers import BROKEN, ROOT

from mgmpc.build import BuiltProblem, load
from mgmpc.examples.linear_models import rc_air_chain_toml
from mgmpc.lp import FixedLP
from mgmpc.proofs import check_problem
from mgmpc.proofs import feasibility_exact as fe
from mgmpc.proofs._common import CheckContext
from mgmpc.proofs.feasibility import _exact, affine_rows

ROBOT = ROOT / "examples" / "robot.toml"


def _rf(built: BuiltProblem | CheckContext, examples: int = 2):  # type: ignore[no-untyped-def]
    (v,) = check_problem(built, only=["recursive-feasibility"], examples=examples)
    return v


def _variant(tmp_path: Path, name: str, text: str) -> CheckContext:
    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    return CheckContext.from_built(load(f))


def _with_window(tmp_path: Path, name: str, t: str, states: str) -> CheckContext:
    """robot.toml plus one window ``t = [a, b]`` on ``states`` (a TOML inline table)."""
    text = ROBOT.read_text().replace(
        "[terminal]", f'[[obstacles]]\nname = "{name}"\nt = {t}\nstates = {states}\n\n[terminal]', 1)
    return _variant(tmp_path, name.replace(" ", "_"), text)


# ---------------------------------------------------------------------------- the robot
def test_robot_is_exact_for_every_state_and_time(robot: BuiltProblem) -> None:
    v = _rf(robot)
    assert v.status == "holds" and v.kind == "exact", v.message
    assert "for every feasible state and every t >= 0" in v.message
    assert "family 'proof'" in v.message
    assert "second opinion sampled: 2 examples, seed 0" in v.method


def test_the_certificate_agrees_with_the_candidate_at_points_of_p_t(robot_paper: BuiltProblem,
                                                                     robot: BuiltProblem) -> None:
    """Soundness: at vertices of P(t) and at convex combinations of them the certified family's
    candidate satisfies the next OCP, numerically; the proof family on robot_paper does not."""
    rng = np.random.default_rng(3)
    for built, fam, ok in ((robot, "proof", True), (robot_paper, "re-chosen switch input", True),
                           (robot_paper, "proof", False)):
        ctx = CheckContext.from_built(built)
        tr = ctx.controller().transcription
        G, P, g0 = affine_rows(tr)  # type: ignore[misc]
        cand = fe.affine_candidate(tr, fam)
        dt = ctx.problem.dt
        worst = 0.0
        for t in (0.0, 2.5, 6.5):
            lbg, ubg = tr.bounds(t)
            A = np.hstack([P, G])
            lp = FixedLP(A, lbg - g0, ubg - g0)
            pts = []
            for _ in range(6):
                r = lp.maximise(rng.standard_normal(A.shape[1]))
                st, y = r.status, r.x
                assert st == "optimal"
                pts.append(y)
            lam = rng.dirichlet(np.ones(len(pts)))
            pts.append(sum(la * p for la, p in zip(lam, pts, strict=True)))
            for y in pts:
                yy = np.concatenate([y, np.zeros(tr.nx0)])
                assert tr.violation(yy[tr.nx0:tr.nx0 + tr.nw], yy[:tr.nx0], t).max() <= 1e-6
                wc, xn = cand(yy)
                worst = max(worst, float(tr.violation(wc, xn, t + dt).max()))
        assert (worst <= 1e-6) == ok, (fam, worst)


# ---------------------------------------------------------------------------- the paper's formulation
def test_robot_paper_is_certified_by_the_re_chosen_switch_input(robot_paper: BuiltProblem) -> None:
    v = _rf(robot_paper)
    assert v.status == "holds" and v.kind == "exact", v.message
    assert "family 're-chosen switch input'" in v.message
    # the proof's own candidate fails; its worst case over every feasible state: the detailed
    # successor velocity vx(ks) + dt F/m = 1.5 + 3 against the reused coarse v(1) = -1.5
    assert "The proof's own candidate (family 'proof') fails: worst case 6 " in v.message
    assert "link equality on vx" in v.message
    # the second opinion: the proof's LP-built candidate from the solver's solution at the origin
    assert "infeasible at x0=[0.0, 0.0, 0.0, 0.0], t=0 s (violation 0.717)" in v.message
    assert "VIOLATED" not in v.message


def test_robot_paper_proof_family_worst_case_is_6(robot_paper: BuiltProblem) -> None:
    ctx = CheckContext.from_built(robot_paper)
    ex, why = _exact(ctx, ctx.controller())
    assert ex is not None and why == ""
    proof = ex.results[0]
    assert proof.family == "proof" and not proof.holds(1e-7)
    assert proof.worst is not None and proof.worst.excess == pytest.approx(6.0, abs=1e-9)
    assert ex.certified == "re-chosen switch input"


# ---------------------------------------------------------------------------- robot_three_level
@pytest.mark.slow
def test_three_level_second_transition_is_rejected_with_the_0_65_counterexample() -> None:
    """The first robot_three_level.toml (planar stage of 7 steps); the shipped one is certified
    (tests/test_examples_multistage.py)."""
    v = _rf(load(BROKEN / "three_level_hidden_window.toml"))
    assert v.status == "violated" and v.kind == "exact"
    # not "recursive feasibility VIOLATED": no state with an infeasible next OCP was found
    assert "VIOLATED" not in v.message
    assert "not a proof that recursive feasibility fails" in v.message
    ce = v.counterexample
    # transition 2 (coarse -> progress): py is hidden from the last stage, and a window on py
    # at the coarse stage's exact-shift node cannot be met by re-choosing the switch input alone
    assert "stage 2 ('coarse'), step 8" in ce["row"] and "py <= -0.4" in ce["row"]
    worst = max(p["per_state_proof"] for p in ce["per_state"])
    assert worst == pytest.approx(0.65, abs=1e-9)  # py = 1 - 0.75 against -0.4
    assert "violated by up to 0.65 " in v.message
    for p in ce["per_state"]:  # re-choosing the last reused input too succeeds there
        assert p["per_state_re-chosen switch input"] <= 1e-6


# ---------------------------------------------------------------------------- every t >= 0
@pytest.mark.slow
def test_a_window_after_the_simulated_span_breaks_recursive_feasibility(tmp_path: Path) -> None:
    v = _rf(_with_window(tmp_path, "late wall", "[60.0, 60.5]", "{ px = [0.0, 5.0] }"))
    assert v.status == "violated" and v.kind == "exact"
    assert v.message.startswith("recursive feasibility VIOLATED")
    bad = v.counterexample["infeasible_next_ocp"]
    assert bad["t"] == pytest.approx(49.5, abs=1e-6)  # 10 s before the wall: 18 m at 1.5 m/s
    assert bad["next_ocp_phase1_slack"] > 1e-3
    assert "px <= 4.9" in bad["row"]


def test_pattern_times_cover_every_real_time(robot: BuiltProblem) -> None:
    ctx = CheckContext.from_built(robot)
    tr = ctx.controller().transcription
    dt = ctx.problem.dt
    times = fe.pattern_times(tr, dt)
    rows = tr.tv.rows

    def key(t: float) -> bytes:
        return np.concatenate([tr.bounds(t)[1][rows], tr.bounds(t + dt)[1][rows]]).tobytes()

    reps = {key(t) for t in times}
    assert len(reps) == len(times)  # one time per pattern
    rng = np.random.default_rng(0)
    probes = np.concatenate([rng.uniform(0.0, 30.0, 400), np.arange(0.0, 30.0, 0.25),
                             [1e6]])  # dense, the grid, and long after every window
    assert all(key(float(t)) in reps for t in probes)
    assert key(times[-1]) == key(1e6)  # the last pattern: every window has ended


def test_pattern_times_without_windows_is_one_time(tmp_path: Path) -> None:
    text = ROBOT.read_text()
    text = text[:text.index("[[obstacles]]")] + text[text.index("[terminal]"):]
    ctx = _variant(tmp_path, "no_windows", text)
    tr = ctx.controller().transcription
    assert fe.pattern_times(tr, ctx.problem.dt) == [0.0]


# ---------------------------------------------------------------------------- applicability
def test_nonlinear_and_multi_rate_problems_keep_the_sampled_check() -> None:
    v = _rf(load(ROOT / "examples" / "robot_drag.toml"))
    assert v.kind == "sampled" and "exact: not applicable" in v.method
    assert "nonlinear" in v.method


def test_affine_candidate_is_affine_and_matches_its_construction(robot: BuiltProblem) -> None:
    ctx = CheckContext.from_built(robot)
    tr = ctx.controller().transcription
    for fam in fe.FAMILIES:
        cand = fe.affine_candidate(tr, fam)
        y = np.random.default_rng(1).standard_normal(2 * tr.nx0 + tr.nw)
        x0, w, d = fe.split(tr, y)
        wc, xn = fe._candidate(tr, x0, w, d, fam)
        np.testing.assert_allclose(cand(y)[0], wc, atol=1e-9)
        np.testing.assert_allclose(cand(y)[1], xn, atol=1e-9)


# ---------------------------------------------------------------------------- the plant's disturbance
TUBE = ROOT / "examples" / "robot_tube_first.toml"
_PLANT = "disturbance = { states = { px = 0.02, vx = 0.02, py = 0.02, vy = 0.02 }"


@pytest.mark.slow
def test_tube_first_stage_is_exact_for_every_plant_disturbance_in_the_box() -> None:
    v = _rf(load(TUBE))
    assert v.status == "holds" and v.kind == "exact", v.message
    assert "d in the [simulation].disturbance box" in v.message


@pytest.mark.slow
def test_a_plant_disturbance_three_times_d_breaks_recursive_feasibility(tmp_path: Path) -> None:
    text = TUBE.read_text()
    assert _PLANT in text
    ctx = _variant(tmp_path, "tube_3d", text.replace(_PLANT, _PLANT.replace("0.02", "0.06")))
    ctx.sim_steps = 4
    v = _rf(ctx, examples=1)
    assert v.status == "violated" and v.kind == "exact"
    assert v.message.startswith("recursive feasibility VIOLATED")
    bad = v.counterexample["infeasible_next_ocp"]
    assert np.allclose(np.abs(bad["d"]), 0.06)  # a corner of the plant's box, outside D
    assert bad["next_ocp_phase1_slack"] > 1e-3
    assert "initial constraint" in bad["row"]  # x0' - x(0) leaves the tube
    assert "leaves the tube's D" in v.message


# ---------------------------------------------------------------------------- a hidden state
@pytest.mark.parametrize(("bound", "holds"), [(2.2, True), (2.3, False)])
def test_a_hidden_state_makes_a_loose_coarse_input_bound_fail(tmp_path: Path, bound: float,
                                                              holds: bool) -> None:
    """Wall and slab temperatures are hidden from the air model. The heat h = 0.5 q + hm(x) with
    hm = -0.15 Ta + 0.1 Tw + 0.05 Ts: a coarse step h = b from Ta <= 22 - b must be realisable for
    every hidden Tw, Ts in [18, 22], i.e. 2.5 - 0.15 (4 - b) >= b, b <= 1.9 / 0.85 = 2.235.
    The existential model-consistency holds for both bounds; the exact recursive feasibility
    certifies 2.2 and rejects 2.3 (q would need 5.11 > 5)."""
    ctx = _variant(tmp_path, f"rc_{bound}", rc_air_chain_toml(bound))
    vs = {v.obligation: v for v in check_problem(ctx, only=["model-consistency",
                                                            "recursive-feasibility"], examples=2)}
    assert vs["model-consistency"].status == "holds"
    rf = vs["recursive-feasibility"]
    assert rf.kind == "exact"
    assert (rf.status == "holds") == holds, rf.message
    if not holds:
        assert rf.counterexample["excess"] == pytest.approx(0.11, abs=1e-6)  # (2.3 - 2.245) / 0.5
        assert "exact-shift constraint q" in rf.counterexample["row"]
        assert "VIOLATED" not in rf.message  # the next OCP stays feasible: a candidate failure


def test_a_window_between_grid_times_is_certified_on_the_grid_only(tmp_path: Path) -> None:
    """A wall px <= 5 at t in [13.2, 13.3]: no node of an OCP at t = k * 0.5 s ever meets it, but
    at t = 2.7 s (off the grid) it enters the horizon's end, 25 m away."""
    v = _rf(_with_window(tmp_path, "off-grid wall", "[13.2, 13.3]", "{ px = [0.0, 5.0] }"))
    assert v.status == "holds" and v.kind == "exact", v.message
    assert "every OCP time t = 0 + k*0.5 s, k >= 0" in v.message
    assert "Not for every real t: family 'proof' fails by 25.1 at t=2.7 s" in v.message


def test_the_lp_helper_agrees_with_scipy_and_reports_unbounded_and_infeasible() -> None:
    A = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    from scipy.optimize import linprog

    lp = FixedLP(A, np.array([0.0, 0.0, -np.inf]), np.array([2.0, 3.0, 4.0]))
    A_ub = np.vstack([A, -A[:2]])
    b_ub = np.r_[2.0, 3.0, 4.0, 0.0, 0.0]
    for c in ([1.0, 1.0], [1.0, -2.0], [-1.0, 0.5]):
        r = lp.maximise(np.array(c))
        st, val, y = r.status, r.fun, r.x
        ref = linprog(-np.array(c), A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * 2)
        assert st == "optimal" and ref.status == 0 and val == pytest.approx(-ref.fun, abs=1e-9)
        assert y is not None and np.all(A @ y <= lp.hi + 1e-9)
    assert lp.maximise(np.array([1.0, 1.0])).fun == pytest.approx(4.0)
    half = FixedLP(A[:1], np.array([0.0]), np.array([2.0]))  # y2 free: unbounded along it
    assert half.maximise(np.array([0.0, 1.0])).status == "unbounded"
    empty = FixedLP(A[:1], np.array([3.0]), np.array([2.0]))
    assert empty.maximise(np.array([1.0, 0.0])).status == "infeasible"


def test_patterns_without_feasible_state_are_named(tmp_path: Path) -> None:
    """A second window py <= -0.5 while obstacle 1 needs py >= 0.4 (t in [3, 3.5]): every OCP whose
    horizon meets it is infeasible, P(t) is empty there; after it the chain is certified."""
    v = _rf(_with_window(tmp_path, "contradiction", "[3.0, 3.5]", "{ py = [-1.0, -0.5] }"))
    assert v.status == "holds" and v.kind == "exact", v.message
    assert "the OCP has no feasible state at all" in v.message
    assert "first t=0 s" in v.message and "no OCP is ever feasible" not in v.message


def test_a_solver_failure_on_a_feasible_next_ocp_is_no_violation(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """building.toml: the exact check certifies recursive feasibility. When the sampled second
    opinion meets a next OCP the QP solver does not re-solve although the proof's candidate
    satisfies it (as OSQP did at a vertex state), that is a solver failure on a feasible OCP (the
    controller applies the candidate), not a violation: "violated" is reserved for a state whose
    next OCP is infeasible. The second opinion's failure is injected so the test does not depend
    on which draw meets the solver's weak spot."""
    from mgmpc.proofs import feasibility as feas

    built = load(ROOT / "examples" / "building.toml")
    v = check_problem(built, only=["recursive-feasibility"])[0]
    assert v.status == "holds" and v.kind == "exact", v.message
    x0 = np.array([20.0, 5.0, 20.0])
    stuck = feas.ShiftOutcome(x0, 55800.0, True, x0, candidate_violation=1.92e-7, resolved=False,
                              resolve_status="osqp: maximum iterations reached")
    assert stuck.candidate_ok and not stuck.ok
    monkeypatch.setattr(feas, "_sampled", lambda ctx, ctrl, run=None: (5, stuck, ""))
    v = check_problem(built, only=["recursive-feasibility"])[0]
    assert v.status == "holds" and v.kind == "exact", v.message
    assert "a solver failure on a feasible OCP" in v.message
    assert "osqp: maximum iterations reached" in v.message and "infeasible at x0" not in v.message


# ---------------------------------------------------------------------------- dual certificates
def _with_and_without_duals(ctx: CheckContext, family: str, monkeypatch: pytest.MonkeyPatch,
                            first: int | None = None) -> tuple[fe.ExactResult, fe.ExactResult]:
    """One family over every pattern (the ``first`` ones): with the reference's dual
    certificates, and with every certificate void (every row an LP)."""
    from mgmpc.proofs.feasibility import _families, _plant_set

    ctrl = ctx.controller()
    D, _ = _plant_set(ctx)
    tr = ctrl.transcription
    rows = affine_rows(tr)
    times = fe.pattern_times(tr, ctx.problem.dt, start=0.0)[:first]
    cand = _families(ctrl, D).candidate(0, family)
    with_duals = fe.FamilyLPs(tr, rows, cand, D).run(ctx.problem.dt, times, ctx.tol.lp)
    with monkeypatch.context() as m:
        m.setattr(fe.DualBounds, "upper", lambda self, lo, hi, box=None:
                  np.full(self.Lp.shape[0], np.inf))
        every_lp = fe.FamilyLPs(tr, rows, cand, D).run(ctx.problem.dt, times, ctx.tol.lp)
    assert every_lp.rows_dual == 0
    # the LPs saved are the rows counted by certificate; the rest is the same
    assert with_duals.lps + with_duals.rows_dual == every_lp.lps
    assert with_duals.rows_implied == every_lp.rows_implied
    assert with_duals.empty == every_lp.empty
    assert with_duals.holds(ctx.tol.lp) == every_lp.holds(ctx.tol.lp)
    if not every_lp.holds(ctx.tol.lp):  # the worst case and the violations of every LP
        key = lambda r: (r.row, r.side, r.t, r.excess, r.y.tobytes())  # noqa: E731
        assert key(with_duals.worst) == key(every_lp.worst)
        assert [key(r) for r in with_duals.violations] == [key(r) for r in every_lp.violations]
    return with_duals, every_lp


def test_dual_certificates_change_no_answer(robot_paper: BuiltProblem,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """The rows the reference's dual certificates decide are rows an LP finds holding: the
    family that holds keeps holding, with most rows decided without an LP."""
    ctx = CheckContext.from_built(robot_paper)
    with_duals, _ = _with_and_without_duals(ctx, "re-chosen switch input", monkeypatch)
    assert with_duals.holds(ctx.tol.lp) and with_duals.rows_dual > with_duals.lps


def test_dual_certificates_keep_the_worst_cases_of_a_family_that_fails_at_some_patterns(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A window after the simulated span: the family fails at the patterns around it and holds
    at the others, where the certificates save LPs; a failing pattern is solved row by row."""
    ctx = _with_window(tmp_path, "late wall", "[60.0, 60.5]", "{ px = [0.0, 5.0] }")
    with_duals, every_lp = _with_and_without_duals(ctx, "proof", monkeypatch)
    assert not every_lp.holds(ctx.tol.lp) and with_duals.rows_dual > 0
    assert len(with_duals.violations) == len(every_lp.violations) > 0


def test_a_failing_pattern_stops_where_no_row_can_reach_its_largest_excesses(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Three times the tube's D: every pattern fails by several rows; once KEEP of them are
    found, the rows whose certificates bound them below the KEEP-th need no LP, and the worst
    case and the kept violations are still those of every LP."""
    text = TUBE.read_text()
    ctx = _variant(tmp_path, "tube_3d", text.replace(_PLANT, _PLANT.replace("0.02", "0.06")))
    with_duals, every_lp = _with_and_without_duals(ctx, "proof", monkeypatch, first=4)
    assert not every_lp.holds(ctx.tol.lp)
    assert with_duals.rows_dual > 0 and len(with_duals.violations) == 4 * fe.KEEP
