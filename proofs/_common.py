"""Shared machinery of the obligations: the check context, timed verdicts, LPs and
representative times."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from mgmpc.backend import Backend, SolveResult
from mgmpc.build import BuiltProblem
from mgmpc.controller import Controller
from mgmpc.errors import CheckError, SetError
from mgmpc.graph import PredictionGraph, Segment
from mgmpc.lp import feasibility_lp as feasibility_lp  # the one residual LP (re-exported)
from mgmpc.lp import solve_lp
from mgmpc.memo import Memo
from mgmpc.model import Model
from mgmpc.problem import Problem
from mgmpc.proofs.verdict import Status, Verdict
from mgmpc.sets import Polytope, TimeVaryingSet
from mgmpc.sets.polytope import product as product  # the one Cartesian product (re-exported)
from mgmpc.tolerances import TOLERANCES, Tolerances

__all__ = ["CheckContext", "ObligationRun", "Link", "links", "chain_links", "feasibility_lp",
           "argmax", "product", "signature_times", "finite_rows", "located", "link_sets",
           "Tolerances",
           "TOLERANCES", "DEFAULT_EXAMPLES", "DEFAULT_SEED", "TOL",
           "shared_controller", "cold_solve"]

#: Default number of sampled examples per sampled obligation.
DEFAULT_EXAMPLES = 40
#: Default seed of the sampled obligations.
DEFAULT_SEED = 0


# the checker's tolerances are the project's one table (mgmpc.tolerances)
#: Residual below which an LP certificate counts as exact (``TOLERANCES.lp``).
TOL = TOLERANCES.lp


class _Falsified(Exception):  # noqa: N818 (private signal, not an error)
    """Private: carries a counterexample out of a hypothesis test function of a sampled check.

    Only this type is caught around ``@given`` functions; any other exception (an
    ``AssertionError`` in a model, a :class:`~mgmpc.errors.CheckError`) propagates and becomes
    the obligation's ``error`` verdict, never a pass.
    """


def _unbounded(sets: dict[str, Any]) -> list[str]:
    """The names of the sets in ``sets`` that are unbounded (a time-varying set: its base)."""
    out = []
    for name, S in sets.items():
        P = S.base if isinstance(S, TimeVaryingSet) else S
        try:
            if isinstance(P, Polytope) and not P.is_bounded():
                out.append(name)
        except Exception:  # noqa: S112 (a set that cannot even be tested is named elsewhere)
            continue
    return out


@contextmanager
def located(where: str, sets: dict[str, Any] | None = None) -> Iterator[None]:
    """Label the exceptions raised inside with ``where`` (the innermost label wins).

    The runner names that place (obligation, transition or stage, set) in the ``error`` verdict
    of an unexpected exception.

    Parameters
    ----------
    where : str
        E.g. ``"transition 1: vertices of Z x V (stage 2's state and input sets)"``.
    sets : dict, optional
        Named sets used there (``{"stage 2 ('coarse') input set V": V}``); on an exception the
        unbounded ones are named in the label.

    Yields
    ------
    None
    """
    try:
        yield
    except _Falsified:
        raise
    except Exception as exc:
        if not hasattr(exc, "_mgmpc_where"):
            bad = _unbounded(sets or {})
            exc._mgmpc_where = where + (  # type: ignore[attr-defined]
                f" [unbounded: {', '.join(bad)}]" if bad else "")
        raise


def link_sets(lk: Link) -> dict[str, Any]:
    """The named state and input sets of a transition's two stages (for :func:`located`)."""
    out: dict[str, Any] = {}
    for seg, (xs, us) in ((lk.parent, ("X", "U")), (lk.child, ("Z", "V"))):
        nm = f"stage {seg.stage + 1} ('{seg.label}')"
        out[f"{nm} state set {xs}"] = seg.state_set
        out[f"{nm} input set {us}"] = seg.input_set
        if seg.tightening is not None:
            out[f"{nm} declared state set {xs}"] = seg.tightening.state_set
            out[f"{nm} declared input set {us}"] = seg.tightening.input_set
    return out

Progress = Callable[[str, int, int], None]


@dataclass
class CheckContext:
    """Everything an obligation needs: the problem, how to solve it, how much to sample.

    Parameters
    ----------
    problem : Problem
        The N-stage OCP.
    backend : type[Backend]
        Back end for the sampled obligations (the problem file's).
    backend_options : dict
        Its options.
    x0 : numpy.ndarray
        The initial state of Assumption 3.1.
    t0 : float
        Initial absolute time.
    sim_steps : int
        Closed-loop length (the simulation of the file).
    examples : int
        Number of sampled examples.
    seed : int
        Seed of the sampled obligations.
    progress : callable, optional
        ``progress(obligation, done, total)`` while sampling.
    disturbance : callable, optional
        The file's plant disturbance ``d(k, x)`` (added to the plant's successor in the closed
        loop).
    disturbance_set : Polytope, optional
        The set the file's plant disturbance is drawn from (``[simulation].disturbance``: a box),
        compared with the first stage's ``D`` by ``tube-feasible``.
    tol : Tolerances
        The tolerance table (feasibility, equality, LP) of every obligation.
    allow_unsafe : bool
        Let the back end accept options outside its allow-list (``load(..., allow_unsafe=True)``).
    """

    problem: Problem
    backend: type[Backend]
    backend_options: dict[str, Any] = field(default_factory=dict)
    x0: np.ndarray | None = None
    t0: float = 0.0
    sim_steps: int = 40
    examples: int = DEFAULT_EXAMPLES
    seed: int = DEFAULT_SEED
    progress: Progress | None = None
    disturbance: Callable[[int, np.ndarray], np.ndarray] | None = None
    disturbance_set: Polytope | None = None
    tol: Tolerances = TOLERANCES
    allow_unsafe: bool = False
    #: ``pattern_map(family, times) -> ExactResult``: where the exact recursive-feasibility LPs
    #: run (None: here; :mod:`mgmpc.proofs.distributed` spreads them over a cluster)
    pattern_map: Callable[[str, list[float]], Any] | None = None
    _controller: Controller | None = field(default=None, repr=False)

    @classmethod
    def from_built(cls, built: BuiltProblem, **kw: Any) -> CheckContext:
        """A context from a loaded problem file.

        Parameters
        ----------
        built : BuiltProblem
            What :func:`mgmpc.build.load` returned.
        **kw
            Overrides of the fields (``examples``, ``seed``, ``progress``).

        Returns
        -------
        CheckContext
        """
        sim = built.spec.simulation
        return cls(problem=built.problem, backend=built.backend,
                   backend_options=dict(built.backend_options), x0=np.asarray(built.x0, float),
                   t0=float(sim.t0), sim_steps=int(sim.steps), disturbance=built.disturbance(),
                   disturbance_set=_disturbance_box(built), allow_unsafe=built.allow_unsafe,
                   **kw)

    @property
    def feas_tol(self) -> float:
        """The feasibility tolerance of the table (``tol.feasibility``)."""
        return self.tol.feasibility

    @property
    def graph(self) -> PredictionGraph:
        """The prediction graph (schemes applied)."""
        return self.problem.graph()

    def controller(self, fresh: bool = False) -> Controller:
        """The controller on the context's back end, built once per problem (its OCPs
        transcribed once, :func:`shared_controller`).

        Parameters
        ----------
        fresh : bool
            Reset it first (:meth:`~mgmpc.controller.Controller.reset`): it then behaves exactly
            as a freshly built controller, without building one.
        """
        if self._controller is None:  # the problem's (shared by its checks), reset: as new
            self._controller = shared_controller(self.problem, self.backend, self.backend_options,
                                                 self.feas_tol, self.allow_unsafe)
            self._controller.reset()
        elif fresh:
            self._controller.reset()
        return self._controller

    def sim_times(self) -> np.ndarray:
        """Absolute times of the closed loop's OCPs, ``t0 + k dt`` for ``k = 0..steps``."""
        return self.t0 + self.problem.dt * np.arange(self.sim_steps + 1)

    def last_window_time(self) -> float:
        """The latest finite end (or, for a window without end, start) of any time window of any
        stage's state set (declared or tightened); ``t0`` without windows."""
        last = self.t0
        for seg in self.graph.segments:
            declared = None if seg.tightening is None else seg.tightening.state_set
            for S in (seg.state_set, declared):
                for w in getattr(S, "windows", ()):
                    end = float(w.t_end) if np.isfinite(w.t_end) else float(w.t_start)
                    if np.isfinite(end):
                        last = max(last, end)
        return last

    def ocp_times(self) -> np.ndarray:
        """Absolute times ``t0 + k dt`` of every OCP whose window pattern can differ: every
        ``k >= 0`` up to the closed loop's end or one step after the last window ends, whichever
        is later. After that every node of every OCP lies past every window, so the patterns
        found here are all the patterns of all times ``t0 + k dt``, ``k >= 0``."""
        dt = self.problem.dt
        k_windows = int(np.ceil((self.last_window_time() - self.t0) / dt)) + 2
        return self.t0 + dt * np.arange(max(self.sim_steps, k_windows) + 1)

    def node_times(self) -> np.ndarray:
        """Every absolute time a prediction node can take at the OCP times of :meth:`ocp_times`.

        ``t0 + k dt + j dt`` for the OCP times ``k`` and the nodes ``j`` of the horizon: the
        candidates from which :func:`signature_times` picks one time per window pattern.
        """
        dt = self.problem.dt
        horizon = self.graph.horizon_steps * dt
        return np.concatenate([self.ocp_times() + s for s in np.arange(0.0, horizon + dt + 1e-9,
                                                                       dt)])

    def segment_times(self, seg: Segment, extra: float = 0.0) -> np.ndarray:
        """Absolute times the nodes of ``seg`` take at the OCP times of :meth:`ocp_times` (plus
        ``extra``): every window pattern those nodes can meet for ``t >= t0``."""
        t = self.ocp_times()[:, None] + seg.node_times()[None, :]
        return np.concatenate([t.ravel(), t.ravel() + extra]) if extra else t.ravel()

    def tick(self, name: str, done: int, total: int) -> None:
        """Report progress (no-op without a callback)."""
        if self.progress is not None:
            self.progress(name, done, total)


def shared_controller(problem: Problem, backend: type[Backend], options: dict[str, Any],
                      tol: float, allow_unsafe: bool = False, role: str = "check") -> Controller:
    """The controller of ``problem`` on a back end, built once (kept in ``problem.derived()``).

    Callers that need the behaviour of a new controller call its ``reset()``. Callers whose
    solves must not change each other's warm starts use different ``role`` names.

    Parameters
    ----------
    problem : Problem
        The OCP.
    backend : type[Backend]
        The back end.
    options : dict
        Its options.
    tol : float
        The feasibility tolerance.
    allow_unsafe : bool
        As :class:`~mgmpc.controller.Controller`.
    role : str
        Which user: one controller per role.

    Returns
    -------
    Controller
    """
    entries = problem.derived().setdefault("controllers", [])
    for be, opts, tl, unsafe, rl, ctrl in entries:
        if be is backend and tl == tol and unsafe == allow_unsafe and rl == role \
                and _same_options(opts, options):
            return ctrl  # type: ignore[no-any-return]
    ctrl = Controller(problem, backend, options, tol, allow_unsafe=allow_unsafe)
    entries.append((backend, dict(options), tol, allow_unsafe, role, ctrl))
    return ctrl


def cold_solve(ctrl: Controller, x0: np.ndarray, t: float) -> SolveResult:
    """``ctrl.backend_at(t).solve(x0, t)``: the OCP at ``(x0, t)`` solved cold.

    On a stateless back end (:attr:`~mgmpc.backend.Backend.stateless`) the result is shared by
    the problem's controllers of :func:`shared_controller` on the same back end and options
    (whatever their role): they solve the same NLP, so the second solve at the same ``(x0, t)``
    would return the same answer (the sampled recursive-feasibility check solves the state that
    the feasibility filter has just solved).

    Parameters
    ----------
    ctrl : Controller
        The controller whose back end (of the phase of ``t``) solves.
    x0 : numpy.ndarray
        State.
    t : float
        Absolute time.

    Returns
    -------
    SolveResult
        Its own copy of the decision vector.
    """
    x0, t = np.asarray(x0, float), float(t)
    be = ctrl.backend_at(t)
    memo = _cold_solves(ctrl) if be.stateless else None
    if memo is None:
        return be.solve(x0, t)
    key = (ctrl.phase_at(t), x0.tobytes(), t)
    res = memo.get(key)
    if res is None:
        res = memo.put(key, be.solve(x0, t))
    return replace(res, w=np.array(res.w, float))


def _cold_solves(ctrl: Controller) -> Memo[SolveResult] | None:
    """The cold solves of the controllers equal to ``ctrl`` (one dict per back end, options and
    ``allow_unsafe``, kept in ``problem.derived()``), or None when ``ctrl`` is not one of
    :func:`shared_controller`'s."""
    derived = ctrl.problem.derived()
    found = [(be, opts, unsafe) for be, opts, _, unsafe, _, c in derived.get("controllers", [])
             if c is ctrl]
    if not found:
        return None
    be, opts, unsafe = found[0]
    groups = derived.setdefault("cold solves", [])
    for be2, opts2, unsafe2, kept in groups:
        if be2 is be and unsafe2 == unsafe and _same_options(opts2, opts):
            return kept  # type: ignore[no-any-return]
    memo: Memo[SolveResult] = Memo(64)  # the repeat comes right after the first solve
    groups.append((be, dict(opts), unsafe, memo))
    return memo


def _same_options(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """``a == b`` for back-end options (False when the comparison is ambiguous, e.g. arrays)."""
    try:
        return bool(a == b)
    except (ValueError, TypeError):
        return False


def _disturbance_box(built: BuiltProblem) -> Polytope | None:
    """The box ``[-half, half]`` of the file's ``[simulation].disturbance``, or None."""
    from mgmpc.sets import Box

    d = built.spec.simulation.disturbance
    if d is None:
        return None
    names = built.problem.first_model.states
    half = np.array([float(d.states.get(n, 0.0)) for n in names])
    return Box(-half, half)


class ObligationRun:
    """One run of an obligation's check: its name, its reference in the paper and when it started.

    Made first thing in a ``check_*`` function; every verdict of the check comes from it, with
    the wall-clock time since then.

    Parameters
    ----------
    name : str
        The obligation (``projection-surjective``, ...).
    reference : str
        Where the paper states it (``Assumption 2.1``, ...).
    """

    def __init__(self, name: str, reference: str) -> None:
        self.name = name
        self.reference = reference
        self.t0 = time.perf_counter()
        #: what a sampled check's search ran and found (mgmpc.proofs.falsify), copied into every
        #: verdict of the run (``Verdict.search``)
        self.search: dict[str, Any] = {}

    def _verdict(self, method: str, status: Status, message: str,
                 counterexample: dict[str, Any] | None = None) -> Verdict:
        return Verdict(self.name, self.reference, method, status, time.perf_counter() - self.t0,
                       message, {} if counterexample is None else counterexample,
                       search=dict(self.search))

    def holds(self, method: str, message: str) -> Verdict:
        """The obligation holds."""
        return self._verdict(method, "holds", message)

    def violated(self, method: str, message: str, counterexample: dict[str, Any]) -> Verdict:
        """The obligation is violated, with plain numbers in ``counterexample``."""
        return self._verdict(method, "violated", message, counterexample)

    def not_applicable(self, reason: str, message: str,
                       method: str = "exact: nothing to check") -> Verdict:
        """The obligation does not apply: there is nothing to check (``reason``: "no tube", ...)."""
        v = self._verdict(method, "not-applicable", message)
        v.reason = reason
        return v

    def unchecked(self, reason: str, message: str) -> Verdict:
        """There is something to check but no method for it here; never counts as a pass."""
        v = self._verdict("none", "unchecked", message)
        v.reason = reason
        return v


@dataclass(frozen=True)
class Link:
    """One transition of the chain as the optimiser sees it: parent segment -> child segment."""

    index: int  # 1-based transition number
    parent: Segment
    child: Segment


def links(graph: PredictionGraph) -> list[Link]:
    """The ``project`` links along the first root-to-leaf path, finest first."""
    out: list[Link] = []
    segs = graph.segments
    for i in graph.path_to_leaf():
        s = segs[i]
        if s.link == "project" and s.parent is not None:
            out.append(Link(len(out) + 1, segs[s.parent], s))
    return out


def chain_links(ctx: CheckContext, run: ObligationRun, single_stage: str,
                not_checkable: Callable[[Link], str | None]) -> tuple[list[Link], Verdict | None]:
    """The links of the chain, or the not-applicable verdict of an exact check on them.

    Parameters
    ----------
    ctx : CheckContext
    run : ObligationRun
        The obligation asking.
    single_stage : str
        The message when there is no link (a single stage).
    not_checkable : callable
        ``not_checkable(link)``: why the exact check cannot treat that link (a nonlinear model or
        projection), or None when it can. The first link with a reason ends the check.

    Returns
    -------
    links : list of Link
        Empty when the verdict is given.
    verdict : Verdict or None
        Not-applicable (reason "no transition") without links, unchecked for a link it cannot
        check, or None when every link can be checked.
    """
    lks = links(ctx.graph)
    if not lks:
        return [], run.not_applicable("no transition", single_stage)
    for lk in lks:
        why = not_checkable(lk)
        if why is not None:
            return [], run.unchecked(f"transition {lk.index}", why)
    return lks, None


def finite_rows(P: Polytope) -> tuple[np.ndarray, np.ndarray]:
    """The active rows (finite right-hand side) of ``P`` (:meth:`mgmpc.sets.Polytope.finite_rows`)."""
    return P.finite_rows()



def argmax(P: Polytope, a: np.ndarray) -> tuple[float, np.ndarray]:
    """``max a^T x`` over ``P`` and a maximiser (one LP; HiGHS).

    Raises
    ------
    SetError
        If ``P`` is empty or unbounded in direction ``a``.
    """
    H, h = finite_rows(P)
    res = solve_lp(a, H, h, bounds=[(None, None)] * P.dim, maximize=True)
    if res.x is None:
        raise SetError(
            f"support of {P!r} in direction {np.round(a, 6).tolist()}: expected a non-empty set "
            f"bounded in that direction, found LP status '{res.status}' ({res.raw_status}); bound "
            "the set."
        )
    return float(res.fun), res.x


def signature_times(times: Iterable[float], probes: Sequence[tuple[TimeVaryingSet, float]]
                    ) -> list[float]:
    """One time per distinct pattern of active windows.

    Parameters
    ----------
    times : iterable of float
        Candidate absolute times.
    probes : sequence of (TimeVaryingSet, offset)
        The sets whose windows matter, each evaluated at ``t + offset``.

    Returns
    -------
    list of float
        The first candidate time of each distinct activity pattern, in increasing order.
    """
    ts = np.array(sorted(float(x) for x in times), dtype=float)
    if ts.size == 0:
        return []
    # one column per (probe, window): its activity at every candidate time (the sets' rule)
    cols = [np.asarray(w.active(ts + off), dtype=bool) for S, off in probes for w in S.windows]
    if not cols:
        return [float(ts[0])]
    _, first = np.unique(np.column_stack(cols), axis=0, return_index=True)
    return sorted(float(ts[i]) for i in first)


def require_linear(model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, c)`` of a linear model."""
    if not model.is_linear:
        raise CheckError(f"model '{model.name}' is not linear", {})
    return model.A, model.B, model.c  # type: ignore[attr-defined]


def round_list(x: np.ndarray, digits: int = 9) -> list[float]:
    """``x`` as a list of floats rounded to ``digits`` decimals."""
    return [float(round(float(v), digits)) + 0.0 for v in np.asarray(x, float).reshape(-1)]
