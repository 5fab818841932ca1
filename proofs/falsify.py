"""Falsification: the search for failures shared by the sampled obligations.

The sampled checks (``projection-surjective`` and ``constraint-projection`` for a nonlinear
projection, ``model-consistency`` for a nonlinear model, ``recursive-feasibility`` for nonlinear
problems and as the second opinion of the exact check) do not draw blindly. Each gives
:func:`search` a strategy of samples ``(t, parts)`` (a time, and one point per set), the sets the
parts lie in, and ``evaluate(t, parts) -> (margin, violated, info)``: the obligation's *violation
margin* at the sample (how far it is from failing; negative or ``violated`` there) and what to
report. The search then

1. runs hypothesis with ``target(-margin, label=<obligation>)`` and its target phase, so that the
   draws climb toward failures (the fixed seed keeps it reproducible; the budget is the
   obligation's ``examples``);
2. when no draw fails, runs a bounded local optimisation of the margin (SciPy's Nelder-Mead)
   from the best points drawn, over a parametrisation of the sample inside its sets (each part
   is the point of its set's bounding box pulled radially toward the set's Chebyshev centre until
   it lies in the set); its budget is :attr:`SearchSettings.local_share` times ``examples``
   evaluations on top of the draws;
3. returns a :class:`SearchReport`: the examples run (drawn and local), the seed, the smallest
   margin found and where, or the failure.

:class:`DepthNLP` is the signed margin of a "find a detailed point" problem: the depth of the
deepest solution inside its sets (positive inside, zero on the boundary), shared by the preimage
and consistency checks.
"""

from __future__ import annotations

import contextlib
import heapq
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from hypothesis import HealthCheck, Phase, assume, given, settings, target
from hypothesis import seed as hypothesis_seed
from hypothesis import strategies as st
from hypothesis.errors import Flaky, Unsatisfiable
from hypothesis.strategies import SearchStrategy

from mgmpc.errors import MgmpcError
from mgmpc.proofs._common import CheckContext, ObligationRun, _Falsified, finite_rows
from mgmpc.proofs.strategies import points_in
from mgmpc.sets import Polytope

__all__ = ["SearchSettings", "SETTINGS", "Point", "SearchReport", "search", "draws",
           "DepthNLP", "merged", "record", "blind", "Evaluation"]

#: ``(margin, violated, info)``: the violation margin at a sample (the smaller, the closer to a
#: failure), whether the obligation fails there, and the plain numbers that describe it.
Evaluation = tuple[float, bool, dict[str, Any]]
Parts = tuple[np.ndarray, ...]


@dataclass(frozen=True)
class SearchSettings:
    """How the sampled obligations search (one setting for all of them).

    Parameters
    ----------
    targeted : bool
        ``True``: hypothesis ``target()`` on the margin and the local search; ``False``: blind
        draws only (the baseline the tests compare with).
    local_share : float
        Local-search evaluations, as a fraction of the obligation's ``examples``.
    starts : int
        At most this many best points start a local search.
    method : str
        The local solver (``scipy.optimize.minimize``, bounded): ``"L-BFGS-B"`` (finite-difference
        gradients) or ``"Nelder-Mead"``.
    shrink_budget_s : float
        Wall time allowed for hypothesis to shrink a failure, after the first one.
    """

    targeted: bool = True
    local_share: float = 0.5
    starts: int = 3
    method: str = "Nelder-Mead"
    shrink_budget_s: float = 20.0


#: The settings every sampled obligation reads (tests replace it with ``monkeypatch``).
SETTINGS = SearchSettings()


@dataclass(order=True)
class Point:
    """One evaluated sample.

    Parameters
    ----------
    margin : float
        Its violation margin.
    t : float or None
        Its absolute time (None: time-invariant sets).
    parts : tuple of numpy.ndarray
        One point per set.
    violated : bool
        Whether the obligation fails there.
    info : dict
        What the obligation reports about it (plain numbers).
    source : str
        ``"vertex"``, ``"drawn"`` or ``"local search"``.
    """

    margin: float
    t: float | None = field(compare=False)
    parts: Parts = field(compare=False)
    violated: bool = field(compare=False)
    info: dict[str, Any] = field(compare=False)
    source: str = field(compare=False, default="drawn")


@dataclass
class SearchReport:
    """What one search ran and found.

    Parameters
    ----------
    name : str
        The obligation.
    seed : int
        Hypothesis's seed.
    targeted : bool
        Whether ``target()`` and the local search were used.
    vertices, drawn, local : int
        Samples evaluated: given explicitly (vertices), drawn by hypothesis, and by the local
        search.
    local_starts : int
        Local searches started.
    local_note : str
        Why the local search did not run, when it did not.
    best : Point or None
        The sample of smallest margin (the failure, when there is one).
    found : Point or None
        The failure: the last violated sample (hypothesis's shrunk one, or the local search's).
    note : str
        E.g. hypothesis drew too few usable samples.
    """

    name: str
    seed: int
    targeted: bool = True
    vertices: int = 0
    drawn: int = 0
    local: int = 0
    local_starts: int = 0
    local_note: str = ""
    best: Point | None = None
    found: Point | None = None
    note: str = ""

    @property
    def examples(self) -> int:
        """Every sample evaluated (vertices, draws and local search)."""
        return self.vertices + self.drawn + self.local

    @property
    def min_margin(self) -> float | None:
        """The smallest margin found (None: nothing was evaluated)."""
        return None if self.best is None else float(self.best.margin)

    def how(self) -> str:
        """``"N examples (V vertices, H drawn with target(), L by local search)"``."""
        parts = []
        if self.vertices:
            parts.append(f"{self.vertices} vertices")
        parts.append(f"{self.drawn} drawn" + (" with target()" if self.targeted else " blindly"))
        if self.targeted:
            parts.append(f"{self.local} by local search" + (
                f" from the {self.local_starts} best point" + ("s" if self.local_starts > 1 else "")
                if self.local_starts else
                f" ({self.local_note})" if self.local_note else ""))
        return f"{self.examples} examples ({', '.join(parts)})"

    def summary(self) -> str:
        """One sentence: what ran, the seed and the smallest margin with where it was found."""
        if self.best is None:
            return f"{self.how()}, seed {self.seed}: no sample evaluated"
        return (f"{self.how()}, seed {self.seed}; smallest margin {self.best.margin:.6g} "
                f"({self.best.source}) at {_where_text(self.best)}")

    def to_dict(self) -> dict[str, Any]:
        """The report as plain data (the verdict's ``search`` entry in ``--json``).

        Returns
        -------
        dict
            ``examples``, ``vertices``, ``drawn``, ``local``, ``local_starts``, ``seed``,
            ``targeted``, ``min_margin``, ``where`` (the sample of smallest margin: its time,
            parts and the obligation's numbers) and ``violated``.
        """
        return {"obligation": self.name, "examples": self.examples, "vertices": self.vertices,
                "drawn": self.drawn, "local": self.local, "local_starts": self.local_starts,
                "seed": self.seed, "targeted": self.targeted, "min_margin": self.min_margin,
                "where": None if self.best is None else _where(self.best),
                "violated": self.found is not None}


def _where(p: Point) -> dict[str, Any]:
    out: dict[str, Any] = {"source": p.source}
    if p.t is not None:
        out["t"] = float(p.t)
    out.update(p.info)
    return out


def _where_text(p: Point) -> str:
    keys = [k for k, v in p.info.items() if isinstance(v, list) and len(v) <= 8][:4]
    body = ", ".join(f"{k}={p.info[k]}" for k in keys)
    return (f"t={p.t:g} s, " if p.t is not None else "") + (body or "the sample")


def merged(reports: Sequence[SearchReport]) -> dict[str, Any]:
    """The reports of one obligation's transitions as one ``search`` entry.

    Parameters
    ----------
    reports : sequence of SearchReport
        One per transition searched.

    Returns
    -------
    dict
        The counts summed, the seed, the smallest margin over all of them and where, and the
        per-transition reports under ``transitions`` (empty dict without reports).
    """
    if not reports:
        return {}
    best = min((r for r in reports if r.best is not None), key=lambda r: r.best.margin,  # type: ignore[union-attr]
               default=None)
    out = {k: sum(getattr(r, k) for r in reports)
           for k in ("examples", "vertices", "drawn", "local", "local_starts")}
    out.update(obligation=reports[0].name, seed=reports[0].seed, targeted=reports[0].targeted,
               min_margin=None if best is None else best.min_margin,
               where=None if best is None or best.best is None else _where(best.best),
               violated=any(r.found is not None for r in reports))
    if len(reports) > 1:
        out["transitions"] = [r.to_dict() for r in reports]
    return out


def record(run: ObligationRun, reports: Sequence[SearchReport]) -> None:
    """Keep the searches' :func:`merged` report on ``run``: every verdict it gives carries it
    (``Verdict.search``, the ``search`` entry of ``mgmpc check --json``).

    Parameters
    ----------
    run : ObligationRun
        The sampled obligation's run.
    reports : sequence of SearchReport
        Its searches so far (one per transition).
    """
    run.search = merged(reports)


def draws(times: Sequence[float | None], sets_at: Callable[[float | None], Sequence[Polytope]]
          ) -> SearchStrategy[tuple[float | None, Parts]]:
    """Samples ``(t, parts)``: a time of ``times``, then one point of each set of ``sets_at(t)``.

    Parameters
    ----------
    times : sequence of float or None
        The times to draw from (one per window pattern; None: time-invariant sets).
    sets_at : callable
        ``sets_at(t)``: the bounded polytopes the parts lie in at ``t`` (a function of ``t``:
        called once per time).

    Returns
    -------
    SearchStrategy of (t, parts)
    """
    ts = list(times)
    per_t: dict[float | None, SearchStrategy[tuple[float | None, Parts]]] = {}

    def at(t: float | None) -> SearchStrategy[tuple[float | None, Parts]]:
        if t not in per_t:  # built once per time: the same draws as a new strategy each time
            per_t[t] = st.tuples(st.just(t), st.tuples(*(points_in(S) for S in sets_at(t))))
        return per_t[t]

    return st.sampled_from(ts).flatmap(at)


class _Box:
    """The parametrisation of a product of polytopes by the unit cube (see the module doc)."""

    def __init__(self, sets: Sequence[Polytope]) -> None:
        self.pieces = []
        for S in sets:
            bb = S.bounding_box()
            lb, ub = np.asarray(bb.lb, float), np.asarray(bb.ub, float)
            try:
                c, _ = S.chebyshev_center()
                c = np.asarray(c, float)
            except MgmpcError:  # an empty or degenerate set: the box's centre
                c = 0.5 * (lb + ub)
            H, h = finite_rows(S)
            self.pieces.append((lb, ub, c, H, h))

    def to_unit(self, parts: Parts) -> np.ndarray:
        out = []
        for (lb, ub, _, _, _), p in zip(self.pieces, parts, strict=True):
            w = np.where(ub > lb, ub - lb, 1.0)
            out.append(np.clip((np.asarray(p, float) - lb) / w, 0.0, 1.0))
        return np.concatenate(out) if out else np.zeros(0)

    def from_unit(self, y: np.ndarray) -> Parts:
        out, k = [], 0
        for lb, ub, c, H, h in self.pieces:
            n = lb.size
            p = lb + np.clip(y[k:k + n], 0.0, 1.0) * (ub - lb)
            k += n
            d = p - c
            a = H @ d
            room = h - H @ c
            pos = a > 1e-15
            lam = min(1.0, float(np.min(room[pos] / a[pos]))) if np.any(pos) else 1.0
            out.append(c + max(lam, 0.0) * d)
        return tuple(out)


class _LocalDone(Exception):  # noqa: N818 (private signal: the local search is over)
    """Private: the local search's budget is spent, or it found a failure."""


def search(ctx: CheckContext, name: str, strategy: SearchStrategy[tuple[float | None, Parts]],
           sets_at: Callable[[float | None], Sequence[Polytope]],
           evaluate: Callable[[float | None, Parts], Evaluation | None], *,
           explicit: Sequence[tuple[float | None, Parts]] = (),
           phases: Sequence[Phase] = (Phase.generate, Phase.shrink),
           redraw_unused: bool = False) -> SearchReport:
    """Search for a failure of one obligation (see the module docstring).

    Parameters
    ----------
    ctx : CheckContext
        Its ``examples`` (hypothesis's budget), ``seed`` and progress callback are used.
    name : str
        The obligation: ``target()``'s label and the progress reports'.
    strategy : SearchStrategy
        Samples ``(t, parts)`` (e.g. :func:`draws`).
    sets_at : callable
        ``sets_at(t)``: the polytopes the parts lie in (the local search's parametrisation).
    evaluate : callable
        ``evaluate(t, parts)``: an :data:`Evaluation`, or None for a sample the obligation does
        not use (not counted).
    explicit : sequence of (t, parts)
        Samples evaluated first (vertices), counted as such.
    phases : sequence of hypothesis.Phase
        Hypothesis's phases besides ``Phase.target`` (added when targeted).
    redraw_unused : bool
        A drawn sample the obligation does not use is rejected (``hypothesis.assume``), so that
        it does not spend the budget: the ``examples`` drawn are all used ones (for obligations
        whose usable samples are a small part of the sets).

    Returns
    -------
    SearchReport
        ``found`` holds the failure, if any. Only the private signal of a failure is caught: any
        other exception (a model's ``AssertionError``, a ``CheckError``) propagates.
    """
    cfg = SETTINGS
    rep = SearchReport(name, ctx.seed, cfg.targeted)
    cache: dict[bytes, Evaluation | None] = {}
    best: list[tuple[float, int, Point]] = []  # max-heap (by -margin) of the k best points
    state: dict[str, Any] = {"deadline": None, "k": 0, "top": -np.inf}
    keep = max(1, cfg.starts)

    def key(t: float | None, parts: Parts) -> bytes:
        flat = np.concatenate([np.atleast_1d(np.asarray(p, float)) for p in parts] or
                              [np.zeros(0)])
        return np.round(np.r_[np.nan if t is None else float(t), flat], 12).tobytes()

    def record(p: Point) -> None:
        if rep.best is None or p.margin < rep.best.margin:
            rep.best = p
        state["top"] = max(state["top"], p.margin)
        state["k"] += 1
        item = (-p.margin, state["k"], p)
        if len(best) < keep:
            heapq.heappush(best, item)
        elif -p.margin > best[0][0]:
            heapq.heapreplace(best, item)

    def one(t: float | None, parts: Parts, source: str) -> Evaluation | None:
        k = key(t, parts)
        if k in cache:
            res = cache[k]
        else:
            if state["deadline"] is not None and time.perf_counter() > state["deadline"]:
                # shrinking budget spent: stop with the smallest failure found so far (stopping,
                # not rejecting: a time-dependent rejection makes hypothesis's replays differ,
                # which it reports as a flaky strategy)
                assert rep.found is not None  # the deadline is set when a failure is found
                raise _Falsified(rep.found.info)
            res = evaluate(t, parts)
            cache[k] = res
            if res is not None and rep.found is None:
                counter = {"vertex": "vertices", "local search": "local"}.get(source, "drawn")
                setattr(rep, counter, getattr(rep, counter) + 1)
                ctx.tick(name, min(rep.examples, ctx.examples), ctx.examples)
        if res is None:
            return None
        margin, violated, info = res
        p = Point(float(margin), t, parts, bool(violated), info, source)
        if rep.found is None or violated:
            record(p)
        if violated:
            rep.found = p
            if state["deadline"] is None:
                state["deadline"] = time.perf_counter() + cfg.shrink_budget_s
        return res

    try:
        for t, parts in explicit:
            if one(t, parts, "vertex") is not None and rep.found is not None:
                raise _Falsified(rep.found.info)
        run_phases = tuple(phases) + ((Phase.target,) if cfg.targeted else ())

        @hypothesis_seed(ctx.seed)
        @settings(max_examples=ctx.examples, database=None, deadline=None, derandomize=False,
                  phases=run_phases, print_blob=False, report_multiple_bugs=False,
                  suppress_health_check=list(HealthCheck))
        @given(strategy)
        def prop(sample: tuple[float | None, Parts]) -> None:
            t, parts = sample
            res = one(t, tuple(parts), "drawn")
            if res is None:
                assume(not redraw_unused)  # not a usable sample: draw again, or let it pass
                return
            margin, violated, _ = res
            # a margin that has not varied yet gives the target phase nothing to climb: hypothesis
            # only optimises once some sample differs from the others
            varied = rep.best is not None and state["top"] - rep.best.margin > 1e-12
            if cfg.targeted and varied and np.isfinite(margin):
                target(-float(margin), label=name)
            if violated:
                raise _Falsified(res[2])

        prop()
    except _Falsified:  # the failure is in rep.found; anything else is an error verdict
        pass
    except Flaky:
        # hypothesis saw its replays differ (a solver's answer can depend on its warm start);
        # a failure already evaluated stands (it is in rep.found), otherwise this is an error
        if rep.found is None:
            raise
    except Unsatisfiable:
        rep.note = " (hypothesis found too few usable samples)"
    if rep.found is None and cfg.targeted:
        flat = rep.best is not None and state["top"] - rep.best.margin <= 1e-12 and \
            rep.examples > 1
        if flat:  # every sample equally far from failing: no direction to descend
            rep.local_note = "skipped: the margin is flat over the samples drawn"
        else:
            _local(ctx, rep, sorted((p for _, _, p in best), key=lambda p: p.margin), sets_at,
                   one)
    if rep.found is not None:
        rep.best = rep.found
    return rep


def _local(ctx: CheckContext, rep: SearchReport, starts: list[Point],
           sets_at: Callable[[float | None], Sequence[Polytope]],
           one: Callable[[float | None, Parts, str], Evaluation | None]) -> None:
    """Nelder-Mead on the margin from the best points (bounded: the unit cube, a budget)."""
    from scipy.optimize import minimize

    budget = int(SETTINGS.local_share * ctx.examples)
    if budget < 1:
        rep.local_note = "no budget"
        return
    if not starts:
        rep.local_note = "no point to start from"
        return
    n = sum(np.size(part) for part in starts[0].parts)
    starts = starts[:max(1, min(len(starts), budget // (5 * (n + 1))))]  # a few steps each
    per = max(1, budget // len(starts))
    spent = {"n": 0}
    for p0 in starts:
        if spent["n"] >= budget:
            break
        box = _Box(sets_at(p0.t))
        y0 = box.to_unit(p0.parts)
        if y0.size == 0:
            continue
        rep.local_starts += 1
        stop = spent["n"] + min(per, budget - spent["n"])

        def f(y: np.ndarray, t: float | None = p0.t, box: _Box = box, stop: int = stop) -> float:
            if spent["n"] >= stop:
                raise _LocalDone
            spent["n"] += 1
            res = one(t, box.from_unit(np.asarray(y, float)), "local search")
            if res is None:
                return 1e6  # a sample the obligation does not use
            if res[1]:
                raise _LocalDone
            return float(res[0]) if np.isfinite(res[0]) else 1e6

        with contextlib.suppress(_LocalDone):
            minimize(f, y0, method=SETTINGS.method, bounds=[(0.0, 1.0)] * y0.size,
                     options=_options(SETTINGS.method, y0, stop - spent["n"]))
        if rep.found is not None:
            return


def _options(method: str, y0: np.ndarray, budget: int) -> dict[str, Any]:
    """The local solver's options: its evaluation budget, and a small first step."""
    if method == "Nelder-Mead":
        step = np.where(y0 + 0.05 <= 1.0, 0.05, -0.05)
        simplex = np.vstack([y0] + [y0 + step[i] * np.eye(y0.size)[i] for i in range(y0.size)])
        return {"initial_simplex": simplex, "maxfev": budget, "xatol": 1e-9, "fatol": 1e-12}
    return {"maxfun": budget, "eps": 1e-6, "ftol": 1e-12, "gtol": 1e-10}


class DepthNLP:
    """The signed margin of "find ``y`` with ``eq(y, p) = 0`` and ``G(y, p) <= rhs``": the depth.

    ``max delta`` subject to ``eq(y, p) = 0`` and ``G_i(y, p) + delta * n_i <= rhs_i`` (``n_i``:
    the norm of row ``i`` of the set's ``H``), solved by IPOPT: the distance
    of the deepest solution from the boundary of the sets (positive inside, zero on the boundary,
    negative outside). None when no solution of the equalities was found (the caller then falls
    back to its residual).

    Parameters
    ----------
    name : str
        The solver's name.
    y, p : casadi.SX
        Decision variables and parameters.
    eq : casadi.SX
        The equalities.
    G : casadi.SX
        The inequality rows ``H z(y, p)`` (their right-hand sides are given per solve).
    norms : numpy.ndarray
        The norms of the rows of ``H`` (so that the depth is a distance in ``z``).
    tol : float
        Largest equality residual accepted.
    """

    def __init__(self, name: str, y: Any, p: Any, eq: Any, G: Any, norms: np.ndarray,
                 tol: float) -> None:
        import casadi as ca

        d = ca.SX.sym("delta")
        norms = np.where(np.asarray(norms, float) > 1e-12, np.asarray(norms, float), 1.0)
        g = ca.vertcat(eq, G + d * ca.DM(norms))
        self.n_eq, self.n_g, self.ny, self.tol = int(eq.shape[0]), int(G.shape[0]), int(y.shape[0]), tol
        self.solver = ca.nlpsol(name, "ipopt", {"x": ca.vertcat(y, d), "p": p, "f": -d, "g": g},
                                {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                                 "ipopt.tol": 1e-10, "ipopt.max_iter": 200})

    def depth(self, y0: np.ndarray, p: np.ndarray, rhs: np.ndarray) -> float | None:
        """The depth at parameters ``p`` (``rhs``: the rows' right-hand sides), or None.

        Parameters
        ----------
        y0 : numpy.ndarray
            Starting point.
        p : numpy.ndarray
            Parameters.
        rhs : numpy.ndarray
            Right-hand sides of ``G`` (``inf`` for an inactive row).

        Returns
        -------
        float or None
        """
        lb = np.r_[np.zeros(self.n_eq), np.full(self.n_g, -np.inf)]
        ub = np.r_[np.zeros(self.n_eq), rhs]
        lbx = np.r_[np.full(self.ny, -np.inf), -1e6]
        ubx = np.r_[np.full(self.ny, np.inf), 1e6]
        sol = self.solver(x0=np.r_[y0, 0.0], p=p, lbg=lb, ubg=ub, lbx=lbx, ubx=ubx)
        if not self.solver.stats().get("success", False):
            return None
        gv = np.asarray(sol["g"], float).reshape(-1)
        if self.n_eq and float(np.max(np.abs(gv[:self.n_eq]))) > self.tol:
            return None
        return float(np.asarray(sol["x"], float).reshape(-1)[-1])


def blind() -> SearchSettings:
    """The settings of a blind search (no ``target()``, no local search), for comparisons.

    Returns
    -------
    SearchSettings
    """
    return replace(SETTINGS, targeted=False)

