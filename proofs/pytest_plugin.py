"""pytest plugin of mgmpc (entry point ``pytest11: mgmpc``).

Light on purpose: this module imports only pytest and the standard library; the checker (and
CasADi with it) is imported when a test first uses it.

* ``--mgmpc-examples N``: examples per sampled obligation (default 40).
* ``--mgmpc-seed S``: seed of the sampled obligations (default 0).
* marker ``@pytest.mark.mgmpc_obligations(path, only=None)``: before the test body runs, the
  obligations (all, or those named) are checked for the problem file; a violated, unchecked or
  error one fails the test with its message and counterexample. The verdicts are available to the test through the
  ``mgmpc_verdicts`` fixture.
* fixture ``mgmpc_problem``: a factory ``mgmpc_problem(path)`` returning the loaded
  :class:`~mgmpc.build.BuiltProblem` (cached per session).

Example::

    import pytest

    @pytest.mark.mgmpc_obligations("examples/robot.toml", only=["model-consistency"])
    def test_robot_assumptions(mgmpc_verdicts):
        assert mgmpc_verdicts[0].status == "holds"
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

_VERDICTS = pytest.StashKey[list]()


def pytest_addoption(parser: pytest.Parser) -> None:
    """``--mgmpc-examples`` and ``--mgmpc-seed``."""
    group = parser.getgroup("mgmpc", "mgmpc proof obligations")
    group.addoption("--mgmpc-examples", type=int, default=None,
                    help="examples per sampled mgmpc obligation (default 40)")
    group.addoption("--mgmpc-seed", type=int, default=0,
                    help="seed of the sampled mgmpc obligations (default 0)")


def pytest_configure(config: pytest.Config) -> None:
    """Register the marker."""
    config.addinivalue_line(
        "markers", "mgmpc_obligations(path, only=None): check the proof obligations of the "
        "problem file before the test runs; a violated, unchecked or error one fails the test")


def _examples(config: pytest.Config) -> int:
    n = config.getoption("--mgmpc-examples")
    return 40 if n is None else int(n)


def _resolve(config: pytest.Config, path: str | Path) -> Path:
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        p = Path(str(config.rootpath)) / p
    return p


def _verdicts(item: pytest.Item) -> list[Any]:
    """Run (once per test) the obligations of the item's marker; cached in its stash."""
    if _VERDICTS in item.stash:
        return item.stash[_VERDICTS]
    marker = item.get_closest_marker("mgmpc_obligations")
    if marker is None or not marker.args:
        raise pytest.UsageError(
            f"{item.nodeid}: expected @pytest.mark.mgmpc_obligations(path) with the problem "
            "file path, e.g. @pytest.mark.mgmpc_obligations('examples/robot.toml')")
    from mgmpc.proofs.runner import check_file

    verdicts = check_file(_resolve(item.config, marker.args[0]),
                          only=marker.kwargs.get("only"), examples=_examples(item.config),
                          seed=int(item.config.getoption("--mgmpc-seed")))
    item.stash[_VERDICTS] = verdicts
    return verdicts


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_call(item: pytest.Item) -> None:
    """Check the obligations of a marked test before its body runs; fail unless each holds or does
    not apply."""
    if item.get_closest_marker("mgmpc_obligations") is None:
        return
    from mgmpc.errors import CheckError

    bad = [v for v in _verdicts(item) if v.status in ("violated", "error", "unchecked")]
    if bad:
        v = bad[0]
        marker = item.get_closest_marker("mgmpc_obligations")
        raise CheckError(f"{marker.args[0]}: {v.obligation} ({v.reference}) {v.status}: "  # type: ignore[union-attr]
                         f"{v.message}", v.to_dict()["counterexample"])


@pytest.fixture
def mgmpc_verdicts(request: pytest.FixtureRequest) -> list[Any]:
    """The verdicts of the test's ``mgmpc_obligations`` marker."""
    return _verdicts(request.node)


@pytest.fixture(scope="session")
def mgmpc_problem(request: pytest.FixtureRequest) -> Callable[[str | Path], Any]:
    """Factory: ``mgmpc_problem(path)`` -> the loaded BuiltProblem (cached per session)."""
    cache: dict[Path, Any] = {}

    def get(path: str | Path) -> Any:
        p = _resolve(request.config, path)
        if p not in cache:
            from mgmpc.build import load

            cache[p] = load(p)
        return cache[p]

    return get


@pytest.fixture(scope="session")
def mgmpc_examples(request: pytest.FixtureRequest) -> int:
    """The ``--mgmpc-examples`` value (40 when not given)."""
    return _examples(request.config)
