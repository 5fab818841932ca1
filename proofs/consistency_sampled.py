"""Sampled ``model-consistency`` (Assumption 2.5) for nonlinear models or projections.

:func:`mgmpc.proofs.falsify.search` looks for a failing triple ``(z, v, v')`` of the coarse stage
(``z`` in ``Z_n(t)``, ``v, v'`` in ``V_n``, at one time per pattern of active windows, vertices
tried early). For each, IPOPT looks for a detailed ``(x, u)`` in ``X(t) x U`` with
``Proj(x, u) = (z, v)``, ``f(x, u)`` in ``X(t + dt)`` and an admissible ``u'`` with
``Proj(f(x, u), u') = (g(z, v), v')``: first the one deepest inside these sets (its depth is the
triple's margin, which hypothesis's ``target()`` and then a local search drive down), and when
none lies inside, the smallest uniform slack on all of these (the residual). The NLPs are built
once per transition. A pass is "no counterexample in N examples (seed S), smallest margin m"; a
violation is a triple for which the local solver found no consistent detailed pair — with a
nonconvex model that can also be a local minimum, which the message says.

Sampled ``uniform-consistency`` runs the same search (:func:`~mgmpc.proofs.falsify.search`) over
detailed switch states ``x`` with a switch input and a next coarse input; IPOPT solves for the
inputs only, with ``x`` held fixed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from mgmpc.proofs._common import (
    CheckContext,
    Link,
    ObligationRun,
    finite_rows,
    located,
    round_list,
)
from mgmpc.proofs.falsify import DepthNLP, Evaluation, SearchReport, draws, record, search
from mgmpc.proofs.verdict import Verdict
from mgmpc.sets import Polytope

__all__ = ["ConsistencyNLP", "check_sampled", "check_uniform_sampled"]


class ConsistencyNLP:
    """The per-triple problem of one transition, built once.

    Parameters
    ----------
    lk : Link
        The transition (parent = finer segment, child = coarser segment).
    """

    def __init__(self, lk: Link) -> None:
        fine, coarse = lk.parent, lk.child
        m, P = fine.model, coarse.projection
        nx, nu = m.nx, m.nu
        nz, nv = coarse.model.nx, coarse.model.nu
        self.lk, self.nx, self.nu = lk, nx, nu
        x, u, u2, s = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("u2", nu), ca.SX.sym("s")
        par = ca.SX.sym("p", 2 * nz + 2 * nv)  # (z, v, z1, v')
        z, v, z1, vn = par[:nz], par[nz:nz + nv], par[nz + nv:2 * nz + nv], par[2 * nz + nv:]
        xn = m.f(x, u)
        pz, pv = P(x, u)
        pz1, pv1 = P(xn, u2)
        eq = ca.vertcat(pz - z, pv - v, pz1 - z1, pv1 - vn)
        self.HX, _, _ = fine.state_set.stacked()
        HU, hU = finite_rows(fine.input_set)
        self.hU = hU
        g = ca.vertcat(eq - s, -eq - s,
                       ca.mtimes(ca.DM(self.HX), x) - s, ca.mtimes(ca.DM(self.HX), xn) - s,
                       ca.mtimes(ca.DM(HU), u), ca.mtimes(ca.DM(HU), u2))
        self.n_eq, self.n_x, self.n_u = eq.shape[0], self.HX.shape[0], HU.shape[0]
        nX, nU = np.linalg.norm(self.HX, axis=1), np.linalg.norm(HU, axis=1)
        self.depth_nlp = DepthNLP(
            "mgmpc_consistency_depth", ca.vertcat(x, u, u2), par, eq,
            ca.vertcat(ca.mtimes(ca.DM(self.HX), x), ca.mtimes(ca.DM(self.HX), xn),
                       ca.mtimes(ca.DM(HU), u), ca.mtimes(ca.DM(HU), u2)),
            np.r_[nX, nX, nU, nU], 1e-9)
        nlp = {"x": ca.vertcat(x, u, u2, s), "p": par, "f": s, "g": g}
        self.solver = ca.nlpsol("mgmpc_consistency", "ipopt", nlp,
                                {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False,
                                 "ipopt.tol": 1e-10})

    def depth(self, t: float, z: np.ndarray, v: np.ndarray, v_next: np.ndarray
              ) -> float | None:
        """The depth of the deepest consistent detailed ``(x, u, u')`` inside the sets: the margin.

        Parameters
        ----------
        t : float
            Absolute time.
        z, v, v_next : numpy.ndarray
            The coarse triple.

        Returns
        -------
        float or None
            Positive inside ``X(t)``, ``X(t + dt)`` and ``U``, zero on their boundary, negative
            outside; None when IPOPT found no detailed point meeting the equalities.
        """
        z1, rhs, y0 = self._triple(t, z, v)
        return self.depth_nlp.depth(y0, np.concatenate([z, v, z1, v_next]),
                                    np.concatenate([rhs, self.hU, self.hU]))

    def _triple(self, t: float, z: np.ndarray, v: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``g(z, v)``, the state rows' right-hand sides at ``t`` and ``t + dt``, and a start
        ``(x, u, u')`` (the projection's lift when it has one, else zeros)."""
        lk = self.lk
        z1 = np.asarray(lk.child.model.f(z, v), float).reshape(-1)
        rhs0 = lk.parent.state_set.rhs(np.array([t]))[0]
        rhs1 = lk.parent.state_set.rhs(np.array([t + lk.parent.dt]))[0]
        y0 = np.zeros(self.nx + 2 * self.nu)
        if lk.child.projection is not None and lk.child.projection.has_lift:
            xl, ul = lk.child.projection.lift(z, v)
            y0[:self.nx], y0[self.nx:self.nx + self.nu] = xl, ul
        return z1, np.concatenate([rhs0, rhs1]), y0

    def residual(self, t: float, z: np.ndarray, v: np.ndarray, v_next: np.ndarray,
                 x: np.ndarray | None = None) -> tuple[float, dict[str, Any]]:
        """Smallest slack found for the triple at absolute time ``t``, and the witness.

        Parameters
        ----------
        t : float
            Absolute time.
        z, v, v_next : numpy.ndarray
            The coarse triple.
        x : numpy.ndarray, optional
            The detailed state, held fixed (bounds); by default IPOPT chooses it too (from the
            projection's lift when it has one).

        Returns
        -------
        tuple of (float, dict)
            The slack (``inf`` when IPOPT failed) and the detailed point found.
        """
        nx, nu = self.nx, self.nu
        z1, rhs, y0 = self._triple(t, z, v)
        ubg = np.concatenate([np.zeros(2 * self.n_eq), rhs, self.hU, self.hU])
        free = np.full(nx, np.inf)
        if x is not None:  # the state is given: start from it, the inputs from zero
            y0 = np.r_[x, np.zeros(2 * nu)]
        x0 = np.r_[y0, 1.0]
        lbx = np.r_[-free if x is None else x, np.full(2 * nu, -np.inf), 0.0]
        ubx = np.r_[free if x is None else x, np.full(2 * nu + 1, np.inf)]
        sol = self.solver(x0=x0, p=np.concatenate([z, v, z1, v_next]), lbg=-np.inf, ubg=ubg,
                          lbx=lbx, ubx=ubx)
        y = np.asarray(sol["x"], float).reshape(-1)
        ok = self.solver.stats().get("success", False)
        r = float(y[-1]) if ok else float("inf")
        wit = {"x": round_list(y[:nx])} if x is None else {}
        wit.update(u=round_list(y[nx:nx + nu]), u_next=round_list(y[nx + nu:nx + 2 * nu]),
                   solver_ok=bool(ok))
        return r, wit


def _consistency_nlp(lk: Link) -> ConsistencyNLP:
    """The transition's :class:`ConsistencyNLP`; an error while building it names the transition."""
    with located(f"transition {lk.index}: building the consistency NLP (model "
                 f"'{lk.parent.model.name}', projection, state set X and input set U of stage "
                 f"{lk.parent.stage + 1})"):
        return ConsistencyNLP(lk)


def _check_link(ctx: CheckContext, lk: Link, ts: list[float]) -> SearchReport:
    """:func:`mgmpc.proofs.falsify.search` on one transition for ``model-consistency``."""
    nlp = _consistency_nlp(lk)
    Zs, V, g = lk.child.state_set, lk.child.input_set, lk.child.model

    def sets_at(t: float | None) -> list[Polytope]:
        return [Zs.at(float(t or 0.0)), V, V]

    def evaluate(t: float | None, parts: tuple[np.ndarray, ...]) -> Evaluation | None:
        tt = float(t or 0.0)
        z, v, vn = parts
        if not Zs.contains(g.f(z, v), tt + lk.child.dt, ctx.tol.equality):
            return None  # not a pair the coarse OCP can use
        d = nlp.depth(tt, z, v, vn)
        if d is not None and d >= -ctx.tol.lp:
            return d, False, {"z": round_list(z), "v": round_list(v), "v_next": round_list(vn),
                              "depth": d}
        r, wit = nlp.residual(tt, z, v, vn)
        info = {"transition": lk.index, "t": tt, "z": round_list(z), "v": round_list(v),
                "v_next": round_list(vn), "residual": r, "closest": wit}
        # no consistent pair: minus the slack; one the depth solve missed: on the boundary
        return (-r, True, info) if r > ctx.tol.lp else (0.0, False, info)

    with located(f"transition {lk.index}: sampled coarse triples (z, v, v') of stage "
                 f"{lk.child.stage + 1}'s state set Z_n and input set V_n"):
        return search(ctx, "model-consistency", draws(ts, sets_at), sets_at, evaluate)


def check_sampled(ctx: CheckContext, run: ObligationRun, lks: list[Link],
                  times_of: Any) -> Verdict:
    """Hypothesis over coarse triples for every transition (see the module docstring).

    Parameters
    ----------
    ctx : CheckContext
    run : ObligationRun
    lks : list of Link
        The transitions to check.
    times_of : callable
        ``times_of(link)``: one absolute time per pattern of active windows.

    Returns
    -------
    Verdict
    """
    def violated(found: dict[str, Any], rep: SearchReport) -> str:
        return (f"transition {found['transition']} at t={found['t']:g} s: for the coarse pair "
                f"z={found['z']}, v={found['v']} followed by v'={found['v_next']} IPOPT found "
                f"no detailed (x, u) in X x U projecting onto it whose successor stays in X and "
                f"hands over to (g(z, v), v') (smallest slack {found['residual']:.3g}; the model "
                f"is nonlinear, so this may also be a local minimum; found by "
                f"{rep.found.source if rep.found else 'the search'} after {rep.how()}, seed "
                f"{ctx.seed}). Fix: tighten V_n.")

    def nothing(lk: Link) -> tuple[str, str]:
        return (f"transition {lk.index}: no triple drawn",
                f"transition {lk.index}: hypothesis drew no coarse triple (z, v, v') whose coarse "
                "successor g(z, v) stays in Z_n, so nothing was checked. Fix: raise --examples, "
                "or check that Z_n and V_n admit a coarse step.")

    return _check_links(ctx, run, lks, times_of, _check_link, "sampled check", "coarse triples",
                        violated, nothing)


def _check_links(ctx: CheckContext, run: ObligationRun, lks: list[Link], times_of: Any,
                 search_link: Callable[[CheckContext, Link, list[float]], SearchReport],
                 check: str, drawn: str, violated: Callable[[dict[str, Any], SearchReport], str],
                 nothing: Callable[[Link], tuple[str, str]]) -> Verdict:
    """The verdict of a sampled consistency obligation: ``search_link`` on every transition (of
    one sampling time) in turn, the first failure violates it, a transition with no usable
    sample leaves it unchecked; ``check``, ``drawn``, ``violated`` and ``nothing`` word it."""
    total = 0
    notes = []
    reports: list[SearchReport] = []
    for lk in lks:
        if abs(lk.parent.dt - lk.child.dt) > ctx.tol.equality:
            return run.unchecked(
                "different sampling times",
                f"transition {lk.index}: different sampling times and a nonlinear model: the "
                f"{check} follows one coarse step with one detailed step, so this transition "
                "is not checked. Fix: give both stages the same sampling time, or linear models.")
        ts = [float(t) for t in times_of(lk)]
        rep = search_link(ctx, lk, ts)
        reports.append(rep)
        record(run, reports)
        n = rep.examples
        if rep.found is not None:
            found = dict(rep.found.info)
            return run.violated(f"sampled: {n} examples, seed {ctx.seed} (IPOPT per example)",
                                violated(found, rep), found)
        if n == 0:
            return run.unchecked(*nothing(lk))
        total += n
        notes.append(f"transition {lk.index}: no counterexample in {n} sampled {drawn} "
                     f"at {len(ts)} window patterns: {rep.summary()}")
    return run.holds(f"sampled: {total} examples, seed {ctx.seed} (IPOPT per example)",
                     "; ".join(notes) + ".")


def _uniform_link(ctx: CheckContext, lk: Link, ts: list[float]) -> SearchReport:
    """:func:`mgmpc.proofs.falsify.search` on one transition for ``uniform-consistency``: the
    detailed switch state ``x`` is drawn with a switch input ``w`` and a next coarse input ``v'``
    (not chosen by the solver), and only the inputs ``(u, u')`` are solved for.

    Draws that are no switch the coarse OCP can produce are drawn again (``redraw_unused``: most
    switch states are not). The margin of a sample is minus its residual (the smallest uniform
    slack), clipped to 0 where the residual is within ``ctx.tol.lp``: a consistent pair has no
    depth here, since ``x`` is fixed, so the search is blind among the passing samples.
    """
    nlp = _consistency_nlp(lk)
    fine, coarse = lk.parent, lk.child
    Xs, U, Zs, V, g, P = (fine.state_set, fine.input_set, coarse.state_set, coarse.input_set,
                          coarse.model, coarse.projection)
    tol = ctx.tol.equality

    def sets_at(t: float | None) -> list[Polytope]:
        return [Xs.at(float(t or 0.0)), U, V]

    def evaluate(t: float | None, parts: tuple[np.ndarray, ...]) -> Evaluation | None:
        tt = float(t or 0.0)
        x, w, vn = (np.asarray(a, float).reshape(-1) for a in parts)
        z, v = (np.asarray(a, float).reshape(-1) for a in P(x, w))  # type: ignore[misc]
        z1 = np.asarray(g.f(z, v), float).reshape(-1)
        if not (Zs.contains(z, tt, tol) and V.contains(v, tol)
                and Zs.contains(z1, tt + coarse.dt, tol)
                and Zs.contains(np.asarray(g.f(z1, vn), float).reshape(-1), tt + 2 * coarse.dt,
                                tol)):
            return None  # not a switch the coarse OCP can produce (not counted)
        r, wit = nlp.residual(tt, z, v, vn, x)
        info = {"transition": lk.index, "t": tt, "x": round_list(x), "w": round_list(w),
                "z": round_list(z), "v": round_list(v), "v_next": round_list(vn), "residual": r,
                "closest": wit}
        return (-r, True, info) if r > ctx.tol.lp else (0.0, False, info)

    with located(f"transition {lk.index}: sampled switch states x of stage "
                 f"{lk.parent.stage + 1}'s state set X with coarse inputs of stage "
                 f"{lk.child.stage + 1}'s input set V_n"):
        return search(ctx, "uniform-consistency", draws(ts, sets_at), sets_at, evaluate,
                      redraw_unused=True)


def check_uniform_sampled(ctx: CheckContext, run: ObligationRun, lks: list[Link],
                          times_of: Any) -> Verdict:
    """Sampled ``uniform-consistency`` for nonlinear models or projections.

    Hypothesis draws a detailed switch state ``x`` in ``X(t)``, a switch input ``w`` in ``U`` and
    a next coarse input ``v'`` in ``V_n``, keeps the draws whose coarse node
    ``(z, v) = Proj(x, w)`` and coarse successors the coarse OCP can use, and solves (IPOPT) for
    ``(u, u')`` with ``x`` held fixed.

    Parameters
    ----------
    ctx : CheckContext
    run : ObligationRun
    lks : list of Link
        The transitions to check.
    times_of : callable
        ``times_of(link)``: one absolute time per pattern of active windows.

    Returns
    -------
    Verdict
    """
    def violated(found: dict[str, Any], rep: SearchReport) -> str:
        return (f"transition {found['transition']} at t={found['t']:g} s: from the detailed "
                f"switch state x={found['x']} (coarse node z={found['z']}, v={found['v']}), "
                f"followed by v'={found['v_next']}, IPOPT found no detailed inputs (u, u') in U "
                f"that realise the coarse step inside X and hand over to v' (smallest slack "
                f"{found['residual']:.3g}; the model is nonlinear, so this may also be a local "
                "minimum). Fix: tighten V_n.")

    def nothing(lk: Link) -> tuple[str, str]:
        return (f"transition {lk.index}: no switch drawn",
                f"transition {lk.index}: hypothesis drew no switch state whose coarse node the "
                "coarse OCP can use, so nothing was checked. Fix: raise --examples.")

    return _check_links(ctx, run, lks, times_of, _uniform_link, "sampled uniform check",
                        "switch states", violated, nothing)
