"""Obligations ``initial-feasibility`` (Assumption 3.1) and ``recursive-feasibility``
(Proposition 3.2).

Recursive feasibility is checked the way the proof argues: from a feasible solution at ``t``,
:func:`mgmpc.shift.shifted_candidate` builds the candidate for ``t + dt`` (reuse ``u(1..k_s)``,
a new detailed piece at the switch through the projection, reuse ``v(k_s+1..k_f-1)``, close in
``Z_f``), and the candidate is evaluated against the next OCP's constraints (time-varying windows
included); separately the next OCP is re-solved. Both are reported. The states come from
hypothesis (feasible initial states and times where the windows matter) and from the closed loop
of the problem file.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hypothesis import Phase

from mgmpc.controller import Controller
from mgmpc.errors import ControlStepError, InfeasibleError, InitialStateError, SolverError
from mgmpc.lp import feasibility_lp
from mgmpc.proofs._common import CheckContext, ObligationRun, cold_solve, located, round_list
from mgmpc.proofs.strategies import feasible_initial_states, times
from mgmpc.proofs.verdict import Verdict
from mgmpc.shift import shifted_candidate
from mgmpc.tolerances import TOLERANCES

__all__ = ["check_initial_feasibility", "check_recursive_feasibility", "ShiftOutcome",
           "shift_outcome"]


def _diagnose_lines(ctrl: Controller, x: np.ndarray, t: float) -> list[str]:
    text = ctrl.diagnose(x, t)
    return [ln.strip() for ln in text.splitlines() if ln.strip()]


def affine_rows(tr: Any, cones_as_zero: bool = False
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The OCP's constraints as ``g(w, x0) = G w + P x0 + g0`` when they are affine, else None.

    Parameters
    ----------
    tr : Transcription
        The transcribed OCP.
    cones_as_zero : bool
        Give the norm-bound rows (``tr.cones``) zero coefficients instead of refusing them: for
        the exact check, which treats them apart (:func:`feasibility_exact.check_family`).

    Returns
    -------
    (G, P, g0) or None
        Dense Jacobians and the constant term; None when some row is nonlinear.
    """
    key = bool(cones_as_zero) and len(getattr(tr, "cones", ())) > 0  # no cones: the same rows
    done = tr.derived().setdefault("affine_rows", {})  # dropped with the transcription
    if key not in done:
        done[key] = _affine_rows(tr, key)
    return done[key]


def _affine_rows(tr: Any, cones_as_zero: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    import casadi as ca

    wp = ca.vertcat(tr.w, tr.p)
    g = tr.g
    if cones_as_zero and len(getattr(tr, "cones", ())) > 0:
        g = ca.SX(tr.g)
        for c in tr.cones:
            g[c.row] = 0
    J = ca.jacobian(g, wp)
    if J.shape[0] and ca.depends_on(J, wp):
        return None
    Jf = ca.Function("mgmpc_affine_rows", [tr.w, tr.p], [J, g])
    Jv, g0 = Jf(np.zeros(tr.nw), np.zeros(tr.nx0))
    Jd = np.asarray(ca.DM(Jv).full(), float)
    return Jd[:, :tr.nw], Jd[:, tr.nw:], np.asarray(ca.DM(g0).full(), float).reshape(-1)


def lp_phase1(tr: Any, x0: np.ndarray, t: float) -> tuple[float, np.ndarray] | None:
    """LP phase 1 (HiGHS) of a linear OCP: the smallest uniform slack ``s`` on all its rows.

    ``min s`` subject to ``lbg - s <= G w + P x0 + g0 <= ubg(t) + s`` (equalities included):
    ``s = 0`` certifies a feasible point, ``s > 0`` certifies that none exists (up to the LP
    tolerance).

    Parameters
    ----------
    tr : Transcription
        The transcribed OCP.
    x0 : numpy.ndarray
        Initial state.
    t : float
        Absolute time.

    Returns
    -------
    (s, w) or None
        The optimal slack and point, or None when the OCP is not affine (or the LP failed).
    """

    rows = affine_rows(tr)
    if rows is None:
        return None
    G, P, g0 = rows
    lbg, ubg = tr.bounds(t)
    c0 = P @ x0 + g0
    hi, lo = np.isfinite(ubg), np.isfinite(lbg)
    # min s  s.t. every row within its bounds up to s (one residual LP)
    w, s = feasibility_lp(tr.nw, np.zeros((0, tr.nw)), np.zeros(0),
                          soft=[(G[hi], ubg[hi] - c0[hi]), (-G[lo], c0[lo] - lbg[lo])])
    return None if w is None else (s, np.asarray(w, float))


def check_initial_feasibility(ctx: CheckContext) -> Verdict:
    """Assumption 3.1: the first OCP is feasible at the problem's initial state.

    For a linear OCP (affine constraints) an LP phase 1 (HiGHS) certifies the answer either way
    (method ``exact``); otherwise the verdict is the file's solver's point with its status and
    largest violation (method ``numerical``).

    Parameters
    ----------
    ctx : CheckContext

    Returns
    -------
    Verdict
        Violated with the constraints that cannot hold together (named by stage, step, time and
        constraint, from the elastic phase-1 solve of :meth:`Controller.diagnose`).
    """
    run = ObligationRun("initial-feasibility", "Assumption 3.1")
    if ctx.x0 is None:
        return run.unchecked("no initial state", "no initial state given, so Assumption 3.1 is "
                             "not checked. Fix: give the problem an initial state.")
    x0 = np.asarray(ctx.x0, float)
    ctrl = ctx.controller(fresh=True)
    be = ctrl.backend.name
    tr = ctrl.transcription
    tol = ctx.tol
    ce: dict[str, Any] = {"x0": round_list(x0), "t": ctx.t0}
    with located("the first OCP at the initial state: LP phase 1 of its constraints (every "
                 "stage's state and input sets)"):
        phase1 = lp_phase1(tr, x0, ctx.t0)
    solve = f"OCP solve ({be})"
    if phase1 is not None:
        s, _ = phase1
        method = f"exact: LP phase 1 (HiGHS, slack {s:.2g}) + {solve}"
        lp_note = (f"LP phase 1 (HiGHS) of the linear OCP: smallest uniform slack {s:.3g} "
                   f"({'<=' if s <= tol.lp else '>'} {tol.lp:g}, "
                   f"{'a feasible point exists' if s <= tol.lp else 'no feasible point exists'})")
    else:
        method = f"numerical: {solve}, tolerance {tol.feasibility:g}"
        lp_note = ""
    try:
        with located(f"the first OCP at the initial state: the solve of back end '{be}' (every "
                     "stage's model, state and input sets)"):
            r = ctrl.step(x0, ctx.t0)
    except InitialStateError as exc:
        ce["constraints"] = [str(exc)]
        return run.violated(method, "the initial state lies outside the first stage's state set: "
                            f"{exc}", ce)
    except SolverError as exc:
        if phase1 is None or phase1[0] > tol.lp:
            # the solvers failed, and the controller's elastic phase 1 did not confirm
            # infeasibility: neither a pass nor a counterexample
            return run.unchecked(
                "solver failed",
                f"the first OCP at t={ctx.t0:g} s from x0={ce['x0']} could not be decided: the "
                f"solvers of back end '{be}' failed and no certificate is available: {exc}")
        return run.holds(
            method, f"the first OCP at t={ctx.t0:g} s from x0={ce['x0']} is feasible by the "
            f"{lp_note}; but the back end '{be}' failed on it (the controller will fail there): "
            f"{exc}")
    except InfeasibleError:
        ce["constraints"] = _diagnose_lines(ctrl, x0, ctx.t0)
        if phase1 is not None:
            ce["phase1_slack"] = phase1[0]
        if phase1 is not None and phase1[0] <= tol.lp:  # the certificate decides Assumption 3.1
            return run.holds(
                method, f"the first OCP at t={ctx.t0:g} s from x0={ce['x0']} is feasible by the "
                f"{lp_note}; but the back end '{be}' found no feasible point of it (the controller "
                "will fail there). Fix: check the back end's options (iterations, tolerances).")
        return run.violated(method,
                            f"the first OCP at t={ctx.t0:g} s from x0={ce['x0']} is infeasible"
                            + (f" ({lp_note})" if lp_note else "")
                            + "; these constraints cannot hold together: "
                            + "; ".join(ce["constraints"])
                            + ". Fix: move the initial state, relax these bounds or lengthen the "
                            "horizon.", ce)
    viol = float(tr.violation(r.w, x0, ctx.t0).max(initial=0.0))
    ce.update(solver_status=str(r.status), residual=viol)
    if phase1 is not None and phase1[0] > tol.lp:
        ce["phase1_slack"] = phase1[0]
        ce["constraints"] = _diagnose_lines(ctrl, x0, ctx.t0)
        return run.violated(method, f"the first OCP at t={ctx.t0:g} s from x0={ce['x0']} is "
                            f"infeasible: {lp_note}; the solver returned '{r.status}' with largest "
                            f"violation {viol:.3g}. Fix: move the initial state, relax the "
                            "conflicting bounds or lengthen the horizon.", ce)
    if viol > tol.feasibility and phase1 is None:
        ce["constraints"] = _diagnose_lines(ctrl, x0, ctx.t0)
        return run.violated(method, f"the solver returned '{r.status}' but its point violates "
                            f"the constraints by {viol:.3g} (> {tol.feasibility:g}).", ce)
    return run.holds(method,
                     f"the first OCP at t={ctx.t0:g} s from x0={ce['x0']} is feasible: "
                     + (f"{lp_note}; " if lp_note else "")
                     + f"the solver ({be}) returned status '{r.status}' with largest violation "
                     f"{viol:.2g}" + ("" if phase1 is not None else
                                      f" (a numerical point, feasible up to {tol.feasibility:g})")
                     + ".")


@dataclass
class ShiftOutcome:
    """What happened one step after a feasible OCP: the proof's candidate and the re-solve."""

    x0: np.ndarray
    t: float
    feasible: bool  # the OCP at (x0, t) was solved
    x_next: np.ndarray | None = None
    failures: list[str] = field(default_factory=list)  # proof steps that did not go through
    candidate_violation: float = 0.0
    candidate_rows: list[str] = field(default_factory=list)
    resolved: bool = True
    resolve_status: str = ""
    tol: float = TOLERANCES.feasibility  # the feasibility tolerance the outcome was judged with

    @property
    def candidate_ok(self) -> bool:
        """The candidate was built without failures and satisfies the next OCP (up to ``tol``)."""
        return not self.failures and self.candidate_violation <= self.tol

    @property
    def ok(self) -> bool:
        """Both the candidate and the re-solve are feasible."""
        return self.candidate_ok and self.resolved

    def counterexample(self) -> dict[str, Any]:
        """Plain numbers for a test."""
        return {
            "x0": round_list(self.x0), "t": float(self.t),
            "x_next": None if self.x_next is None else round_list(self.x_next),
            "failing_step": self.failures[0] if self.failures else (
                "" if self.candidate_ok else "the candidate violates the next OCP"),
            "candidate_violation": float(self.candidate_violation),
            "candidate_violated_constraints": self.candidate_rows,
            "next_ocp_resolved": bool(self.resolved), "next_ocp_status": self.resolve_status,
        }


def shift_outcome(ctrl: Controller, x0: np.ndarray, t: float, *, w: np.ndarray | None = None,
                  x_next: np.ndarray | None = None,
                  tol: float = TOLERANCES.feasibility, resolve: bool = True) -> ShiftOutcome:
    """Solve at ``(x0, t)`` (unless ``w`` is given), shift as the proof does, check and re-solve.

    Parameters
    ----------
    ctrl : Controller
        Its back end and transcription are used (its warm start is not touched).
    x0 : numpy.ndarray
        State at ``t``.
    t : float
        Absolute time.
    w : numpy.ndarray, optional
        A solution at ``(x0, t)``; solved cold when omitted.
    x_next : numpy.ndarray, optional
        The plant's successor (default: the nominal one, the candidate's first state).
    tol : float
        Feasibility tolerance.
    resolve : bool
        Re-solve the next OCP from the candidate (False: the caller knows the outcome of that
        solve, as the closed loop does from its next step; ``resolved`` is then True and
        ``resolve_status`` empty until the caller sets them).

    Returns
    -------
    ShiftOutcome
    """
    tr, t1 = ctrl.transcription_at(t), t + ctrl.problem.dt
    tr1, be1 = ctrl.transcription_at(t1), ctrl.backend_at(t1)  # the next phase (multi-rate)
    x0 = np.asarray(x0, float)
    if w is None:
        res = cold_solve(ctrl, x0, t)  # the feasibility filter's solve, when it just ran
        if not res.success or tr.violation(res.w, x0, t).max(initial=0.0) > tol:
            return ShiftOutcome(x0, t, feasible=False, tol=tol)
        w = res.w
    if not tr.graph.is_path:  # the proof's shift is defined for chains: re-solve only
        u0 = w[tr.layouts[0].U[:, 0]]
        xn = ctrl.problem.first_model.f(x0, u0) if x_next is None else np.asarray(x_next, float)
        if not resolve:
            return ShiftOutcome(x0, t, True, xn, tol=tol)
        nxt = be1.solve(xn, t1)
        ok = bool(nxt.success) and tr1.violation(nxt.w, xn, t1).max(initial=0.0) <= tol
        return ShiftOutcome(x0, t, True, xn, resolved=ok, resolve_status=nxt.status, tol=tol)
    cand = shifted_candidate(tr, w, t, tol=tol, tr_next=None if tr1 is tr else tr1)
    xn = cand.x_next if x_next is None else np.asarray(x_next, float)
    viol = tr1.violation(cand.w, xn, t1)
    _, ubg = tr1.bounds(t1)
    rows = [f"{tr1.label(int(r), t1, ubg)} (violated by {viol[r]:.3g})"
            for r in np.argsort(-viol)[:4] if viol[r] > tol]
    resolved, status = True, ""
    if resolve:
        nxt = be1.solve(xn, t1, cand.w)
        resolved = bool(nxt.success) and tr1.violation(nxt.w, xn, t1).max(initial=0.0) <= tol
        status = nxt.status
    return ShiftOutcome(x0, t, True, xn, list(cand.failures), float(viol.max(initial=0.0)),
                        rows, resolved, status, tol)


def _sampled(ctx: CheckContext, ctrl: Controller, run: ObligationRun | None = None
             ) -> tuple[int, ShiftOutcome | None, str]:
    """Search feasible (x0, t) for a failure (:func:`mgmpc.proofs.falsify.search`); returns
    (examples run, shrunk failure, note) and keeps the search's report on ``run``.

    The margin of a state is minus the largest violation of the next OCP by the proof's shifted
    candidate (0 when it satisfies every row up to the feasibility tolerance); a failed step of
    the proof or a next OCP that cannot be re-solved is a failure.
    """
    from mgmpc.proofs.falsify import Evaluation, record, search

    dt = ctx.problem.dt
    sim_t = ctx.ocp_times()  # every window pattern, not only the file's simulated span
    strat = feasible_initial_states(ctx.problem, t=times(start=float(sim_t[0]),
                                                         stop=float(sim_t[-1]), dt=dt),
                                    backend=ctx.backend, backend_options=ctx.backend_options)
    X = ctx.problem.stages[0].state_set
    outcomes: dict[tuple[float, ...], ShiftOutcome] = {}

    def evaluate(t: float | None, parts: tuple[np.ndarray, ...]) -> Evaluation | None:
        tt = float(t or 0.0)
        out = shift_outcome(ctrl, parts[0], tt, tol=ctx.feas_tol)
        if not out.feasible:
            return None  # not a feasible state (a local search's step outside)
        outcomes[(*np.round(parts[0], 12).tolist(), tt)] = out
        # within the feasibility tolerance a violation is solver noise: margin 0 (no direction)
        viol = float(out.candidate_violation)
        margin = -viol if viol > ctx.feas_tol else 0.0
        if not out.ok:
            margin = min(margin, -ctx.feas_tol)
        return margin, not out.ok, {"x0": round_list(parts[0]),
                                    "candidate_violation": float(out.candidate_violation)}

    with located("sampled feasible states: the OCP, the proof's shifted candidate and the "
                 "next OCP (every stage's state and input sets)"):
        rep = search(ctx, "recursive-feasibility", strat.map(lambda s: (s.t, (s.x0,))),
                     lambda t: [X.at(float(t or 0.0))], evaluate,
                     phases=(Phase.explicit, Phase.generate, Phase.shrink))
    if run is not None:
        record(run, [rep])
    fail = None
    if rep.found is not None:
        fail = outcomes[(*np.round(rep.found.parts[0], 12).tolist(), float(rep.found.t or 0.0))]
    note = (rep.note.replace("usable samples", "feasible states") +
            (f", smallest margin {rep.min_margin:.3g}" if rep.min_margin is not None else ""))
    return rep.examples, fail, note


def _closed_loop(ctx: CheckContext) -> tuple[int, ShiftOutcome | None, str]:
    """The file's closed loop: the candidate at every step, and no infeasible OCP."""
    if ctx.x0 is None:
        return 0, None, "no initial state"
    ctrl = ctx.controller(fresh=True)
    model = ctx.problem.first_model
    dist = ctx.disturbance  # the plant's: tube-feasible compares it with the first stage's D
    x, t = np.asarray(ctx.x0, float), ctx.t0
    w_prev: np.ndarray | None = None
    x_prev, t_prev = x, t
    for k in range(ctx.sim_steps):
        try:
            r = ctrl.step(x, t)
        except ControlStepError as exc:
            if k == 0:  # Assumption 3.1 fails: Proposition 3.2 presupposes it
                return 0, None, " (not run: the first OCP is infeasible, see initial-feasibility)"
            what = ("is infeasible" if isinstance(exc, InfeasibleError) else
                    f"gave no usable input ({type(exc).__name__}: {str(exc)[:300]})")
            out = ShiftOutcome(x_prev, t_prev, True, x, resolved=False,
                               resolve_status="infeasible" if isinstance(exc, InfeasibleError)
                               else type(exc).__name__,
                               failures=[f"the OCP at step {k} (t={t:g} s) {what}"],
                               tol=ctx.tol.feasibility)
            return k, out, ""
        if w_prev is not None:
            # the step just taken is the re-solve of the next OCP: no second solve of it
            out = shift_outcome(ctrl, x_prev, t_prev, w=w_prev, x_next=x, tol=ctx.feas_tol,
                                resolve=False)
            out.resolved, out.resolve_status = bool(r.success), r.status
            if not out.ok:
                return k, out, ""
        w_prev, x_prev, t_prev = r.w, x, t
        d = np.zeros(model.nx) if dist is None else np.asarray(dist(k, x), float)
        x = model.f(x, r.u) + d
        t = t + ctx.problem.dt
        ctx.tick("recursive-feasibility (closed loop)", k + 1, ctx.sim_steps)
    return ctx.sim_steps, None, " with the file's disturbance" if dist is not None else ""


@dataclass
class ExactOutcome:
    """What the exact check of :func:`_exact` found (see :mod:`mgmpc.proofs.feasibility_exact`)."""

    times: list[float]
    results: list[Any]  # ExactResult per family tried, in order
    lps: int
    certified: str | None  # the family that holds at every pattern, or None
    d_set: str  # what d ranged over
    per_state: list[dict[str, Any]] = field(default_factory=list)  # worst states re-chosen by LP
    infeasible: dict[str, Any] | None = None  # a state whose next OCP is infeasible
    grid: tuple[str, list[float]] | None = None  # (family, times): certified on the grid only
    phases: int = 1  # phases of an aligned multi-rate chain (one LP family per phase transition)
    rows_dual: int = 0  # rows decided by dual certificates instead of LPs


def _plant_set(ctx: CheckContext) -> tuple[tuple[np.ndarray, np.ndarray] | None, str]:
    """The set ``D`` the plant's disturbance ranges over: the declared ``[simulation]`` box, else
    a tube first stage's ``D``, else ``{0}`` (None)."""
    if ctx.disturbance_set is not None:
        return ctx.disturbance_set.finite_rows(), "d in the [simulation].disturbance box"
    root = ctx.graph.root
    if root.tube is not None:
        return root.tube.D.finite_rows(), "d in the tube's D"
    return None, "d = 0 (nominal plant)"


def _phases(ctrl: Controller) -> list[tuple[Any, Any, Any, Any]]:
    """Per phase ``p`` of the controller: ``(tr_p, rows_p, tr_next, rows_next)``, the OCP at ``t``
    of phase ``p`` and the one at ``t + dt`` (phase ``p + 1``), with their affine rows (None
    when not affine). One entry unless the chain is aligned multi-rate; computed once per
    controller (kept in ``ctrl.problem.derived()``)."""
    entries = ctrl.problem.derived().setdefault("phases", [])
    for c, ph in entries:
        if c is ctrl:
            return ph  # type: ignore[no-any-return]
    trs = ctrl.transcriptions
    rows = [affine_rows(tr, cones_as_zero=True) for tr in trs]  # norm-bound rows: SOCPs later
    n = len(trs)
    ph = [(trs[p], rows[p], trs[(p + 1) % n], rows[(p + 1) % n]) for p in range(n)]
    entries.append((ctrl, ph))
    return ph


class _Families:
    """The exact check's set-up for one controller and plant set, built once: per phase the OCPs
    and their affine rows (:func:`_phases`), per phase and candidate family the affine candidate
    and its LPs (:class:`feasibility_exact.FamilyLPs`).

    Parameters
    ----------
    ctrl : Controller
        Its transcriptions (one per phase).
    D : (H, h) or None
        The plant's disturbance set (:func:`_plant_set`).
    phases : list, optional
        :func:`_phases` of ``ctrl`` when already computed.
    """

    def __init__(self, ctrl: Controller, D: tuple[np.ndarray, np.ndarray] | None,
                 phases: list[tuple[Any, Any, Any, Any]] | None = None) -> None:
        self.ctrl, self.D = ctrl, D
        self.phases = _phases(ctrl) if phases is None else phases
        self._cands: dict[tuple[int, str], Any] = {}
        self._lps: dict[tuple[int, str], Any] = {}

    def candidate(self, p: int, family: str) -> Any:
        """The affine candidate of ``family`` from phase ``p`` to the next."""
        from mgmpc.proofs import feasibility_exact as fe

        if (p, family) not in self._cands:
            tr, _, tr1, _ = self.phases[p]
            self._cands[p, family] = fe.affine_candidate(tr, family, None if tr1 is tr else tr1)
        return self._cands[p, family]

    def check(self, family: str, times: list[float], tol: float, tick: Any = None) -> Any:
        """:func:`feasibility_exact.check_family` of ``family`` at ``times``, each time with the
        transcriptions of its phase (one LP family per phase transition), merged in time order."""
        from mgmpc.proofs import feasibility_exact as fe

        ctrl = self.ctrl
        dt = ctrl.problem.dt
        parts = []
        groups: list[tuple[int, list[float]]] = []
        for t in times:  # consecutive runs of one phase, so that merging keeps the time order
            p = ctrl.phase_at(t)
            if groups and groups[-1][0] == p:
                groups[-1][1].append(t)
            else:
                groups.append((p, [t]))
        for p, ts in groups:
            if (p, family) not in self._lps:
                tr, rows, tr1, rows1 = self.phases[p]
                self._lps[p, family] = fe.FamilyLPs(tr, rows, self.candidate(p, family), self.D,
                                                    None if tr1 is tr else (tr1, rows1))
            parts.append(self._lps[p, family].run(dt, ts, tol, tick))
        if not parts:
            return fe.ExactResult(family, [])
        return fe.merge_results(parts)


def _families(ctrl: Controller, D: tuple[np.ndarray, np.ndarray] | None,
              phases: list[tuple[Any, Any, Any, Any]] | None = None) -> _Families:
    """The :class:`_Families` of ``ctrl`` and ``D``, set up once per problem
    (kept in ``ctrl.problem.derived()``): every check of the problem reuses them."""
    entries = ctrl.problem.derived().setdefault("exact families", [])
    for c, d, fams in entries:
        if c is ctrl and ((d is None and D is None) or (
                d is not None and D is not None and all(
                    np.array_equal(a, b) for a, b in zip(d, D, strict=True)))):
            return fams  # type: ignore[no-any-return]
    fams = _Families(ctrl, D, phases)
    entries.append((ctrl, None if D is None else tuple(np.array(a) for a in D), fams))
    return fams


def family_check(ctx: CheckContext, family: str, times: list[float]) -> Any:
    """The exact check of one candidate family at the given pattern times (what
    :func:`_exact` runs per family; a cluster runs it per chunk of times, see
    :mod:`mgmpc.proofs.distributed`). An aligned multi-rate chain checks each time with the
    OCPs of its phase.

    Parameters
    ----------
    ctx : CheckContext
        The check.
    family : str
        A name of ``feasibility_exact.FAMILIES``.
    times : list of float
        Pattern times.

    Returns
    -------
    feasibility_exact.ExactResult
        The LPs' worst cases at these times.
    """
    D, _ = _plant_set(ctx)
    return _families(ctx.controller(), D).check(family, times, ctx.tol.lp)


def _exact(ctx: CheckContext, ctrl: Controller) -> tuple[ExactOutcome | None, str]:
    """The exact check for linear chains, or None and why it does not apply."""
    from mgmpc.proofs import feasibility_exact as fe

    trs = ctrl.transcriptions
    tr0, tr01 = trs[0], trs[1 % len(trs)]
    why = fe.exact_unsupported(tr0, False, None if tr01 is tr0 else tr01)
    if why is not None and why == fe.exact_unsupported(tr0, True, None if tr01 is tr0 else tr01):
        return None, why  # a reason whatever the rows (a tree, a nonlinear model): none computed
    ph = _phases(ctrl)
    for tr, rows, tr1, rows1 in ph:
        why = fe.exact_unsupported(tr, rows is not None and rows1 is not None,
                                   None if tr1 is tr else tr1)
        if why is not None:
            return None, why
    dt = ctx.problem.dt
    n_ph = len(ph)
    start = min(0.0, ctx.t0)
    times = sorted(t for p, (tr, _, tr1, _) in enumerate(ph)
                   for t in fe.pattern_times(tr, dt, start=start,
                                             tr_next=None if tr1 is tr else tr1,
                                             phases=None if n_ph == 1 else (p, n_ph)))
    D, d_set = _plant_set(ctx)
    fams = _families(ctrl, D, ph)
    tol = ctx.tol.lp
    results = []
    certified = None
    for fam in fe.FAMILIES:
        with located(f"exact recursive feasibility, candidate family '{fam}': LPs over the "
                     "feasible set of the OCP (every stage's state and input sets)"):
            if ctx.pattern_map is not None:  # the patterns spread over a cluster
                res = ctx.pattern_map(fam, times)
            else:
                res = fams.check(fam, times, tol,
                                 lambda k, n: ctx.tick("recursive-feasibility (exact)", k, n))
        results.append(res)
        if res.holds(tol):
            certified = fam
            break
    out = ExactOutcome(times, results, sum(r.lps for r in results), certified, d_set,
                       phases=n_ph, rows_dual=sum(r.rows_dual for r in results))
    if certified is not None:
        return out, ""
    # not for every real t: the OCPs are solved on the grid t0 + k dt only, whose patterns are
    # those of ctx.ocp_times() (up to one step after the last window)
    ocp_t = np.asarray(ctx.ocp_times(), float)
    ocp_t = np.concatenate([ocp_t, ocp_t[-1] + dt * np.arange(1, n_ph + 1)])  # every phase after
    grid = sorted(t for p, (tr, _, tr1, _) in enumerate(ph)
                  for t in fe.distinct_patterns(
                      tr, dt, [u for u in ocp_t if ctrl.phase_at(float(u)) == p],
                      None if tr1 is tr else tr1))
    for fam in fe.FAMILIES:
        with located(f"exact recursive feasibility on the grid t0 + k dt, candidate family "
                     f"'{fam}': LPs over the feasible set of the OCP"):
            res = (ctx.pattern_map(fam, grid) if ctx.pattern_map is not None else
                   fams.check(fam, grid, tol))
        out.lps += res.lps
        out.rows_dual += res.rows_dual
        if res.holds(tol):
            out.grid = (fam, grid)
            return out, ""
    # no affine family holds: re-choose per state (one LP each) at the worst states found, first
    # the switch inputs alone, then also the last reused input; decide the next OCP there (LP
    # phase 1) before saying "violated"
    per_fams = [[fams.candidate(p, f) for f in fe.FAMILIES] for p in range(len(ph))]
    seen: set[bytes] = set()
    for res in results:
        for rc in res.violations:
            key = np.round(rc.y, 9).tobytes()
            if key in seen:
                continue
            seen.add(key)
            p = ctrl.phase_at(rc.t)
            tr, _, tr1, rows1 = ph[p]
            item = fe.describe(tr, rc, dt, tr1)
            for cand in per_fams[p]:
                with located("exact recursive feasibility: the per-state re-choice (one LP) at a "
                             "worst-case state"):
                    xn, viol = fe.rechoose_at(tr1, rows1, cand, rc.y, rc.t + dt)
                item[f"per_state_{cand.family}"] = viol
            item["per_state_violation"] = viol  # the richest family's
            item["x_next"] = round_list(xn)
            out.per_state.append(item)
            if viol > ctx.feas_tol:
                p1 = lp_phase1(tr1, xn, rc.t + dt)
                item["next_ocp_phase1_slack"] = None if p1 is None else p1[0]
                if p1 is not None and p1[0] > tol and out.infeasible is None:
                    out.infeasible = item
    return out, ""


def _conic_note(tr: Any, ex: ExactOutcome) -> str:
    """What the exact check did with soft rows and norm-bound rows, for the verdict."""
    notes = []
    soft = len(getattr(tr, "soft_rows", ()))
    if soft:
        notes.append(f" {soft} soft row(s) are not hard: their slacks take any excess, so the "
                     "next OCP's soft rows are no obligation (the guarantee covers the hard rows "
                     "only).")
    cones = len(getattr(tr, "cones", ()))
    if cones:
        socps = sum(r.socps for r in ex.results)
        notes.append(f" {cones} norm-bound row(s) (second-order cones): checked by their "
                     f"arguments (constant or reused) and {socps} SOCP(s) over the exact P(t); "
                     "LPs over P(t)'s polytopic part bound the other rows.")
    return "".join(notes)


def _exact_verdict(run: ObligationRun, ctx: CheckContext, ex: ExactOutcome, second: str,
                   fail: ShiftOutcome | None) -> Verdict:
    """The verdict of a linear chain: the exact check decides, the sampled one is a second opinion.

    Parameters
    ----------
    run : ObligationRun
    ctx : CheckContext
    ex : ExactOutcome
        The exact check.
    second : str
        The sampled check's method (the second opinion).
    fail : ShiftOutcome or None
        The sampled or closed-loop failure, if any.
    """
    from mgmpc.proofs import feasibility_exact as fe

    dt = ctx.problem.dt
    ctrl = ctx.controller()

    def describe(_tr: Any, rc: Any, dt_: float) -> dict[str, Any]:
        # the worst case's row belongs to the OCP one step later, in the phase of its time
        return fe.describe(ctrl.transcription_at(rc.t), rc, dt_, ctrl.transcription_at(rc.t + dt_))

    n_t = len(ex.times)
    pats = ("1 activity pattern of the windows at (t, t + dt) (no window)" if n_t == 1 else
            f"{n_t} activity patterns of the windows at (t, t + dt), the last one after every "
            "window has ended")
    if ex.phases > 1:
        pats += (f", over the {ex.phases} phases of the aligned multi-rate chain (one LP family "
                 "per phase transition p -> p + 1)")
    scope = f"for every feasible state and every t >= {min(0.0, ctx.t0):g} ({pats}; {ex.d_set})"
    fams = ", ".join(f"'{r.family}'" for r in ex.results)
    duals = f" and {ex.rows_dual} rows by dual certificates" if ex.rows_dual else ""
    method = (f"exact: LP per row of the next OCP over the feasible set P(t) ({ex.lps} LPs{duals}, "
              f"{n_t} patterns, candidate families {fams}); second opinion {second}")
    proof = ex.results[0]
    proof_note = _conic_note(ctx.controller().transcription, ex)
    if proof.worst is not None and not proof.holds(ctx.tol.lp):
        w = describe(ctx.controller().transcription, proof.worst, dt)
        proof_note = (f" The proof's own candidate (family 'proof') fails: worst case "
                      f"{w['excess']:.6g} on {w['row']} ({w['side']} bound) from x0={w.get('x0')} "
                      f"at t={w['t']:g} s.")
    sampled_note = ""
    if fail is not None and fail.candidate_ok:
        sampled_note = (f" Second opinion: at x0={round_list(fail.x0)}, t={fail.t:g} s the solver "
                        f"did not re-solve the next OCP (status '{fail.resolve_status}'), although "
                        f"the proof's candidate satisfies it (largest violation "
                        f"{fail.candidate_violation:.3g}): a solver failure on a feasible OCP, which "
                        "the controller covers by applying the shifted candidate.")
    elif fail is not None:
        sampled_note = (f" Second opinion: the sampled check found the proof's LP-built candidate "
                        f"from a solver's solution infeasible at x0={round_list(fail.x0)}, "
                        f"t={fail.t:g} s (violation {fail.candidate_violation:.3g}"
                        + ("" if fail.resolved else ", and the next OCP was NOT re-solved") + ").")
    if ex.certified is not None:
        if fail is not None and not fail.resolved and not fail.candidate_ok:
            ce_f = fail.counterexample()
            ce_f["exact_family"] = ex.certified
            return run.violated(method, "the exact check certifies candidate family "
                                f"'{ex.certified}' {scope}, but along the sampled states or the "
                                "closed loop a next OCP could not be solved: the two disagree "
                                "(a solver failure, or a plant outside the checked D)."
                                + sampled_note, ce_f)
        empty = ex.results[-1].empty
        vacuous = ("" if not empty else
                   f" At {len(empty)} of the {n_t} patterns (first t={empty[0]:g} s) the OCP has "
                   "no feasible state at all, so there is nothing to carry over"
                   + (": no OCP is ever feasible." if len(empty) == n_t else "."))
        return run.holds(method, f"Proposition 3.2 holds {scope}: the shifted candidate of "
                         f"family '{ex.certified}' satisfies every row of the next OCP (each row's "
                         "maximum over P(t) x D is within its bound)." + vacuous + proof_note
                         + sampled_note)
    tr = ctx.controller().transcription
    if ex.grid is not None:
        fam, grid = ex.grid
        off = "; ".join(f"family '{r.family}' fails by {r.worst.excess:.6g} at t={r.worst.t:g} s"
                        for r in ex.results if r.worst is not None)
        return run.holds(method, f"Proposition 3.2 holds for every feasible state and every OCP "
                         f"time t = {ctx.t0:g} + k*{dt:g} s, k >= 0 ({len(grid)} activity patterns "
                         f"of the grid; {ex.d_set}): the shifted candidate of family '{fam}' "
                         "satisfies every row of the next OCP"
                         + (f" (over the {ex.phases} phases of the aligned multi-rate chain, one "
                            "LP family per phase transition p -> p + 1)" if ex.phases > 1 else "")
                         + ". Not for every real t: " + off + " (off the grid"
                         + ("; there the coarser nodes are not on multiples of their dt, which "
                            "the aligned formulation pins relative to the grid" if ex.phases > 1
                            else "") + ")." + sampled_note)
    worst = [r.worst for r in ex.results if r.worst is not None]
    ce: dict[str, Any] = {"families": {r.family: describe(tr, r.worst, dt) for r in ex.results
                                       if r.worst is not None},
                          "per_state": [{k: v for k, v in p.items() if k != "w"}
                                        for p in ex.per_state[:5]]}
    ce.update(describe(tr, max(worst, key=lambda r: r.excess), dt) if worst else {})
    fam_txt = "; ".join(f"family '{f}' fails by {c['excess']:.6g} on {c['row']} from "
                        f"x0={c.get('x0')} at t={c['t']:g} s" for f, c in ce["families"].items())
    if ex.infeasible is not None:
        bad = ex.infeasible
        ce["infeasible_next_ocp"] = bad
        return run.violated(method, f"recursive feasibility VIOLATED: from the feasible state "
                            f"x0={bad.get('x0')} (with d={bad.get('d')}) at t={bad['t']:g} s the "
                            f"next OCP at t={bad['t'] + dt:g} s from x0'={bad['x_next']} is "
                            "infeasible (LP phase 1 slack "
                            f"{bad['next_ocp_phase1_slack']:.3g}). Candidate families: {fam_txt}."
                            + sampled_note + _disturbance_hint(ctx, ce), ce)
    per = ""
    if ex.per_state:
        worst_ps = max(ex.per_state, key=lambda p: p["per_state_proof"])
        n_ok = sum(1 for p in ex.per_state if p["per_state_violation"] <= ctx.feas_tol)
        v_ps = worst_ps["per_state_proof"]
        how = (f"leaves a state row violated by up to {v_ps:.6g}" if np.isfinite(v_ps) else
               "has no solution at all (the equalities and the input sets cannot hold together)")
        per = (f" Per state (one LP each, the reused values kept, inputs inside their sets) at the "
               f"{len(ex.per_state)} worst-case states found: re-choosing the switch inputs "
               f"{how} (from x0={worst_ps.get('x0')} at t={worst_ps['t']:g} s); re-choosing also "
               f"the last reused input succeeds at {n_ok} of them; neither is certified for every state.")
    return run.violated(method, f"not certified {scope}: every affine candidate family fails: "
                        f"{fam_txt}.{per} No state with an infeasible next OCP was found, so "
                        "this is a failure of the candidates, not a proof that recursive "
                        "feasibility fails." + sampled_note + _disturbance_hint(ctx, ce), ce)


def check_recursive_feasibility(ctx: CheckContext) -> Verdict:
    """Proposition 3.2: exactly for linear chains, sampled otherwise (and as a second opinion).

    For linear models, linear projections and polytopic sets on one sampling time, the shifted
    candidate of an affine candidate family is checked against every row of the next OCP by one
    LP over the feasible set of the OCP, at one time per activity pattern of the windows: for
    every feasible state and every ``t >= 0`` (:mod:`mgmpc.proofs.feasibility_exact`). The
    sampled check (hypothesis and the file's closed loop) runs too and is reported beside it.

    Parameters
    ----------
    ctx : CheckContext

    Returns
    -------
    Verdict
        Exact holds with the certified candidate family; violated with the worst case of each
        family, "recursive feasibility VIOLATED" only for a state whose next OCP is infeasible
        (LP phase 1). Without the exact check: violated when the proof's shifted candidate is
        infeasible for the next OCP (the message names the step of the proof that fails, with
        numbers) or when a next OCP is infeasible.
    """
    run = ObligationRun("recursive-feasibility", "Proposition 3.2")
    ctrl = ctx.controller(fresh=True)
    ex, why_not = _exact(ctx, ctrl)
    n, fail, note = _sampled(ctx, ctrl, run)
    with located("the file's closed loop (every stage's state and input sets)"):
        n_cl, fail_cl, note_cl = _closed_loop(ctx)
    tree = not ctx.graph.is_path
    kind = "re-solve only" if tree else "sampled"
    sampled = (f"{kind}: counterexample after {n} of {ctx.examples} examples, seed {ctx.seed}"
               if fail is not None else f"{kind}: {n} examples, seed {ctx.seed}")
    method = f"{sampled}{note}; closed loop: {n_cl} steps{note_cl}"
    if ex is not None:
        return _exact_verdict(run, ctx, ex, method, fail if fail is not None else fail_cl)
    if tree:
        method += " (scenario tree: no candidate of the proof, the next OCP re-solved)"
    method += f" (exact: not applicable, {why_not})"
    if fail is None and fail_cl is None and n == 0 and n_cl == 0:
        return run.unchecked("no state checked",
                             f"no sampled feasible state{note} and no closed-loop step"
                             f"{note_cl}: nothing was checked. Fix: give an initial state from "
                             "which the first OCP is feasible, or raise --examples.")
    if fail is None and fail_cl is None:
        what = ("the next OCP was re-solved successfully every time (a scenario tree has no "
                "shifted candidate of the proof here: this is not the proof's step)" if tree else
                "the shifted candidate of the proof, built from the solver's solution, was "
                "feasible for the next OCP every time, and so was the re-solve")
        return run.holds(method,
                         f"no counterexample in {n} sampled feasible states (seed {ctx.seed}) nor "
                         f"along the {n_cl}-step closed loop: {what}. (Sampled: not a proof.)")
    which: ShiftOutcome = fail if fail is not None else fail_cl  # type: ignore[assignment]
    ce = which.counterexample()
    ce["source"] = "sampled state" if fail is not None else "closed loop of the file"
    if fail is not None and fail_cl is not None:
        ce["closed_loop"] = fail_cl.counterexample()
    step = ce["failing_step"] or "the candidate violates the next OCP"
    exact_hint = ""
    if "step 2" in step and any(not lk_exact for lk_exact in _exact_flags(ctx)):
        exact_hint = (" Fix: set exact_shift = true on the transition, so that the detailed "
                      "input at k_s must realise the next coarse node through the detailed "
                      "model (the shift is then exact).")
    resolved = ("the next OCP itself was re-solved successfully"
                if which.resolved else "the next OCP could NOT be re-solved "
                f"(status '{which.resolve_status}')")
    rows = "; ".join(ce["candidate_violated_constraints"])
    msg = (f"from x0={ce['x0']} at t={ce['t']:g} s ({ce['source']}) the proof's shifted "
           f"candidate is not feasible for the next OCP: {step}"
           + (f"; the candidate violates {rows}" if rows else "")
           + f". {resolved}, so " + ("the OCP stayed feasible here but the proof's argument "
                                     "does not cover this formulation." if which.resolved else
                                     "recursive feasibility itself fails.")
           + exact_hint + _disturbance_hint(ctx, ce))
    return run.violated(method, msg, ce)


def _disturbance_hint(ctx: CheckContext, ce: dict[str, Any]) -> str:
    """When the plant's disturbance leaves the first stage's D: say so, with the direction."""
    from mgmpc.proofs.tightening import _plant_disturbance

    _, bad, _ = _plant_disturbance(ctx)
    if bad is None:
        return ""
    ce["plant_disturbance"] = {k: bad[k] for k in ("direction", "d") if k in bad}
    return (f" The closed loop's plant disturbance is not covered: {bad['why']} (see "
            "tube-feasible).")


def _exact_flags(ctx: CheckContext) -> list[bool]:
    return [s.exact_shift for s in ctx.graph.segments if s.link == "project"]




