"""Campaigns on a LocalCluster: rows, seeds, resume, error rows, a killed worker, bad options."""

from __future__ import annotations

import contextlib
import json
import os
import signal

import numpy as np
import pytest

from mgmpc.campaign import (
    SCHEMA_VERSION,
    CampaignSpec,
    campaign_dir,
    finished_runs,
    parse_sweep,
    plan_runs,
    read_rows,
    row_path,
    run_campaign,
    run_task,
    set_key_path,
    summarise,
)
from mgmpc.errors import ConfigError

distributed = pytest.importorskip("distributed")

STEPS = 4
FILE = "robot_tube_first"


@pytest.fixture(scope="module")
def client():
    """Two worker threads in this process: fast to start, enough to run tasks concurrently."""
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                       dashboard_address=":0")
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def spec(**kw):
    base = {"file": FILE, "steps": STEPS, "runs": 3, "seed": 5}
    return CampaignSpec(**{**base, **kw})


def stable(row):
    return {k: v for k, v in row.items() if k not in ("wall_time_s", "worker", "solve_times_s")}


def test_seeds_depend_only_on_seed_and_index():
    a, b = plan_runs(spec(runs=3)), plan_runs(spec(runs=5))
    assert [r.seed for r in a] == [r.seed for r in b[:3]]
    assert len({r.seed for r in b}) == 5
    assert [r.seed for r in plan_runs(spec(runs=3, seed=6))] != [r.seed for r in a]
    expect = int(np.random.SeedSequence(5, spawn_key=(1,)).generate_state(1, np.uint64)[0] >> 1)
    assert a[1].seed == expect


def test_sweep_grid_and_indices():
    s = spec(runs=2, sweeps=(parse_sweep("stages[0].model.params.m=0.4:0.6:3"),
                             parse_sweep("simulation.t0=0:1:2")))
    runs = plan_runs(s)
    assert [r.run for r in runs] == list(range(12))
    assert runs[0].params == (("stages[0].model.params.m", 0.4), ("simulation.t0", 0.0))
    assert runs[-1].params == (("stages[0].model.params.m", 0.6), ("simulation.t0", 1.0))


def test_task_row_is_reproducible():
    r = plan_runs(spec())[0]
    a, b = run_task(spec(), r), run_task(spec(), r)
    assert a["status"] == "ok" and a["schema_version"] == SCHEMA_VERSION
    assert a["steps"] == STEPS and len(a["solve_times_s"]) == STEPS
    assert 0 < a["max_disturbance"] <= 0.02
    assert stable(a) == stable(b)


@pytest.mark.slow
def test_swept_mass_changes_the_loop():
    s = spec(runs=1, sweeps=(parse_sweep("stages[0].model.params.m=0.4:0.6:2"),))
    light, heavy = (run_task(s, r) for r in plan_runs(s))
    assert light["status"] == heavy["status"] == "ok"
    assert json.loads(light["params"]) == {"stages[0].model.params.m": 0.4}
    assert light["closed_loop_cost"] != heavy["closed_loop_cost"]


def test_campaign_writes_rows_and_resume_skips_finished(client, tmp_path):
    out = tmp_path / "c"
    seen = []
    run_campaign(spec(), out, client=client, on_row=seen.append)
    assert sorted(r["run"] for r in seen) == [0, 1, 2] and finished_runs(out) == {0, 1, 2}
    first = read_rows(out)
    os.unlink(row_path(out, 1))
    again = []
    run_campaign(spec(), out, client=client, resume=True, on_row=again.append)
    assert [r["run"] for r in again] == [1]
    assert [stable(r) for r in read_rows(out)] == [stable(r) for r in first]
    nothing = []
    run_campaign(spec(), out, client=client, resume=True, on_row=nothing.append)
    assert nothing == []
    s = summarise(read_rows(out))
    assert s["runs"] == 3 and s["ok"] == 3 and s["errors"] == 0 and s["runs_violating"] == 0
    assert set(s["solve_time_quantiles_s"]) == {"p50", "p95", "p99", "max"}


def test_a_failing_run_is_an_error_row(client, tmp_path):
    # m = -1 passes the file schema (plugin parameters are free there) and fails in the plugin
    s = spec(runs=1, sweeps=(parse_sweep("stages[0].model.params.m=-1:0.5:2"),))
    out = tmp_path / "e"
    run_campaign(s, out, client=client)
    rows = read_rows(out)
    assert [r["status"] for r in rows] == ["error", "ok"]
    assert rows[0]["error_type"] == "ConfigError" and "m" in rows[0]["error_message"]
    summary = summarise(rows)
    assert summary["errors"] == 1 and summary["errors_by_type"] == {"ConfigError": 1}


def test_outside_the_set_is_counted_not_raised():
    s = spec(runs=1, disturbance="scaled:1.2")
    row = run_task(s, plan_runs(s)[0])
    assert row["status"] in ("ok", "stopped")
    assert 0.02 < row["max_disturbance"] <= 0.024 + 1e-12


def test_rows_of_another_campaign_are_refused(client, tmp_path):
    out = tmp_path / "r"
    run_campaign(spec(runs=1), out, client=client)
    with pytest.raises(ConfigError, match="--resume"):
        run_campaign(spec(runs=1), out, client=client)
    with pytest.raises(ConfigError, match="seed"):
        run_campaign(spec(runs=1, seed=9), out, client=client, resume=True)


@contextlib.contextmanager
def _forked_workers():
    """Worker processes forked from a server process that imported the campaign's modules once
    (multiprocessing's forkserver), instead of each spawned interpreter importing them itself:
    the same separate processes to kill and restart, at a third of the start-up. The server is
    stopped afterwards."""
    import multiprocessing.forkserver as forkserver

    import dask
    from distributed.utils import get_mp_context

    with dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"}):
        get_mp_context().set_forkserver_preload(
            ["distributed", "mgmpc.campaign", "mgmpc.build", "mgmpc.simulation",
             "mgmpc.disturbances"])
        try:
            yield
        finally:
            stop = getattr(forkserver._forkserver, "_stop", None)  # noqa: SLF001
            if stop is not None:
                stop()


@pytest.mark.slow
def test_killed_worker_loses_and_doubles_nothing(tmp_path):
    killed = []
    out = tmp_path / "k"
    with _forked_workers():
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                           dashboard_address=":0")
        c = distributed.Client(cluster)
        try:
            pids = list(c.run(os.getpid).values())

            def kill_once(row):
                if not killed:
                    killed.append(pids[0])
                    os.kill(pids[0], signal.SIGKILL)

            run_campaign(spec(runs=6), out, client=c, on_row=kill_once)
        finally:
            c.close()
            cluster.close()
    assert killed
    rows = read_rows(out)
    assert [r["run"] for r in rows] == list(range(6))
    assert all(r["status"] == "ok" for r in rows)


# ---------------------------------------------------------------- bad options, one test each
@pytest.mark.parametrize("text", ["m", "m=1:2", "m=a:2:3", "m=1:2:0", "m=1:2:x", "=1:2:3",
                                  "m=1:inf:3"])
def test_bad_sweep_text(text):
    with pytest.raises(ConfigError, match="--sweep"):
        parse_sweep(text)


@pytest.mark.parametrize(("path", "match"), [("stages[5].steps", "no item"),
                                             ("stagez[0].steps", "did you mean 'stages'"),
                                             ("stages[0].modl.params.m", "did you mean 'model'"),
                                             ("stages.0", "not a key")])
def test_bad_sweep_path(path, match):
    data = {"stages": [{"model": {"params": {}}, "steps": 5}]}
    with pytest.raises(ConfigError, match=match):
        set_key_path(data, path, 1.0)


def test_sweep_value_invalid_for_the_file(client, tmp_path):
    s = spec(sweeps=(parse_sweep("stages[0].steps=0:0:1"),))
    with pytest.raises(ConfigError, match="stages\\[0\\].steps"):
        run_campaign(s, tmp_path / "v", client=client)


def test_too_many_runs():
    # just past the limit (1000 x 1001 = 1 001 000 > 1 000 000): a sweep of 999 999 points made
    # the same error after parsing and gridding a million values
    with pytest.raises(ConfigError, match=r"1000 runs x 1001 sweep points = 1001000 runs exceed "
                                          r"the limit of 1000000 \(MAX_CAMPAIGN_RUNS\)"):
        plan_runs(spec(runs=1000, sweeps=(parse_sweep("simulation.t0=0:1:1001"),)))


@pytest.mark.parametrize("bad", [0, -1, True, 1.5])
def test_bad_worker_count(bad, tmp_path):
    with pytest.raises(ConfigError, match="workers"):
        run_campaign(spec(), tmp_path / "w", workers=bad)


def test_campaign_dir_is_a_slug(tmp_path):
    assert campaign_dir(tmp_path, "../../etc/x y.toml") == tmp_path / "x_y"


def _never_returns(spec, run):
    raise RuntimeError(f"task {run.run} lost")


def test_a_task_that_never_returns_is_an_error_row(client, tmp_path, monkeypatch):
    import mgmpc.campaign as campaign

    monkeypatch.setattr(campaign, "run_task", _never_returns)
    out = tmp_path / "n"
    run_campaign(spec(runs=2), out, client=client)
    rows = read_rows(out)
    assert [(r["run"], r["status"], r["error_type"]) for r in rows] == [
        (0, "error", "RuntimeError"), (1, "error", "RuntimeError")]
    assert rows[1]["error_message"] == "task 1 lost"


def test_figures_of_a_sweep(tmp_path):
    from mgmpc.campaign_plots import plot_campaign

    rows = [{"status": "ok", "max_violation": v, "target_reached": v == 0.0,
             "params": json.dumps({"stages[0].model.params.m": m})}
            for v, m in [(0.0, 0.4), (1e-3, 0.4), (0.0, 0.6), (0.0, 0.6)]]
    rows.append({"status": "error", "max_violation": None, "target_reached": None, "params": "{}"})
    files = plot_campaign(rows, tmp_path, "../x")
    assert [f.name for f in files] == ["x_violations.png", "x_success_by_stages_0_model.params.m.png"]
    assert all(f.parent == tmp_path and f.stat().st_size > 1000 for f in files)


def test_far_outside_the_set_is_a_stopped_row_with_counts():
    s = spec(runs=1, steps=10, disturbance="scaled:3")
    row = run_task(s, plan_runs(s)[0])
    assert row["status"] == "stopped" and row["error_type"] == "InfeasibleError"
    assert row["infeasible_steps"] == 1 and row["stopped_at"] == row["steps"]
    assert row["steps_not_run"] == 10 - row["steps"] > 0
    assert row["max_violation"] > 1e-6  # the plant left the constraints before the stop
    summary = summarise([row])
    assert summary["stopped"] == 1 and summary["infeasible_steps"] == 1
    assert summary["runs_violating"] == 1


def test_a_scenario_tree_campaign_draws_from_its_realisations() -> None:
    """robot_scenario declares no [simulation] disturbance: the box its realisations span is the
    assumed set (|d_vx|, |d_vy| <= 0.05)."""
    from mgmpc.build import load
    from mgmpc.campaign import realisation_box

    half = realisation_box(load("robot_scenario"))
    np.testing.assert_allclose(half, [0.0, 0.05, 0.0, 0.05])
    assert realisation_box(load("robot")) is None
