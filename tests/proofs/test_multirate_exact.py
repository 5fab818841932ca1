"""Exact recursive feasibility of aligned multi-rate chains: one LP family per phase transition
(docs/proof.md, "Multi-rate chains"), the certified example and two broken variants."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from proofs_helpers import ROOT

from mgmpc.build import load
from mgmpc.multirate import phase_of
from mgmpc.proofs import check_file
from mgmpc.proofs import feasibility_exact as fe

EXAMPLES = ROOT / "examples"


def _variant(tmp_path: Path, name: str, edits: list[tuple[str, str]]) -> Path:
    text = (EXAMPLES / name).read_text()
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    out = tmp_path / "variant.toml"
    out.write_text(text)
    return out


def _verdicts(path: Path) -> dict[str, object]:
    return {v.obligation: v for v in check_file(path, examples=4, seed=0)}


def test_pattern_times_follow_the_phase() -> None:
    ctrl = load(EXAMPLES / "robot_multirate.toml").controller()
    tr0, tr1 = ctrl.transcriptions
    times = [fe.pattern_times(tr0, 0.5, 0.0, tr1, (0, 2)),
             fe.pattern_times(tr1, 0.5, 0.0, tr0, (1, 2))]
    for p, ts in enumerate(times):
        assert ts and all(phase_of(t, 0.5, 2) == p for t in ts)
    assert [len(ts) for ts in times] == [22, 22]
    # each phase's last pattern is the one after every window has ended (as at t = 100 s)
    for (tr, tr_n), ts, late in (((tr0, tr1), times[0], 100.0), ((tr1, tr0), times[1], 100.5)):
        assert np.array_equal(tr.bounds(ts[-1])[1], tr.bounds(late)[1])
        assert np.array_equal(tr_n.bounds(ts[-1] + 0.5)[1], tr_n.bounds(late + 0.5)[1])


@pytest.mark.slow
def test_the_multirate_example_is_certified_exactly() -> None:
    verdicts = _verdicts(EXAMPLES / "robot_multirate.toml")
    assert {k: v.status for k, v in verdicts.items()} == {  # type: ignore[attr-defined]
        k: "not-applicable" if k == "tube-feasible" else "holds" for k in verdicts}
    rf = verdicts["recursive-feasibility"]
    assert rf.kind == "exact"  # type: ignore[attr-defined]
    msg = rf.message  # type: ignore[attr-defined]
    assert "for every feasible state and every t >= 0" in msg
    assert "2 phases of the aligned multi-rate chain" in msg and "family 'proof'" in msg
    # 1198 rows need a bound: 64 by an LP, 1134 by the dual certificates of the pattern after
    # every window
    assert "(64 LPs and 1134 rows by dual certificates, 44 patterns" in rf.method  # type: ignore[attr-defined]


@pytest.mark.slow
def test_a_window_between_two_coarser_nodes_is_rejected(tmp_path: Path) -> None:
    """robot_three_stage.toml made aligned: the window [7.0, 7.5] holds at the coarser node 7 s,
    not at 8 s; the fine node at 7.5 s between them is where the two-step refinement fails."""
    path = _variant(tmp_path, "robot_three_stage.toml", [(
        'v = ["vx", "vy"] } }', 'v = ["vx", "vy"] } }\naligned = true')])
    verdicts = _verdicts(path)
    rf = verdicts.pop("recursive-feasibility")
    assert all(v.ok for v in verdicts.values())  # type: ignore[attr-defined]
    assert rf.status == "violated" and rf.kind == "exact"  # type: ignore[attr-defined]
    ce = rf.counterexample  # type: ignore[attr-defined]
    proof = ce["families"]["proof"]
    assert proof["excess"] == pytest.approx(0.7, abs=1e-7)
    assert proof["t"] == 0.0
    assert proof["row"] == "stage 2 ('coarse'), step 9, t=7.5 s: state constraint py <= -0.4"
    # re-choosing the two fine inputs per state: from py = -0.4 at 7 s to 1 at 8 s with
    # |v| <= 1.5 passes 7.5 s at 0.25 at best, 0.65 above the window's bound
    assert max(p["per_state_proof"] for p in ce["per_state"]) == pytest.approx(0.65, abs=1e-7)
    assert "not certified" in rf.message and "VIOLATED" not in rf.message  # type: ignore[attr-defined]


@pytest.mark.slow
def test_a_coarser_bound_too_loose_for_two_fine_steps_is_rejected(tmp_path: Path) -> None:
    # the computed bound of the coarser stage (1.5) overridden by a typed one, too loose; the
    # coarse stage types its own 1.5 (so the chain carries no tightening from it that would clip
    # the coarser stage back to 1.5)
    path = _variant(tmp_path, "robot_multirate.toml", [
        ("constraints.inputs = { vx = [-3.0, 3.0], vy = [-3.0, 3.0] }",
         "constraints.inputs = { vx = [-1.5, 1.5], vy = [-1.5, 1.5] }"),
        ('scheme = { plugin = "robot-granularity", params = { obstacle_margin = 0.1 } }\n\n'
         '[[transitions]]',
         'scheme = { plugin = "robot-granularity", params = { obstacle_margin = 0.1, '
         'velocity_bound = { vx = 2.0, vy = 2.0 } } }\n\n[[transitions]]')])
    rf = _verdicts(path)["recursive-feasibility"]
    assert rf.status == "violated" and rf.kind == "exact"  # type: ignore[attr-defined]
    proof = rf.counterexample["families"]["proof"]  # type: ignore[attr-defined]
    # the coarse stage must apply the coarser velocity 2 twice, but its own bound is 1.5
    assert proof["excess"] == pytest.approx(0.5, abs=1e-7)
    assert "input constraint" in proof["row"] and "<= 1.5" in proof["row"]


def test_without_aligned_the_exact_check_says_how_to_get_it() -> None:
    rf = _verdicts(EXAMPLES / "robot_three_stage.toml")["recursive-feasibility"]
    assert rf.status == "violated"  # type: ignore[attr-defined]
    assert "aligned = true" in rf.method  # type: ignore[attr-defined]


@pytest.mark.slow
def test_check_cli_exit_codes(tmp_path: Path, mgmpc_cli) -> None:
    p = mgmpc_cli("check", "examples/robot_multirate.toml", "--examples", "3", cwd=ROOT)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "8 obligations: 7 hold, 1 not applicable (exit 0)" in p.stdout
    bad = _variant(tmp_path, "robot_multirate.toml", [("params = { dt = 1.0 } }",
                                                       "params = { dt = 0.75 } }")])
    p = mgmpc_cli("check", bad, cwd=ROOT)
    assert p.returncode == 2
    assert "integer multiple of the first stage's dt = 0.5 s, found dt = 0.75 s" in (
        p.stdout + p.stderr).replace("\n", " ")
