"""The CLI's shared surface, in process: --version, --help with examples and exit statuses,
--backend NAME[:SOLVER] on run and check, plugins --params."""

from __future__ import annotations

from importlib.metadata import version
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mgmpc.cli import app
from mgmpc.errors import ConfigError, UnknownPluginError

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
runner = CliRunner()


def test_version() -> None:
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.stdout.strip() == f"mgmpc {version('mgmpc')}"


@pytest.mark.parametrize(("command", "codes"), [
    ("run", ["0", "1", "2", "130"]), ("check", ["0", "1", "2", "3", "4", "130"]),
    ("bench", ["0", "2"]), ("plugins", ["0", "2"]), ("campaign", ["0", "1", "2", "130"])])
def test_help_shows_examples_and_exit_statuses(command: str, codes: list[str]) -> None:
    r = runner.invoke(app, [command, "--help"], env={"COLUMNS": "140"})
    assert r.exit_code == 0
    assert "Examples" in r.stdout and f"mgmpc {command}" in r.stdout
    assert "Exit status" in r.stdout
    tail = r.stdout[r.stdout.index("Exit status"):]
    for code in codes:
        assert f" {code} " in tail, (command, code)


def test_run_takes_backend_with_solver(tmp_path) -> None:
    import json

    out = tmp_path / "r.json"
    r = runner.invoke(app, ["run", str(EXAMPLES / "robot.toml"), "--backend", "qp:daqp",
                            "--steps", "3", "--json", str(out)])
    assert r.exit_code == 0, r.stdout
    assert "(qp)" in r.stdout
    assert all(s["status"].startswith("daqp: optimal") for s in json.loads(out.read_text())["steps"])


def test_check_takes_backend_with_solver(tmp_path) -> None:
    import json

    out = tmp_path / "c.json"
    r = runner.invoke(app, ["check", str(EXAMPLES / "robot.toml"), "--backend", "qp:daqp",
                            "--only", "initial-feasibility", "--json", str(out)])
    assert r.exit_code == 0, r.stdout
    (v,) = json.loads(out.read_text())["verdicts"]
    assert v["status"] == "holds" and "daqp: optimal" in v["message"] + v["method"]


_BACKEND_ARGS = {
    "run": ["run", str(EXAMPLES / "robot.toml"), "--steps", "1"],
    "check": ["check", str(EXAMPLES / "robot.toml"), "--only", "initial-feasibility"],
    "bench": ["bench", str(EXAMPLES / "robot.toml"), "--baseline", str(EXAMPLES / "robot_full.toml"),
              "--repeats", "1", "--steps", "1"],
}


@pytest.mark.parametrize("command", sorted(_BACKEND_ARGS))
@pytest.mark.parametrize(("value", "error", "message"), [
    ("qp:nosuch", ConfigError, "options of back end 'qp"),
    (":daqp", ConfigError, "back end ':daqp' has no name; write NAME or NAME:SOLVER"),
    ("nosuch", UnknownPluginError, "no backend plugin named 'nosuch'"),
])
def test_bad_backend_is_unusable_input_before_any_work(command: str, value: str,
                                                       error: type, message: str) -> None:
    r = runner.invoke(app, [*_BACKEND_ARGS[command], "--backend", value])
    assert isinstance(r.exception, error), (r.exception, r.stdout)  # main() prints it, exit 2
    assert message in str(r.exception)
    if value == "qp:nosuch":
        assert "solver 'nosuch' is not a known solver; expected one of ['daqp', 'osqp', 'piqp']" \
            in str(r.exception)
    assert "obligation" not in r.stdout and "MPC steps" not in r.stdout  # no verdict, no run


def test_plugins_params_lists_types_and_defaults() -> None:
    r = runner.invoke(app, ["plugins", "--params", "tube"], env={"COLUMNS": "160"})
    assert r.exit_code == 0
    assert "scheme plugin 'tube': parameters" in r.stdout
    assert "alpha" in r.stdout and "0.05" in r.stdout and "required" in r.stdout
    assert "list[RowParam]" in r.stdout  # module paths stripped
    r = runner.invoke(app, ["plugins", "--params", "backend.qp"], env={"COLUMNS": "160"})
    assert "fallback" in r.stdout and "'daqp'" in r.stdout and "allow_unsafe" not in r.stdout


def test_plugins_params_unknown_name_suggests() -> None:
    r = runner.invoke(app, ["plugins", "--params", "tubee"])
    assert isinstance(r.exception, UnknownPluginError)
    assert "Did you mean 'tube'" in str(r.exception)
