"""``mgmpc check``: exit status 0 / 1 / 2, the table, counterexamples and JSON (the console
script's ``main`` in process, output captured at the file descriptors: see ``mgmpc_cli``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from proofs_helpers import BROKEN, ROOT


@pytest.fixture
def _run(mgmpc_cli):  # noqa: ANN001, ANN202
    return lambda *args: mgmpc_cli("check", *args, cwd=ROOT)


@pytest.mark.slow
def test_robot_exits_0_with_every_obligation(_run, tmp_path: Path) -> None:
    out = tmp_path / "v.json"
    p = _run("examples/robot.toml", "--examples", "3", "--json", str(out))
    assert p.returncode == 0, p.stdout + p.stderr
    for name in ("projection-surjective", "constraint-projection", "tube-feasible",
                 "model-consistency", "terminal-invariance", "initial-feasibility",
                 "recursive-feasibility"):
        assert name in p.stdout
    # robot-granularity tightens without a tube: Assumption 2.4 does not apply, and the summary
    # line says so instead of "7 of 7 hold"
    assert "8 obligations: 7 hold, 1 not applicable (exit 0)" in p.stdout
    assert "Running HiGHS" not in p.stdout  # highspy's banner stays out of the table
    data = json.loads(out.read_text())
    assert [v["status"] for v in data["verdicts"]] == ["holds"] * 2 + ["not-applicable"] + \
        ["holds"] * 5
    assert data["verdicts"][2]["reason"] == "no tube"
    assert [v["kind"] for v in data["verdicts"]] == ["exact"] * 8
    assert "for every feasible state and every t >= 0" in data["verdicts"][-1]["message"]
    assert data["examples"] == 3 and data["seed"] == 0


def test_robot_paper_exits_0_through_the_re_chosen_switch_input(_run) -> None:
    p = _run("examples/robot_paper.toml", "--only", "recursive-feasibility", "--examples", "2")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "re-chosen switch input" in p.stdout


def test_hidden_window_three_level_exits_1_naming_the_failing_families(_run) -> None:
    p = _run(str(BROKEN / "three_level_hidden_window.toml"), "--only", "recursive-feasibility",
             "--examples", "2")
    assert p.returncode == 1, p.stdout + p.stderr
    assert "VIOLATED" in p.stdout  # the table's result column
    assert '"per_state_proof": 0.65' in p.stdout  # the counterexample is printed below the table


def test_broken_variant_exits_1(_run) -> None:
    p = _run(str(BROKEN / "loose_velocity.toml"), "--only", "model-consistency")
    assert p.returncode == 1
    assert '"v_next"' in p.stdout


def test_unusable_input_exits_2(_run, tmp_path: Path) -> None:
    p = _run(str(tmp_path / "missing.toml"))
    assert p.returncode == 2 and "no such problem file" in p.stderr
    p = _run("examples/robot.toml", "--only", "model-consistancy")
    assert p.returncode == 2 and "did you mean 'model-consistency'" in p.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "examples" / "robot.toml").read_text().replace("steps = 5", "stepz = 5"))
    p = _run(str(bad))
    assert p.returncode == 2 and "stepz" in p.stderr
    p = _run("examples/robot.toml", "--examples", "0")
    assert p.returncode == 2
