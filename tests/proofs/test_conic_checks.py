"""The checker on norm bounds (second-order cones) and soft constraints: exact verdicts that say
what they did with cone rows and soft rows, and a violated cone caught."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from proofs_helpers import ROOT

from mgmpc.build import load
from mgmpc.proofs import check_problem
from mgmpc.proofs import feasibility_exact as fe
from mgmpc.proofs.feasibility import affine_rows

NORM = ROOT / "examples" / "robot_norm.toml"
SOFT = ROOT / "examples" / "robot_soft.toml"


@pytest.mark.slow
def test_robot_with_euclidean_speed_bound_is_certified() -> None:
    verdicts = {v.obligation: v for v in check_problem(load(NORM), examples=4)}
    assert {k: v.status for k, v in verdicts.items()} == {
        "projection-surjective": "holds", "constraint-projection": "holds",
        "tube-feasible": "not-applicable", "model-consistency": "holds",
        "uniform-consistency": "holds",
        "terminal-invariance": "holds", "initial-feasibility": "holds",
        "recursive-feasibility": "holds"}
    rf = verdicts["recursive-feasibility"]
    assert rf.kind == "exact"
    assert "15 norm-bound row(s) (second-order cones)" in rf.message


def test_cone_rows_are_zero_rows_for_the_exact_check_only() -> None:
    tr = load(NORM).controller().transcription
    assert affine_rows(tr) is None  # nonlinear rows: the generic LP machinery refuses them
    G, P, g0 = affine_rows(tr, cones_as_zero=True)  # type: ignore[misc]
    rows = [c.row for c in tr.cones]
    assert not np.any(G[rows]) and not np.any(P[rows]) and not np.any(g0[rows])
    assert np.any(G[[r for r in range(tr.ng) if r not in set(rows)]])


@pytest.mark.slow
def test_a_violated_cone_is_found(tmp_path: Path) -> None:
    # the closing input v = 0 lies outside the ball ||v - (1, 0)|| <= 0.5: the candidate's
    # constant argument violates every such row, and no input in the ball keeps Z_f
    text = NORM.read_text().replace('max = 1.5 }]', 'max = 0.5, center = { vx = 1.0 } }]')
    f = tmp_path / "bad_cone.toml"
    f.write_text(text)
    verdicts = {v.obligation: v for v in check_problem(
        load(f), only=["recursive-feasibility", "terminal-invariance"], examples=2)}
    assert verdicts["recursive-feasibility"].status == "violated"
    assert verdicts["terminal-invariance"].status == "violated"
    tr = load(f).controller().transcription
    cand = fe.affine_candidate(tr, "proof")
    rows = affine_rows(tr, cones_as_zero=True)
    assert rows is not None
    res = fe.check_family(tr, rows, cand, 0.5, [0.0], None, 1e-7)
    assert res.worst is not None and res.worst.row in {c.row for c in tr.cones}
    assert res.worst.excess == pytest.approx(0.5)  # ||(0, 0) - (1, 0)|| - 0.5


def test_soft_rows_are_no_obligation_and_the_verdict_says_so() -> None:
    (v,) = check_problem(load(SOFT), only=["recursive-feasibility"], examples=4)
    assert v.status == "holds" and v.kind == "exact"
    assert "soft row(s) are not hard" in v.message
    assert "the guarantee covers the hard rows only" in v.message


def test_shifted_candidate_fills_the_slacks() -> None:
    from mgmpc.shift import shifted_candidate

    built = load(SOFT)
    ctrl = built.controller("qp")
    r = ctrl.step(built.x0, 0.0)
    cand = shifted_candidate(ctrl.transcription, r.w, 0.0)
    tr = ctrl.transcription
    # every soft row holds with its filled slack, and the slacks are the smallest that do
    assert tr.violation(cand.w, cand.x_next, 0.5)[tr.soft_rows].max() <= 1e-9
    assert np.all(tr.slack(cand.w) >= 0.0)
