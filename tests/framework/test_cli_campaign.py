"""``mgmpc campaign``: a small run on a LocalCluster, its help, and bad options (exit 2)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from mgmpc.campaign import read_rows
from mgmpc.cli import app
from mgmpc.errors import ConfigError, UnknownPluginError

runner = CliRunner()


@pytest.fixture(scope="module")
def scheduler():
    """The address of a one-thread cluster in this process: the command's work as tasks without
    starting a worker process (worker processes: test_campaign's killed-worker test; the
    --workers LocalCluster of mgmpc.cluster: test_check_distributed's `mgmpc check --workers`)."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                       dashboard_address=":0")
    yield cluster.scheduler_address
    cluster.close()


@pytest.mark.slow
def test_campaign_runs_and_prints_the_summary(tmp_path, scheduler):
    out = tmp_path / "out"
    args = ["campaign", "robot_tube_first", "--runs", "2", "--steps", "3", "--scheduler", scheduler,
            "--disturbance", "vertices", "--out", str(out)]
    r = runner.invoke(app, args, env={"COLUMNS": "160"})
    assert r.exit_code == 0, r.output
    assert "runs (ok / stopped / error rows)" in r.stdout and "2 (2 / 0 / 0)" in r.stdout
    rows = read_rows(out / "robot_tube_first")
    assert [row["run"] for row in rows] == [0, 1] and rows[0]["disturbance"] == "vertices"
    again = runner.invoke(app, args)
    assert isinstance(again.exception, ConfigError) and "--resume" in str(again.exception)
    resumed = runner.invoke(app, [*args, "--resume", "--plot", str(tmp_path / "fig")],
                            env={"COLUMNS": "160"})
    assert resumed.exit_code == 0 and "2 (2 / 0 / 0)" in resumed.stdout
    assert (tmp_path / "fig" / "robot-tube-first_violations.png").stat().st_size > 1000


def test_help_shows_examples_and_exit_statuses():
    r = runner.invoke(app, ["campaign", "--help"], env={"COLUMNS": "140"})
    assert r.exit_code == 0 and "mgmpc campaign" in r.stdout
    tail = r.stdout[r.stdout.index("Exit status"):]
    for code in ("0", "1", "2", "130"):
        assert f" {code} " in tail


@pytest.mark.parametrize(("args", "error", "match"), [
    (["--disturbance", "gauss"], ConfigError, "uniform, vertices"),
    (["--disturbance", "scaled:0"], ConfigError, "scaled:"),
    (["--sweep", "m=1:2"], ConfigError, "NAME=a:b:n"),
    (["--sweep", "stagez[0].steps=1:2:2"], ConfigError, "did you mean 'stages'"),
])
def test_bad_options_are_errors_before_work(tmp_path, args, error, match):
    r = runner.invoke(app, ["campaign", "robot_tube_first", "--out", str(tmp_path / "o"), *args])
    assert isinstance(r.exception, error) and match in str(r.exception)


def test_unknown_file(tmp_path):
    r = runner.invoke(app, ["campaign", "no_such_example", "--out", str(tmp_path / "o")])
    assert isinstance(r.exception, UnknownPluginError)


@pytest.mark.parametrize("args", [["--runs", "0"], ["--workers", "0"], ["--seed", "-1"]])
def test_bad_numbers_are_usage_errors(tmp_path, args):
    r = runner.invoke(app, ["campaign", "robot_tube_first", "--out", str(tmp_path / "o"), *args])
    assert r.exit_code == 2
