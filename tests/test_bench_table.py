"""benchmarks/bench_table.py: the pairs it finds, a refusal row, a measured row."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bt():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("bench_table", ROOT / "benchmarks" / "bench_table.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_pairs_are_the_examples_with_a_full_baseline(bt) -> None:  # type: ignore[no-untyped-def]
    names = [n for n, _, _ in bt.pairs([])]
    assert names == ["building", "building_scenario", "building_tube", "quadrotor", "robot",
                     "robot_scenario", "vehicle"]
    (name, mg, full), = bt.pairs(["vehicle"])
    assert (mg.name, full.name) == ("vehicle.toml", "vehicle_full.toml")


def test_an_unknown_pair_names_the_known_ones(bt) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SystemExit, match=r"no pair .*\['robot_drag'\].*'vehicle'"):
        bt.pairs(["robot_drag"])


def test_a_refusing_back_end_is_a_row_with_its_reason(bt) -> None:  # type: ignore[no-untyped-def]
    _, mg, full = bt.pairs(["quadrotor"])[0]
    r = bt.bench_one(mg, full, "qp:daqp", repeats=1, steps=1)
    assert r["exit"] == 2 and r["report"] is None
    assert "needs linear models" in r["refusal"] and "planar-quadrotor" in r["refusal"]
    row = bt._row("quadrotor", r)
    assert row.startswith("| quadrotor | qp:daqp | skipped (exit 2): back end 'qp' needs linear models")


def test_a_measured_row_carries_the_ratios(bt) -> None:  # type: ignore[no-untyped-def]
    _, mg, full = bt.pairs(["robot"])[0]
    r = bt.bench_one(mg, full, "qp:daqp", repeats=1, steps=3)
    assert r["exit"] == 0 and r["refusal"] is None
    res = r["report"]["results"][0]
    assert res["backend"] == "qp:daqp" and res["multi_granularity"]["steps"] == 3
    cells = [c.strip() for c in bt._row("robot", r).split("|")[1:-1]]
    assert cells[:2] == ["robot", "qp:daqp"] and len(cells) == 10
    assert cells[4] == f"**{res['ratios']['wall_median_s']:.2f}**"
    assert cells[8] == f"{res['multi_granularity']['variables']} / {res['baseline']['variables']}"
