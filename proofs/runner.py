"""Run the obligations on a problem: :func:`check_problem` and :func:`check_file`."""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mgmpc.build import BuiltProblem, load
from mgmpc.errors import CheckError, ConfigError, MgmpcError, did_you_mean
from mgmpc.proofs._common import DEFAULT_EXAMPLES, DEFAULT_SEED, CheckContext
from mgmpc.proofs.consistency import check_model_consistency, check_uniform_consistency
from mgmpc.proofs.feasibility import check_initial_feasibility, check_recursive_feasibility
from mgmpc.proofs.projection import check_constraint_projection, check_projection_surjective
from mgmpc.proofs.terminal import check_terminal_invariance
from mgmpc.proofs.tightening import check_tube_feasible
from mgmpc.proofs.verdict import Verdict

__all__ = ["Obligation", "OBLIGATIONS", "check_problem", "check_file", "obligation_names",
           "error_verdict"]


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
    Obligation("uniform-consistency", "Assumption 2.5 (uniform)",
               "from every detailed switch state, detailed inputs realise the coarse step inside "
               "X and hand over to every next coarse input", check_uniform_consistency),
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


def error_verdict(ob: Obligation, exc: BaseException, time_s: float = 0.0) -> Verdict:
    """The ``error`` verdict of an obligation whose check raised ``exc``: never a pass.

    Parameters
    ----------
    ob : Obligation
        The obligation whose check raised.
    exc : BaseException
        The exception; the innermost :func:`mgmpc.proofs._common.located` label names the
        transition or stage and the set being used.
    time_s : float
        Time spent before the exception.

    Returns
    -------
    Verdict
        Status ``error``; ``error_kind`` ``input`` for an :class:`~mgmpc.errors.MgmpcError`
        (the problem cannot be checked as given), ``internal`` otherwise; the counterexample holds
        the exception type, the place and the last frames of the traceback.
    """
    where = getattr(exc, "_mgmpc_where", "") or "the obligation's own code"
    kind = "input" if isinstance(exc, MgmpcError) and not isinstance(exc, CheckError) else "internal"
    frames = traceback.extract_tb(exc.__traceback__)[-4:]
    text = (str(exc) or repr(exc)).rstrip(". ")
    fix = ("The problem cannot be checked as given: fix the set or parameter named above (bound "
           "the set, give it the right dimension) and run the check again." if kind == "input" else
           "This is an internal error of the checker or of a plugin it calls (model, projection, "
           "scheme), not a pass. Fix the code at the last frame of the traceback in the "
           "counterexample, or report it.")
    msg = (f"{ob.name} ({ob.reference}) could not be checked: {type(exc).__name__} raised at "
           f"{where}: {text}. {fix} The other obligations still ran.")
    ce = {"obligation": ob.name, "where": where, "exception": type(exc).__name__,
          "error": text,
          "traceback": [f"{f.filename}:{f.lineno} in {f.name}" for f in frames]}
    return Verdict(ob.name, ob.reference, "none", "error", time_s, msg, ce, reason=where,
                   error_kind=kind)  # type: ignore[arg-type]


def _select(only: Sequence[str] | None) -> list[Obligation]:
    if not only:
        return list(OBLIGATIONS.values())

    out = []
    for nm in only:
        if nm not in OBLIGATIONS:
            raise ConfigError(
                f"--only {nm}: unknown obligation; {did_you_mean(nm, OBLIGATIONS)}"
                f"expected one of {', '.join(OBLIGATIONS)}."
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
        In the paper's order. An exception in one obligation's check becomes that obligation's
        ``error`` verdict (see :func:`error_verdict`); the other obligations still run.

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
        try:
            v = ob.check(ctx)
        except Exception as exc:  # one obligation's failure is its verdict; the others still run
            v = error_verdict(ob, exc)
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
