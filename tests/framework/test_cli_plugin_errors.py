"""Broken third-party plugins as the command line reports them (issue 12, deliverable 5).

A distribution on the path (a hand-written ``dist-info`` folder, found through its entry points
like an installed one) ships a model plugin whose ``create()`` raises and one whose module does
not import. A problem file asking for either is one ``error:`` line naming the plugin and its
distribution, exit status 2, no traceback. This runs the console entry point in a fresh
interpreter: the broken distribution must not leak into this process's registry.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

_PLUGIN = '''
from pydantic import BaseModel, ConfigDict


class CrashyModel:
    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid")
        m: float = 1.0
        dt: float = 0.5

    @staticmethod
    def create(params):
        raise RuntimeError("the solver table is missing")
'''


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("crashy-site")
    (d / "crashy_plugins.py").write_text(_PLUGIN)
    info = d / "crashy_dist-0.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: crashy-dist\nVersion: 0.3\n")
    (info / "entry_points.txt").write_text(
        "[mgmpc.plugins]\nmodel.crashy-create = crashy_plugins:CrashyModel\n"
        "model.crashy-import = crashy_missing_module:Model\n")
    for plugin in ("crashy-create", "crashy-import"):
        text = (EXAMPLES / "robot.toml").read_text()
        assert 'plugin = "robot-detailed"' in text
        (d / f"{plugin}.toml").write_text(text.replace('plugin = "robot-detailed"',
                                                       f'plugin = "{plugin}"'))
    return d


def _run(site: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "MGMPC_DISABLE_PLUGIN_AUTOLOAD"}
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["COLUMNS"] = "400"  # no wrapping: a message is one line however long
    return subprocess.run([sys.executable, "-c", "from mgmpc.cli import main; main()", *args],
                          capture_output=True, text=True, timeout=300, env=env, cwd=site)


def _error_lines(p: subprocess.CompletedProcess[str]) -> list[str]:
    return [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]


def test_plugin_whose_create_raises_is_one_line_and_exit_2(site: Path) -> None:
    p = _run(site, "run", str(site / "crashy-create.toml"), "--steps", "1")
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    (line,) = _error_lines(p)
    assert [ln for ln in p.stderr.splitlines() if ln.strip()] == [line]
    assert "the model plugin 'crashy-create' (distribution 'crashy-dist' 0.3" in line
    assert "failed in create(): RuntimeError: the solver table is missing" in line
    assert "crashy-create.toml: stages[0].model.plugin:" in line  # where in the file


def test_plugin_that_failed_to_import_is_named_as_such_when_a_file_asks_for_it(site: Path) -> None:
    p = _run(site, "run", str(site / "crashy-import.toml"), "--steps", "1")
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    (line,) = _error_lines(p)
    assert [ln for ln in p.stderr.splitlines() if ln.strip()] == [line]  # no warning repeating it
    assert "the model plugin 'crashy-import' of distribution 'crashy-dist' is installed but " \
           "failed to load" in line
    assert "No module named 'crashy_missing_module'" in line
    assert "no model plugin named" not in p.stderr  # not mistaken for a misspelt name


def test_check_reports_the_same_line(site: Path) -> None:
    p = _run(site, "check", str(site / "crashy-create.toml"))
    assert p.returncode == 2, p.stderr
    (line,) = _error_lines(p)
    assert "failed in create(): RuntimeError: the solver table is missing" in line


def test_plugins_lists_the_failure_and_the_working_plugins(site: Path) -> None:
    p = _run(site, "plugins")
    assert p.returncode == 0, p.stderr
    out = " ".join(p.stdout.split())
    assert "failed to load: model plugin 'crashy-import' of 'crashy-dist': ModuleNotFoundError" \
           in out
    assert "crashy-create" in out and "crashy-dist" in out  # it imports; only create() fails
