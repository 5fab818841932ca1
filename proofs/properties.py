"""The obligations as properties for users' own test suites.

Each ``assert_*`` function runs one obligation and raises :class:`mgmpc.errors.CheckError`
(an ``AssertionError``) carrying ``.counterexample`` — plain numbers to paste into a regression
test — when it is violated; it returns the :class:`~mgmpc.proofs.verdict.Verdict` otherwise.
``problem`` is a :class:`~mgmpc.problem.Problem`, a :class:`~mgmpc.build.BuiltProblem` or the
path of a problem file.

>>> import mgmpc
>>> from mgmpc.proofs.properties import assert_model_consistent
>>> assert_model_consistent("examples/robot.toml").status  # doctest: +SKIP
'holds'

Inside a hypothesis test, :func:`assert_shift_feasible` checks one state::

    from hypothesis import given
    from mgmpc.proofs.strategies import feasible_initial_states, times

    built = mgmpc.load("examples/robot.toml")

    @given(feasible_initial_states(built, t=times(stop=10.0)))
    def test_shift(s):
        assert_shift_feasible(built, s.x0, s.t)
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mgmpc.build import BuiltProblem, load
from mgmpc.errors import CheckError
from mgmpc.problem import Problem
from mgmpc.proofs._common import DEFAULT_EXAMPLES, DEFAULT_SEED, CheckContext
from mgmpc.proofs.feasibility import shift_outcome
from mgmpc.proofs.runner import OBLIGATIONS
from mgmpc.proofs.verdict import Verdict

__all__ = ["context", "assert_obligation", "assert_projection_surjective",
           "assert_constraint_projection", "assert_tube_feasible", "assert_model_consistent",
           "assert_terminal_invariant", "assert_initially_feasible",
           "assert_recursively_feasible", "assert_shift_feasible"]

_contexts: dict[int, tuple[Any, CheckContext]] = {}


def context(problem: Any, *, x0: Any = None, t0: float | None = None, examples: int | None = None,
            seed: int | None = None, backend: Any = None, sim_steps: int | None = None
            ) -> CheckContext:
    """A :class:`CheckContext` for a Problem, a BuiltProblem or a problem file path.

    Parameters
    ----------
    problem : Problem, BuiltProblem, str or Path
    x0 : array_like, optional
        Initial state (default: the file's; required for initial feasibility of a Problem).
    t0 : float, optional
    examples, seed : int, optional
    backend : type[Backend], optional
        Default: the file's, or ``casadi``.
    sim_steps : int, optional
        Closed-loop length (default: the file's, or 40).

    Returns
    -------
    CheckContext

    Raises
    ------
    CheckError
        If ``problem`` is none of the accepted types.
    """
    if isinstance(problem, (str, Path)):
        problem = load(problem)
    if not isinstance(problem, (BuiltProblem, Problem)):
        raise CheckError(
            f"expected problem to be a Problem, a BuiltProblem or a path, found "
            f"{type(problem).__name__}; load a file with mgmpc.load(path).", {})
    hit = _contexts.get(id(problem))  # one context (and controller) per problem object
    if hit is not None and hit[0] is problem and (backend is None or hit[1].backend is backend):
        ctx = hit[1]
    elif isinstance(problem, BuiltProblem):
        ctx = CheckContext.from_built(problem)
        ctx.backend = backend or ctx.backend
    else:
        if backend is None:
            from mgmpc.registry import registry

            backend = registry.get("backend", "casadi")
        ctx = CheckContext(problem, backend)
    _contexts[id(problem)] = (problem, ctx)
    if x0 is not None:
        ctx.x0 = np.asarray(x0, float)
    if t0 is not None:
        ctx.t0 = float(t0)
    if sim_steps is not None:
        ctx.sim_steps = int(sim_steps)
    ctx.examples = DEFAULT_EXAMPLES if examples is None else int(examples)
    ctx.seed = DEFAULT_SEED if seed is None else int(seed)
    return ctx


def assert_obligation(problem: Any, name: str, **kw: Any) -> Verdict:
    """Run obligation ``name`` and raise :class:`CheckError` when it is violated or unchecked.

    Parameters
    ----------
    problem : Problem, BuiltProblem, str or Path
    name : str
        One of :data:`mgmpc.proofs.runner.OBLIGATIONS`.
    **kw
        Passed to :func:`context`.

    Returns
    -------
    Verdict
        When it holds or is not applicable.

    Raises
    ------
    CheckError
        With ``.counterexample`` when the obligation is violated, or when it is unchecked (no
        method for it here: not a pass).
    """
    if name not in OBLIGATIONS:
        raise CheckError(f"unknown obligation '{name}'; expected one of {list(OBLIGATIONS)}.", {})
    v = OBLIGATIONS[name].check(context(problem, **kw))
    if v.status in ("violated", "unchecked"):
        raise CheckError(f"{v.obligation} ({v.reference}) {v.status}: {v.message}",
                         v.to_dict()["counterexample"])
    return v


def assert_projection_surjective(problem: Any, **kw: Any) -> Verdict:
    """Assumption 2.1 (see :func:`mgmpc.proofs.projection.check_projection_surjective`)."""
    return assert_obligation(problem, "projection-surjective", **kw)


def assert_constraint_projection(problem: Any, **kw: Any) -> Verdict:
    """Assumption 2.3 (see :func:`mgmpc.proofs.projection.check_constraint_projection`)."""
    return assert_obligation(problem, "constraint-projection", **kw)


def assert_tube_feasible(problem: Any, **kw: Any) -> Verdict:
    """Assumption 2.4 (see :func:`mgmpc.proofs.tightening.check_tube_feasible`)."""
    return assert_obligation(problem, "tube-feasible", **kw)


def assert_model_consistent(problem: Any, **kw: Any) -> Verdict:
    """Assumption 2.5 (see :func:`mgmpc.proofs.consistency.check_model_consistency`)."""
    return assert_obligation(problem, "model-consistency", **kw)


def assert_terminal_invariant(problem: Any, **kw: Any) -> Verdict:
    """(4f) (see :func:`mgmpc.proofs.terminal.check_terminal_invariance`)."""
    return assert_obligation(problem, "terminal-invariance", **kw)


def assert_initially_feasible(problem: Any, **kw: Any) -> Verdict:
    """Assumption 3.1 at ``x0`` (keyword) or the file's initial state."""
    return assert_obligation(problem, "initial-feasibility", **kw)


def assert_recursively_feasible(problem: Any, **kw: Any) -> Verdict:
    """Proposition 3.2: sampled states (``examples``, ``seed``) and the closed loop."""
    return assert_obligation(problem, "recursive-feasibility", **kw)


def assert_shift_feasible(problem: Any, x0: Any, t: float = 0.0, **kw: Any) -> None:
    """From one state: the proof's shifted candidate and the re-solve are feasible.

    Parameters
    ----------
    problem : Problem, BuiltProblem, str or Path
    x0 : array_like
        A state from which the OCP at ``t`` is feasible (e.g. from
        :func:`mgmpc.proofs.strategies.feasible_initial_states`).
    t : float
        Absolute time.
    **kw
        Passed to :func:`context`.

    Raises
    ------
    CheckError
        When the OCP at ``(x0, t)`` is infeasible, the candidate is infeasible for the next OCP
        (the failing proof step is in ``.counterexample["failing_step"]``) or the re-solve fails.
    """
    ctx = context(problem, **kw)
    out = shift_outcome(ctx.controller(), np.asarray(x0, float), float(t), tol=ctx.feas_tol)
    if not out.feasible:
        raise CheckError(f"the OCP at t={t:g} s from x0={np.round(x0, 6).tolist()} is "
                         "infeasible; draw x0 from feasible_initial_states.",
                         {"x0": np.asarray(x0, float).tolist(), "t": float(t)})
    if not out.ok:
        ce = out.counterexample()
        raise CheckError(f"Proposition 3.2 fails one step after x0={ce['x0']} at t={t:g} s: "
                         f"{ce['failing_step'] or 'the candidate violates the next OCP'}; "
                         f"next OCP re-solved: {ce['next_ocp_resolved']}", ce)
