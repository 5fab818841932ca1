"""`mgmpc run`: table, JSON and figures, in this process (the installed console script as a real
process, with its exit statuses, is exercised by the SIGINT tests of test_problem_file_safety)."""

from __future__ import annotations

import json
import subprocess
import traceback

import pytest
from typer.testing import CliRunner

from mgmpc.cli import app


@pytest.fixture(scope="module")
def run_out(tmp_path_factory, examples_dir):
    """One ``mgmpc run`` of the robot with ``--json`` and ``--plot`` for the module's tests (a
    module's fixture: ``mgmpc_cli`` of tests/conftest.py is per test)."""
    out = tmp_path_factory.mktemp("run")
    args = ["run", str(examples_dir / "robot.toml"), "--json", str(out / "r.json"), "--plot",
            str(out)]
    res = CliRunner().invoke(app, args, env={"COLUMNS": "160"})
    err = res.stderr
    if res.exc_info is not None and not isinstance(res.exception, SystemExit):
        err += "".join(traceback.format_exception(*res.exc_info))
    return subprocess.CompletedProcess(["mgmpc", *args], res.exit_code, res.stdout, err), out


@pytest.mark.slow
def test_run_prints_summary(run_out) -> None:
    r, _ = run_out
    assert r.returncode == 0, r.stderr
    for row in ("MPC steps", "target reached", "yes, at step", "closed-loop cost", "solve time median",
                "solve time p95", "solver statuses", "largest violation: py >= 0.4 for 3 s <= t <= 3.5 s"):
        assert row in r.stdout


@pytest.mark.slow
def test_run_json_fields(run_out) -> None:
    _, out = run_out
    js = json.loads((out / "r.json").read_text())
    assert {"time", "states", "inputs", "steps", "predictions", "summary"} <= set(js)
    assert len(js["steps"]) == 40 and all(s["status"] == "Solve_Succeeded" or "Acceptable" in s["status"]
                                          for s in js["steps"])
    assert js["summary"]["steps_to_target"] <= 40
    assert js["summary"]["max_violation"] <= 1e-6
    assert len(js["predictions"]) == 40 and len(js["predictions"][0]["stages"]) == 2


@pytest.mark.slow
def test_run_writes_both_figures(run_out) -> None:
    _, out = run_out
    for name in ("robot_predictions.png", "robot_closed_loop.png"):
        p = out / name
        assert p.stat().st_size > 20_000  # a real figure, not an empty canvas
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_run_reports_what_was_applied(run_out) -> None:
    r, out = run_out
    assert "applied" in r.stdout and "solved: 40" in r.stdout
    js = json.loads((out / "r.json").read_text())
    assert js["summary"]["outcomes"] == {"solved": 40}
    assert js["summary"]["rejected_answers"] == 0
    assert all(s["outcome"] == "solved" and s["rejected"] == [] and s["max_violation"] <= 1e-6
               for s in js["steps"])


def test_a_failed_first_step_is_exit_1_with_the_reason(tmp_path, examples_dir, mgmpc_cli) -> None:
    """An iteration limit is a failed run (exit 1) that names the limit, not unusable input."""
    text = (examples_dir / "robot.toml").read_text()
    assert "[backend]" in text
    text = text.replace("[backend]", '[backend]\noptions = { options = { "ipopt.max_iter" = 2 } }', 1)
    f = tmp_path / "limited.toml"
    f.write_text(text)
    r = mgmpc_cli("run", f, env={"COLUMNS": "160"})
    assert r.returncode == 1, r.stdout + r.stderr
    assert "the run stopped at its first step (SolverError)" in r.stderr
    assert "raise backend option 'ipopt.max_iter' (now 2)" in " ".join(r.stderr.split())
