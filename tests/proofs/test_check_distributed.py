"""``mgmpc check --scheduler / --workers``: obligations as dask tasks, the verdicts of a local run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mgmpc.build import load
from mgmpc.proofs.distributed import check_file_distributed
from mgmpc.proofs.runner import check_problem

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
ONLY = ["projection-surjective", "model-consistency", "terminal-invariance",
        "initial-feasibility", "recursive-feasibility"]


@pytest.fixture(scope="module")
def client():  # noqa: ANN201
    """One worker process for the module's tests (the tasks still leave this process, pickled
    both ways; a second worker would only import mgmpc once more), one cluster for all of them."""
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                       dashboard_address=":0")
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


def _essentials(v) -> dict:  # noqa: ANN001
    d = v.to_dict()
    d.pop("time_s", None)
    return d


@pytest.mark.slow
def test_distributed_verdicts_equal_local_ones(client, monkeypatch, robot) -> None:  # noqa: ANN001
    """Obligations as tasks, and recursive feasibility's exact LPs spread over the patterns in
    chunks (merged into what one loop gives): every verdict equals the local one (computed on
    the session's robot.toml, whose exact LPs other tests may have solved already: the answers
    are the same, see test_checker_reuse.py; the workers load the file anew)."""
    import mgmpc.proofs.feasibility_exact as fe

    f = EXAMPLES / "robot.toml"
    local = check_problem(robot, only=ONLY, examples=3, seed=5)
    merged: list[int] = []
    real_merge = fe.merge_results
    monkeypatch.setattr(fe, "merge_results", lambda parts: (merged.append(len(parts)),
                                                            real_merge(parts))[1])
    seen: list[str] = []
    dist = check_file_distributed(f, only=ONLY, examples=3, seed=5, client=client,
                                  on_verdict=lambda v: seen.append(v.obligation))
    assert merged and all(n >= 2 for n in merged)  # the patterns went out in chunks
    assert [v.obligation for v in dist] == ONLY and sorted(seen) == sorted(ONLY)
    for a, b in zip(local, dist, strict=True):
        assert _essentials(a) == _essentials(b), a.obligation
    assert {v.status for v in dist} == {"holds"}


def test_a_task_that_fails_is_an_error_verdict(client, monkeypatch) -> None:  # noqa: ANN001
    from mgmpc.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown obligation"):  # before any task
        check_file_distributed(EXAMPLES / "robot.toml", only=["no-such"], client=client)
    (v,) = check_file_distributed(EXAMPLES / "robot.toml", only=["terminal-invariance"],
                                  backend="nonexistent", client=client)
    assert v.status == "error" and "nonexistent" in v.message


@pytest.mark.slow
def test_cli_check_on_a_cluster(client, tmp_path) -> None:  # noqa: ANN001
    """``--scheduler``: the module's cluster (the LocalCluster of ``--workers`` is the same
    :func:`mgmpc.cluster.dask_client` that ``mgmpc campaign --workers 1`` starts in
    tests/framework/test_cli_campaign.py)."""
    from typer.testing import CliRunner

    from mgmpc.cli import app

    out = tmp_path / "c.json"
    r = CliRunner().invoke(app, ["check", str(EXAMPLES / "robot.toml"), "--only",
                                 "terminal-invariance", "--scheduler", client.scheduler.address,
                                 "--json", str(out)])
    assert r.exit_code == 0, r.stdout
    (v,) = json.loads(out.read_text())["verdicts"]
    assert v["obligation"] == "terminal-invariance" and v["status"] == "holds"


def test_cli_workers_reach_the_distributed_check(monkeypatch, tmp_path) -> None:  # noqa: ANN001
    """``--workers N``: the obligations go to :func:`check_file_distributed` with N workers and
    no scheduler (which starts the LocalCluster); its verdicts make the table and the exit."""
    from typer.testing import CliRunner

    import mgmpc.proofs.distributed as dist
    from mgmpc.cli import app

    calls: list[dict] = []

    def fake(path, **kw):  # noqa: ANN001, ANN003, ANN202
        calls.append({"path": str(path), **kw})
        (v,) = check_problem(load(path), only=kw["only"])
        kw["on_verdict"](v)
        return [v]

    monkeypatch.setattr(dist, "check_file_distributed", fake)
    out = tmp_path / "c.json"
    r = CliRunner().invoke(app, ["check", str(EXAMPLES / "robot.toml"), "--only",
                                 "terminal-invariance", "--workers", "3", "--json", str(out)])
    assert r.exit_code == 0, r.stdout
    (c,) = calls
    assert c["workers"] == 3 and c["scheduler"] is None and c["only"] == ["terminal-invariance"]
    assert Path(c["path"]) == (EXAMPLES / "robot.toml").resolve()
    (v,) = json.loads(out.read_text())["verdicts"]
    assert v["obligation"] == "terminal-invariance" and v["status"] == "holds"


@pytest.mark.slow
@pytest.mark.parametrize("file", ["robot.toml", "robot_paper.toml"])
def test_chunks_of_patterns_merge_into_the_single_loop(file: str, request) -> None:  # noqa: ANN001
    """robot_paper's 'proof' family fails: the worst case and the kept violations must come out
    of the merge exactly as from one loop (the session's problems: each pattern's LPs are
    solved once per problem, and a chunk's are those of the single loop)."""
    import numpy as np

    from mgmpc.proofs import feasibility_exact as fe
    from mgmpc.proofs._common import CheckContext
    from mgmpc.proofs.feasibility import family_check

    ctx = CheckContext.from_built(request.getfixturevalue(file.removesuffix(".toml")))
    times = fe.pattern_times(ctx.controller().transcription, ctx.problem.dt, start=0.0)
    whole = family_check(ctx, "proof", times)
    parts = [family_check(ctx, "proof", list(ch)) for ch in np.array_split(times, 3)]
    merged = fe.merge_results(parts)
    assert merged.lps == whole.lps and merged.rows_implied == whole.rows_implied
    assert merged.times == whole.times and merged.empty == whole.empty
    key = lambda r: (r.row, r.side, r.t, r.excess)  # noqa: E731
    assert key(merged.worst) == key(whole.worst)
    assert [key(r) for r in merged.violations] == [key(r) for r in whole.violations]
    assert merged.holds(1e-7) == whole.holds(1e-7) == (file == "robot.toml")
