"""Start-up: what the command line and ``import mgmpc`` load (issue 12, deliverable 7).

The heavy dependencies load lazily: the CLI module imports only typer, each command imports its
machinery when it runs, and ``mgmpc`` exports its names on first access. These tests check which
modules a fresh interpreter has loaded (``sys.modules``), never how long it took.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import mgmpc

ROOT = Path(__file__).resolve().parents[1]

#: The numerical stack: none of it is needed to print help.
NUMERICAL = ("numpy", "scipy", "casadi", "cdd", "highspy", "cvxpy", "matplotlib", "pydantic",
             "yaml", "dask")

# Runs mgmpc's console entry point once per argument list (a JSON list of lists) in this fresh
# interpreter and prints, per run, its exit status and the top-level packages it newly loaded.
_PROBE = """
import json, sys
from mgmpc.cli import main
out = []
for argv in json.loads(sys.argv[1]):
    before = set(sys.modules)
    sys.argv = ["mgmpc", *argv]
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code or 0
    new = sorted({m.split(".")[0] for m in set(sys.modules) - before} | {
        m for m in set(sys.modules) - before if m.startswith("scipy.")})
    out.append({"argv": argv, "exit": code, "new": new, "all": sorted(sys.modules)})
print("PROBE" + json.dumps(out))
"""


def _probe(*argvs: list[str]) -> list[dict]:
    """Run the CLI with each argument list, in order, in one fresh interpreter."""
    p = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(list(argvs))], cwd=ROOT,
                       capture_output=True, text=True, timeout=300, check=False)
    line = next((ln for ln in p.stdout.splitlines() if ln.startswith("PROBE")), None)
    assert line is not None, f"the probe printed no result; stderr:\n{p.stderr[-3000:]}"
    return json.loads(line[len("PROBE"):])


def _loaded(mods: list[str], packages: tuple[str, ...]) -> list[str]:
    return sorted({m.split(".")[0] for m in mods} & set(packages))


def test_import_mgmpc_loads_no_numerical_package() -> None:
    code = ("import json, sys, mgmpc, mgmpc.cli, mgmpc.registry, mgmpc.outputs, mgmpc.progress; "
            "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    tops = set(json.loads(p.stdout))
    assert "mgmpc" in tops
    assert sorted(tops & set(NUMERICAL)) == []


def test_help_of_every_command_loads_no_numerical_package() -> None:
    runs = _probe(["--help"], ["--version"], ["run", "--help"], ["check", "--help"],
                  ["bench", "--help"], ["plugins", "--help"], ["campaign", "--help"])
    for r in runs:
        assert r["exit"] == 0, r["argv"]
        # typer coerces a subcommand's options with pydantic: allowed there, not for `mgmpc --help`
        allowed = ("pydantic",) if r["argv"][0] not in ("--help", "--version") else ()
        heavy = [p for p in NUMERICAL if p not in allowed]
        assert _loaded(r["all"], tuple(heavy)) == [], r["argv"]
    # and the root help shows the commands, from command modules that imported nothing heavy
    assert {"mgmpc.cli.run_cmd", "mgmpc.cli.check_cmd", "mgmpc.cli.bench_cmd",
            "mgmpc.cli.plugins_cmd"} <= set(runs[0]["all"])


def test_listing_plugins_loads_no_scipy() -> None:
    (r,) = _probe(["plugins"])
    assert r["exit"] == 0
    # every built-in plugin was imported and validated ...
    assert "mgmpc.plugins.schemes.consistency" in r["all"]
    assert "mgmpc.plugins.backends.cvxpy_backend" in r["all"]
    # ... without the solvers and set algorithms they use when they run
    assert _loaded(r["all"], ("scipy", "cvxpy", "cdd", "hypothesis", "matplotlib")) == []


def test_robot_run_loads_no_scipy(tmp_path: Path) -> None:
    """Loading the robot file computes consistency sets, an invariant set and their hulls, and
    the CasADi back end solves: none of it imports scipy (about 0.3 s of start-up)."""
    out = tmp_path / "run.json"
    (r,) = _probe(["run", str(ROOT / "examples/robot.toml"), "--steps", "1", "--json", str(out)])
    assert r["exit"] == 0
    assert json.loads(out.read_text())["summary"]["steps"] == 1
    assert "mgmpc.consistency" in r["all"] and "mgmpc.invariant" in r["all"]
    assert _loaded(r["all"], ("scipy", "cvxpy", "hypothesis", "matplotlib")) == []


def test_qp_run_loads_no_cvxpy_scipy_optimize_or_hypothesis(tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    (r,) = _probe(["run", str(ROOT / "examples/building.toml"), "--steps", "1", "--json",
                   str(out)])
    assert r["exit"] == 0
    assert json.loads(out.read_text())["summary"]["steps"] == 1
    assert "mgmpc.plugins.backends.qp" in r["all"]
    mods = set(r["all"])
    assert not {"cvxpy", "scipy.optimize", "hypothesis", "matplotlib", "dask"} & mods
    assert not any(m.startswith(("cvxpy.", "scipy.optimize.", "hypothesis.")) for m in mods)


@pytest.mark.parametrize("name", sorted(mgmpc.__all__))
def test_every_public_name_is_importable(name: str) -> None:
    ns: dict = {}
    exec(f"from mgmpc import {name}", ns)  # the statement users write
    assert ns[name] is getattr(mgmpc, name)
    assert name in dir(mgmpc)


def test_unknown_public_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'Polytop'"):
        _ = mgmpc.Polytop  # type: ignore[attr-defined]
    with pytest.raises(ImportError, match="cannot import name 'nothing_here'"):
        exec("from mgmpc import nothing_here", {})
