"""The pytest plugin: marker, fixtures, option (with pytester, in process) and its light import
(a subprocess each: a fresh interpreter is the point)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
from proofs_helpers import BROKEN, ROOT

pytest_plugins = ["pytester"]

PLUGIN = ROOT / "proofs" / "pytest_plugin.py"


def test_plugin_module_imports_only_light_modules() -> None:
    tree = ast.parse(PLUGIN.read_text())
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    names = {(n.module if isinstance(n, ast.ImportFrom) else n.names[0].name) for n in top}
    assert names <= {"__future__", "collections.abc", "pathlib", "typing", "pytest"}, names


def test_plugin_import_does_not_import_the_checker() -> None:
    code = ("import sys, mgmpc.proofs.pytest_plugin as p; "
            "print(sorted(m for m in sys.modules if m.startswith('mgmpc.proofs.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "['mgmpc.proofs.pytest_plugin']"


def test_plugin_import_does_not_import_casadi() -> None:
    code = "import sys, mgmpc.proofs.pytest_plugin; print('casadi' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"


@pytest.mark.slow
def test_marker_passes_and_fails_with_the_counterexample(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(f"""
        import pytest

        @pytest.mark.mgmpc_obligations({str(ROOT / 'examples' / 'robot.toml')!r},
                                       only=["model-consistency", "terminal-invariance"])
        def test_good(mgmpc_verdicts):
            assert [v.status for v in mgmpc_verdicts] == ["holds", "holds"]

        @pytest.mark.mgmpc_obligations({str(BROKEN / 'loose_velocity.toml')!r},
                                       only=["model-consistency"])
        def test_bad():
            pass

        def test_factory(mgmpc_problem, mgmpc_examples):
            b = mgmpc_problem({str(ROOT / 'examples' / 'robot.toml')!r})
            assert b.problem.n_stages == 2 and mgmpc_examples == 7
    """)
    res = pytester.runpytest_inprocess("--mgmpc-examples", "7", "-p", "no:cacheprovider")
    res.assert_outcomes(passed=2, failed=1)
    res.stdout.fnmatch_lines(["*CheckError*model-consistency (Assumption 2.5) violated*"])


def test_marker_without_path_is_a_usage_error(pytester: pytest.Pytester) -> None:
    pytester.makepyfile("""
        import pytest

        @pytest.mark.mgmpc_obligations()
        def test_x():
            pass
    """)
    res = pytester.runpytest_inprocess("-p", "no:cacheprovider")
    assert res.ret != 0
    res.stdout.fnmatch_lines(["*expected @pytest.mark.mgmpc_obligations(path) with the problem file path*"])
    assert Path(PLUGIN).is_file()
