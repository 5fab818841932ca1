"""The hand-written CasADi/IPOPT controller (benchmarks/robot_ipopt.py) is the same OCP: the same
closed loop as the framework's; ``mgmpc bench --reference`` runs it interleaved (no timings)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mgmpc.bench import bench, load_reference
from mgmpc.build import load
from mgmpc.cli import app
from mgmpc.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "benchmarks" / "robot_ipopt.py"


@pytest.fixture(scope="module")
def reference():  # noqa: ANN201 - the file's own function
    return load_reference(REFERENCE)


@pytest.mark.parametrize("name", ["robot.toml", "robot_full.toml"])
def test_same_closed_loop_as_the_framework(examples_dir: Path, reference, name: str) -> None:  # noqa: ANN001
    built = load(examples_dir / name)
    ctrl, hand = built.controller("casadi"), reference(built)
    f = built.problem.first_model.f
    x, xh = np.array(built.x0, float), np.array(built.x0, float)
    du = []
    for k in range(built.spec.simulation.steps):
        r, rh = ctrl.step(x, 0.5 * k), hand.step(xh, 0.5 * k)
        assert r.outcome == "solved" and rh.success
        assert r.iterations == rh.iterations
        du.append(np.max(np.abs(r.u - rh.u)))
        x, xh = f(x, r.u), f(xh, rh.u)
    assert max(du) <= 1e-6
    assert abs(x[0] - 30.0) < 0.05  # it reaches the target


def test_sizes_of_the_hand_written_ocps(examples_dir: Path, reference) -> None:  # noqa: ANN001
    mg = reference(load(examples_dir / "robot.toml")).sizes()
    full = reference(load(examples_dir / "robot_full.toml")).sizes()
    assert (mg["variables"], mg["constraints"]) == (100, 66)
    assert (full["variables"], full["constraints"]) == (124, 84)


def test_reference_refuses_another_problem(examples_dir: Path, reference) -> None:  # noqa: ANN001
    with pytest.raises(ValueError, match="no hand-written controller"):
        reference(load(examples_dir / "robot_drag.toml"))


def test_bench_with_a_reference(examples_dir: Path) -> None:
    out = bench(examples_dir / "robot.toml", examples_dir / "robot_full.toml",
                backends=("casadi",), repeats=1, steps=4, reference=REFERENCE)
    r = out["results"][0]
    assert set(r["reference"]) == {"multi_granularity", "baseline"}
    ref_mg, ref_full = r["reference"]["multi_granularity"], r["reference"]["baseline"]
    assert ref_mg["steps"] == ref_full["steps"] == 4
    assert ref_mg["success_fraction"] == 1.0
    assert (ref_mg["constraints"], ref_full["constraints"]) == (66, 84)
    q = r["reference_ratios"]
    for key in ("multi_granularity", "baseline"):
        for f in ("wall_median_s", "solver_median_s", "iterations_median"):
            assert q[key][f] == pytest.approx(r[key][f] / r["reference"][key][f])
    # the same OCP solved the same way: the same iterations
    assert q["multi_granularity"]["iterations_median"] == 1.0
    assert q["baseline"]["iterations_median"] == 1.0


def test_bench_without_a_reference_has_no_reference_fields(examples_dir: Path) -> None:
    out = bench(examples_dir / "robot.toml", examples_dir / "robot_full.toml",
                backends=("casadi",), repeats=1, steps=2)
    assert "reference" not in out["results"][0]


def test_cli_reference_rows(examples_dir: Path) -> None:
    res = CliRunner().invoke(app, ["bench", str(examples_dir / "robot.toml"), "--baseline",
                                   str(examples_dir / "robot_full.toml"), "--backend", "casadi",
                                   "--repeats", "1", "--steps", "2", "--reference", str(REFERENCE)])
    assert res.exit_code == 0, res.output
    for label in ("MG reference", "baseline reference", "MG/reference", "baseline/reference"):
        assert label in res.output


def test_reference_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_reference(tmp_path / "nope.py")


def test_reference_without_function(tmp_path: Path) -> None:
    p = tmp_path / "empty.py"
    p.write_text("x = 1\n")
    with pytest.raises(ConfigError, match="defines no function 'reference'"):
        load_reference(p)


def test_reference_that_fails_to_import(tmp_path: Path) -> None:
    p = tmp_path / "broken.py"
    p.write_text("raise RuntimeError('boom')\n")
    with pytest.raises(ConfigError, match="importing it failed.*boom"):
        load_reference(p)
