"""``mgmpc bench``: documented fields, sizes, ratios, horizon sweep (no timing asserts)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mgmpc.bench import RATIO_FIELDS, bench, parse_backend, with_horizon
from mgmpc.build import load
from mgmpc.cli import app
from mgmpc.errors import ConfigError

FIELDS = {"steps", "wall_median_s", "wall_p95_s", "solver_median_s", "overhead_fraction",
          "iterations_median", "success_fraction", "variables", "constraints", "equalities",
          "inequalities"}


@pytest.fixture(scope="module")
def result(examples_dir: Path) -> dict:
    return bench(examples_dir / "robot.toml", examples_dir / "robot_full.toml",
                 backends=("casadi", "qp:daqp"), repeats=1, steps=6)


def test_documented_fields(result: dict) -> None:
    assert {"multi_granularity_file", "baseline_file", "repeats", "steps", "results"} <= set(result)
    assert [r["backend"] for r in result["results"]] == ["casadi", "qp:daqp"]
    for r in result["results"]:
        for key in ("multi_granularity", "baseline"):
            assert set(r[key]) == FIELDS
            assert r[key]["steps"] == 6
            assert r[key]["success_fraction"] == 1.0
            assert 0 < r[key]["solver_median_s"] <= r[key]["wall_p95_s"]
        assert set(r["ratios"]) == set(RATIO_FIELDS)


def test_sizes_of_the_robot_pair(result: dict) -> None:
    # detailed (4 states, 2 inputs) x 5 steps + coarse (2, 2) x 15 + switch and shift inputs
    for r in result["results"]:
        mg, base = r["multi_granularity"], r["baseline"]
        assert (mg["variables"], base["variables"]) == (100, 124)
        # rows: MG = initial 4 + dynamics 20 + detailed states 5 nodes x (8 bounds + 2 x 2 finite
        # window rows) + inputs 6 x 4 + link 4 + exact shift (4 + 12 + 4) + coarse dynamics 30
        # + coarse states 16 x (4 + 2 x 2) + inputs 15 x 4 + terminal 4 = 354;
        # full = 4 + 80 + 20 x 12 + 20 x 4 + terminal 8 = 412 (window rows with h = inf dropped)
        assert (mg["constraints"], base["constraints"]) == (354, 412)
        assert mg["variables"] < base["variables"]


def test_ratios_are_quotients_of_the_reported_figures(result: dict) -> None:
    for r in result["results"]:
        for f in RATIO_FIELDS:
            assert r["ratios"][f] == pytest.approx(r["multi_granularity"][f] / r["baseline"][f])


def test_sweep_changes_only_the_last_stage(examples_dir: Path) -> None:
    mg, base = load(examples_dir / "robot.toml").spec, load(examples_dir / "robot_full.toml").spec
    assert [s.steps for s in with_horizon(mg, 50).stages] == [5, 45]
    assert [s.steps for s in with_horizon(base, 50).stages] == [50]
    with pytest.raises(ConfigError, match="kf > 5"):
        with_horizon(mg, 5)


def test_parse_backend() -> None:
    assert parse_backend("qp:osqp") == ("qp", {"solver": "osqp"})
    assert parse_backend("casadi") == ("casadi", {})
    with pytest.raises(ConfigError):
        parse_backend(":osqp")


def test_cli_writes_json_with_sweep(examples_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    res = CliRunner().invoke(app, [
        "bench", str(examples_dir / "robot.toml"), "--baseline",
        str(examples_dir / "robot_full.toml"), "--backend", "qp:osqp", "--repeats", "1",
        "--steps", "3", "--sweep", "kf=20,30", "--json", str(out)])
    assert res.exit_code == 0, res.output
    data = json.loads(out.read_text())
    assert [row["kf"] for row in data["sweep"]] == [20, 30]
    assert data["sweep"][1]["results"][0]["baseline"]["variables"] > data["results"][0][
        "baseline"]["variables"]
    assert "MG/baseline" in res.output


def test_cli_rejects_bad_sweep(examples_dir: Path) -> None:
    res = CliRunner().invoke(app, [
        "bench", str(examples_dir / "robot.toml"), "--baseline",
        str(examples_dir / "robot_full.toml"), "--sweep", "ks=3"])
    assert res.exit_code != 0
