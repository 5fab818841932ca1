"""The full-horizon scenario tree of examples/robot_scenario_full.toml: what IPOPT is handed (rows,
variable bounds), the closed loop against do-mpc's (a recorded reference, so that do-mpc is not
needed), and benchmarks/dompc_tree.py (its table without do-mpc; with do-mpc, the same OCP).
No timings are asserted."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mgmpc.build import load
from mgmpc.controller import Controller
from mgmpc.plugins.backends.casadi_nlp import CasadiBackend
from mgmpc.transcription import Transcription

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "dompc_tree.py"
REFERENCE = ROOT / "tests" / "fixtures" / "dompc_tree_reference.json"
# the tree: 1 + 3 + 9 segments; the states of every tree node after the root: 3 + 9 + 9 * 18
N_NODES = 3 + 9 + 9 * 18


@pytest.fixture(scope="module")
def bench() -> Any:
    if str(SCRIPT.parent) not in sys.path:  # the script imports robot_ipopt beside it
        sys.path.insert(0, str(SCRIPT.parent))
    return importlib.import_module(SCRIPT.stem)


@pytest.fixture(scope="module")
def built(examples_dir: Path) -> Any:
    return load(examples_dir / "robot_scenario_full.toml")


def test_tree_nlp_rows_and_bounds(built: Any) -> None:
    """IPOPT gets the initial condition and the dynamics of every tree node as equality rows and
    nothing else; every box (state, input, terminal, windows) is a variable bound."""
    be = CasadiBackend(Transcription(built.problem.graph()))
    tr = be.transcription
    assert len(tr.graph.segments) == 13
    n_w = 4 * (1 + N_NODES) + 2 * (1 + 3 + 9 * 18)  # states of all nodes, one input per node
    assert tr.nw == n_w == 1032
    assert be._nlp["g"].shape[0] == 4 + 4 * N_NODES == 700
    lbx, ubx, lbr, ubr = tr.box_bounds(*tr.bounds(0.0))
    assert np.array_equal(lbr, ubr) and not np.any(lbr)  # equality rows only
    bounded = np.isfinite(lbx) | np.isfinite(ubx)
    root_x = tr.layouts[0].X[:, 0]
    assert not bounded[root_x].any() and bounded.sum() == n_w - 4 == 1028  # all but the measurement
    assert tr.ng == 3524  # the transcription keeps every row (verification, labels, QP back end)
    # inputs in [-3, 3]; the terminal set (at rest) on every leaf's last node
    for L in tr.layouts:
        assert np.all(lbx[L.U] == -3.0) and np.all(ubx[L.U] == 3.0)
    for i in range(4, 13):
        last = tr.layouts[i].X[:, -1]
        assert np.array_equal(lbx[last], [0.0, 0.0, -1.0, 0.0])
        assert np.array_equal(ubx[last], [30.0, 0.0, 1.0, 0.0])
    # an obstacle window is a bound on py of the nodes it covers: t = 2 puts nodes 2, 3 in it
    lbx2, ubx2, _, _ = tr.box_bounds(*tr.bounds(2.0))
    py = np.concatenate([tr.layouts[i].X[2, :3] for i in range(4, 13)])  # nodes 2, 3, 4
    assert np.all(lbx2[py].reshape(9, 3)[:, :2] == 0.4)
    assert np.all(lbx2[py].reshape(9, 3)[:, 2] == -1.0)


def test_closed_loop_equals_the_dompc_reference(built: Any) -> None:
    """mgmpc's closed loop is do-mpc's (recorded by benchmarks/dompc_tree.py --write-reference),
    through both obstacle windows to the target."""
    ref = json.loads(REFERENCE.read_text())
    u_ref, x_ref = np.array(ref["u"]), np.array(ref["x"])
    ctrl = Controller(built.problem, CasadiBackend)
    f = built.problem.first_model.f
    x = np.zeros(4)
    us = []
    for k in range(u_ref.shape[0]):
        r = ctrl.step(x, ref["dt"] * k)
        assert r.outcome == "solved"
        us.append(r.u)
        x = f(x, r.u)
    assert np.max(np.abs(np.array(us) - u_ref)) <= 1e-6
    assert np.max(np.abs(x - x_ref[-1])) <= 1e-5
    assert abs(x[0] - 30.0) < 0.05


def test_last_stats_are_the_solvers(built: Any) -> None:
    be = CasadiBackend(Transcription(built.problem.graph()))
    assert be.last_stats == {}
    r = be.solve(np.zeros(4), 0.0)
    st = be.last_stats
    assert r.success and st["iter_count"] == r.iterations > 0
    assert st["t_wall_total"] == r.solve_time_s and st["t_proc_total"] > 0.0


def test_script_without_dompc_says_what_to_install(bench: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "do_mpc", None)  # import do_mpc raises ImportError
    with pytest.raises(SystemExit, match=r"needs do-mpc.*pip install -e \"\.\[compare\]\""):
        bench._do_mpc()


def test_window_bounds_and_plant(bench: Any) -> None:
    lo, hi = bench.window_bounds(np.array([0.0, 3.0, 3.5 + 1e-10, 3.6, 7.0, 8.0]))
    assert lo.tolist() == [-1.0, 0.4, 0.4, -1.0, -1.0, -1.0]
    assert hi.tolist() == [1.0, 1.0, 1.0, 1.0, -0.3, 1.0]
    assert bench.plant(np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.5, -0.5])).tolist() == \
        [2.0, 2.5, 5.0, 3.5]


def test_report_table(bench: Any) -> None:
    """The table's medians, ratios and input difference from made-up steps."""
    S = bench.Step

    def loop(wall: float, it: int, du: float) -> list[Any]:
        return [S(np.array([du, 0.0]), wall * (3 if k == 0 else 1), wall / 2, wall / 4,
                  it * (2 if k == 0 else 1), True) for k in range(3)]

    out = {"sizes": {"mgmpc": {"variables": 1}, "do-mpc": {"variables": 2}},
           "steps": {"mgmpc": [loop(0.01, 5, 1e-3)], "do-mpc": [loop(0.02, 10, 0.0)]}}
    m = bench.summary(out["steps"]["mgmpc"])
    assert m["wall"] == 0.01 and m["first_wall"] == pytest.approx(0.03)
    assert m["iter"] == 5 and m["first_iter"] == 10 and m["iter_loop"] == 20
    assert m["per_iter"] == pytest.approx(0.0005)  # process time per iteration
    assert bench.max_du(out["steps"]["mgmpc"], out["steps"]["do-mpc"]) == 1e-3
    text = bench.report(out)
    assert "max |u - u_do-mpc|: mgmpc 1.0e-03" in text
    row = next(line for line in text.splitlines() if line.strip().startswith("mgmpc ") and "|" in line)
    assert row.split()[-2:] == ["0.50", "0.50"]


def test_dompc_states_the_same_ocp(bench: Any) -> None:
    """With do-mpc installed: its NLP (tree variables for all 9 scenarios, the windows as 348
    rows) and the same closed loop as mgmpc's, interleaved."""
    pytest.importorskip("do_mpc")
    out = bench.run(repeats=1, steps=8)
    assert out["sizes"]["do-mpc"] == {"variables": 1116, "constraints": 1048, "equalities": 700,
                                      "inequalities": 348, "bounded variables": 1080}
    assert out["sizes"]["mgmpc"] == {"variables": 1032, "constraints": 700, "equalities": 700,
                                     "inequalities": 0, "bounded variables": 1028}
    assert all(r.success for lp in out["steps"]["do-mpc"] for r in lp)
    assert bench.max_du(out["steps"]["mgmpc"], out["steps"]["do-mpc"]) <= 1e-6


def test_reference_refuses_another_problem(bench: Any, examples_dir: Path) -> None:
    with pytest.raises(ValueError, match="no do-mpc controller for problem 'robot'"):
        bench.reference(load(examples_dir / "robot.toml"))


def test_bench_with_the_dompc_reference(examples_dir: Path) -> None:
    """``mgmpc bench --reference benchmarks/dompc_tree.py`` on the tree (do-mpc installed only)."""
    pytest.importorskip("do_mpc")
    from mgmpc.bench import bench as run_bench

    f = examples_dir / "robot_scenario_full.toml"
    out = run_bench(f, f, backends=("casadi",), repeats=1, steps=3, reference=SCRIPT)
    r = out["results"][0]
    assert r["reference"]["baseline"]["success_fraction"] == 1.0
    assert r["reference"]["baseline"]["variables"] == 1116
    assert r["reference"]["baseline"]["inequalities"] == 348
    assert r["reference_ratios"]["baseline"]["iterations_median"] > 0
