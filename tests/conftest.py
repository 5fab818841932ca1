"""Shared test configuration: hypothesis profiles (``HYPOTHESIS_PROFILE=ci`` in ``make test``), the
in-process CLI, and the examples' problems and closed loops built once per worker."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, settings

# One BLAS thread per process: `make test` runs two xdist workers on two cores, and OpenBLAS's own
# threads on top of them oversubscribe the machine (the suite took 93 s with them, 79 s without).
# Set before numpy is first imported (pytest and hypothesis, imported above and already by
# pytest's start, do not import it), here and in every subprocess a test starts.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

settings.register_profile(
    "ci", max_examples=25, derandomize=True, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", max_examples=50, deadline=None)
settings.register_profile(
    "deep", max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


@pytest.fixture(scope="session")
def examples_dir() -> Path:
    """The repository's examples/ folder."""
    return EXAMPLES


_PROBLEMS: dict[str, Any] = {}
_LOOPS: dict[tuple[str, str | None, bool], Any] = {}


def _example(name: str) -> Any:
    """``examples/<name>`` loaded once per worker (a ``BuiltProblem``)."""
    if name not in _PROBLEMS:
        from mgmpc.build import load

        _PROBLEMS[name] = load(EXAMPLES / name)
    return _PROBLEMS[name]


@pytest.fixture(scope="session")
def example_problem():  # noqa: ANN201
    """``example_problem(name)``: ``examples/<name>`` loaded once per worker, shared.

    For tests that only read the problem or build their own controllers from it; a test that
    changes the problem (its sets, its stages, its spec) loads its own.
    """
    return _example


@pytest.fixture(scope="session")
def closed_loop():  # noqa: ANN201
    """``closed_loop(name, backend=None, record_predictions=True)``: the closed loop of
    ``examples/<name>`` with the file's settings (``BuiltProblem.simulate``) on the file's back end
    or ``backend`` (``"qp:osqp"``), simulated once per worker and shared by every test that asks
    for the same one.

    The :class:`~mgmpc.simulation.Result` is shared: read it, never change it (nor its controller);
    a test that steps the controller further or edits the result simulates its own.
    """

    def get(name: str, backend: str | None = None, record_predictions: bool = True) -> Any:
        key = (name, backend, record_predictions)
        if key not in _LOOPS:
            built = _example(name)
            _LOOPS[key] = built.simulate(built.controller(backend),
                                         record_predictions=record_predictions)
        return _LOOPS[key]

    return get


class CliResult:
    """What :func:`mgmpc_cli` returns: the fields of ``subprocess.CompletedProcess`` the tests read."""

    def __init__(self, args: list[str], returncode: int, stdout: str, stderr: str) -> None:
        self.args, self.returncode, self.stdout, self.stderr = args, returncode, stdout, stderr


@pytest.fixture
def mgmpc_cli(capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch):  # noqa: ANN201
    """``run(*args, cwd=None, env=None)``: the console script's ``main()`` in this process.

    The same entry point as the ``mgmpc`` script (``mgmpc.cli:main``: exit 2 for an mgmpc error)
    without the interpreter start and the imports of a subprocess (about 1 CPU second each). The
    output is captured at the file descriptors (``capfd``), so what a C library prints (a solver's
    banner) is in ``stdout`` as it would be from a subprocess. An exception that escapes ``main``
    is exit 1 with its traceback in ``stderr``, as from the script. Tests where the process
    boundary is the point (signals, the installed script) keep a real subprocess.
    """
    import sys
    import traceback

    from mgmpc.cli import main

    def run(*args: str, cwd: str | Path | None = None, env: dict[str, str] | None = None) -> CliResult:
        capfd.readouterr()  # drop what came before
        with monkeypatch.context() as m:
            if cwd is not None:
                m.chdir(cwd)
            for k, v in (env or {}).items():
                m.setenv(k, v)
            m.setattr(sys, "argv", ["mgmpc", *map(str, args)])
            code = 0
            try:
                main()
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            except Exception:  # noqa: BLE001 - the script's uncaught exception: exit 1
                traceback.print_exc()
                code = 1
            sys.stdout.flush()
            sys.stderr.flush()
        out, err = capfd.readouterr()
        return CliResult(["mgmpc", *map(str, args)], code, out, err)

    return run
