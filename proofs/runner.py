"""Run the obligations on a problem: :func:`check_problem` and :func:`check_file`."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mgmpc.build import BuiltProblem, load
from mgmpc.errors import ConfigError
from mgmpc.proofs._common import DEFAULT_EXAMPLES, DEFAULT_SEED, CheckContext
from mgmpc.proofs.consistency import check_model_consistency
from mgmpc.proofs.feasibility import check_initial_feasibility, check_recursive_feasibility
from mgmpc.proofs.projection import check_constraint_projection, check_projection_surjective
from mgmpc.proofs.terminal import check_terminal_invariance
from mgmpc.proofs.tightening import check_tube_feasible
from mgmpc.proofs.verdict import Verdict

__all__ = ["Obligation", "OBLIGATIONS", "check_problem", "check_file", "obligation_names"]


@dataclass(frozen=True)
class Obligation:
    """One statement of the paper and the function that checks it."""

    name: str
    reference: str
    statement: str
    check: Callable[[CheckContext], Verdict]


OBLIGATIONS: dict[str, Obligation] = {o.name: o for o in [
    Obligation("projection-surjective", "Assumption 2.1",
               "every (z, v) in Z x V has some (x, u) in X x U with Proj(x, u) = (z, v)",
               check_projection_surjective),
    Obligation("constraint-projection", "Assumption 2.3",
               "the coarse sets equal (or, once tightened, lie inside) Proj(X, U)",
               check_constraint_projection),
    Obligation("tube-feasible", "Assumption 2.4",
               "the tube is invariant under D; tightened sets plus tube lie inside the originals",
               check_tube_feasible),
    Obligation("model-consistency", "Assumption 2.5",
               "nominal coarse pairs are realised by detailed pairs whose successor stays in X",
               check_model_consistency),
    Obligation("terminal-invariance", "(4f)",
               "Z_f is control invariant for the last stage inside its tightened sets",
               check_terminal_invariance),
    Obligation("initial-feasibility", "Assumption 3.1",
               "the OCP is feasible at the initial state", check_initial_feasibility),
    Obligation("recursive-feasibility", "Proposition 3.2",
               "the shifted candidate of the proof is feasible for the next OCP, and the OCP "
               "never becomes infeasible along closed loops", check_recursive_feasibility),
]}


def obligation_names() -> list[str]:
    """The obligation names in the paper's order."""
    return list(OBLIGATIONS)


def _select(only: Sequence[str] | None) -> list[Obligation]:
    if not only:
        return list(OBLIGATIONS.values())
    import difflib

    out = []
    for nm in only:
        if nm not in OBLIGATIONS:
            close = difflib.get_close_matches(nm, list(OBLIGATIONS), n=1, cutoff=0.4)
            raise ConfigError(
                f"--only {nm}: unknown obligation; "
                + (f"did you mean '{close[0]}'? " if close else "")
                + f"expected one of {', '.join(OBLIGATIONS)}."
            )
        out.append(OBLIGATIONS[nm])
    return out


def check_problem(built: BuiltProblem | CheckContext, *, only: Sequence[str] | None = None,
                  examples: int = DEFAULT_EXAMPLES, seed: int = DEFAULT_SEED,
                  progress: Callable[[str, int, int], None] | None = None,
                  on_verdict: Callable[[Verdict], None] | None = None) -> list[Verdict]:
    """Run the obligations (all, or those named in ``only``) on a built problem.

    Parameters
    ----------
    built : BuiltProblem or CheckContext
        What :func:`mgmpc.build.load` returned, or a ready context (for a hand-built Problem).
    only : sequence of str, optional
        Obligation names (see :data:`OBLIGATIONS`).
    examples : int
        Sampled examples per sampled obligation (>= 1).
    seed : int
        Seed of the sampled obligations.
    progress : callable, optional
        ``progress(obligation, done, total)`` while sampling.
    on_verdict : callable, optional
        Called with each verdict as soon as it is known.

    Returns
    -------
    list of Verdict
        In the paper's order.

    Raises
    ------
    ConfigError
        For an unknown obligation name or ``examples < 1``.

    Examples
    --------
    >>> import mgmpc
    >>> from mgmpc.proofs import check_problem
    >>> vs = check_problem(mgmpc.load("examples/robot.toml"),
    ...                    only=["projection-surjective"])  # doctest: +SKIP
    >>> [v.status for v in vs]  # doctest: +SKIP
    ['holds']
    """
    if isinstance(examples, bool) or not isinstance(examples, int) or examples < 1:
        raise ConfigError(f"examples: expected an integer >= 1, found {examples!r}; pass e.g. "
                          f"--examples {DEFAULT_EXAMPLES}.")
    chosen = _select(only)
    if isinstance(built, CheckContext):
        ctx = built
        ctx.examples, ctx.seed, ctx.progress = examples, seed, progress
    else:
        ctx = CheckContext.from_built(built, examples=examples, seed=seed, progress=progress)
    out = []
    for ob in chosen:
        t0 = time.perf_counter()
        v = ob.check(ctx)
        v.time_s = time.perf_counter() - t0
        out.append(v)
        if on_verdict is not None:
            on_verdict(v)
    return out


def check_file(path: str | Path, **kw: Any) -> list[Verdict]:
    """Load a problem file and run :func:`check_problem` on it.

    Parameters
    ----------
    path : str or Path
        A ``.toml`` / ``.yaml`` problem file.
    **kw
        Passed to :func:`check_problem`.

    Returns
    -------
    list of Verdict
    """
    return check_problem(load(path), **kw)
